"""MuJoCo C reference for one environment: the same task without MJX, in numpy.

This is the loop a user would write without mjflock (``mujoco.mj_step`` and ``mujoco.mj_ray`` in
Python). The tests use it as the ground truth for MJX's dynamics and mjflock's rays, and
``benchmarks/env_throughput.py`` times it as the baseline.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from mjflock.arena import Arena


class CReference:
    """A MuJoCo C model of an arena whose obstacles can be moved to an episode's layout."""

    def __init__(self, arena: Arena):
        self.arena = arena
        self.model = copy.copy(arena.model)
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self.data = mujoco.MjData(self.model)
        self._z = np.array([self.model.geom_pos[g][2] + self.model.body_pos[self.model.geom_bodyid[g]][2]
                            for g in range(self.model.ngeom)])
        self._group = np.zeros(6, np.uint8)
        self._group[0] = 1  # rays see group 0 (obstacles, walls), not agents (group 1) or the floor (2)
        self._geomid = np.zeros(1, np.int32)

    def place(self, obstacles) -> None:
        """Move the randomised obstacles to a layout's obstacles (a :class:`mjflock.layout.Scene`)."""
        m, a = self.model, self.arena
        h = a.agent_height
        for j, g in enumerate(a.round_geom):
            b = m.geom_bodyid[g]
            m.body_pos[b][:2] = np.asarray(obstacles.circle_pos[j]) - m.geom_pos[g][:2]
            r = float(obstacles.circle_radius[j])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                r = np.sqrt(r**2 + (h - self._z[g]) ** 2)
            m.geom_size[g][0] = r
            m.geom_rbound[g] = r + (m.geom_size[g][1] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0)
        for j, g in enumerate(a.square_geom):
            b = m.geom_bodyid[g]
            m.body_pos[b][:2] = np.asarray(obstacles.box_pos[j]) - m.geom_pos[g][:2]
            m.geom_size[g][:2] = np.asarray(obstacles.box_half[j])
            m.geom_rbound[g] = float(np.linalg.norm(m.geom_size[g]))

    def set_state(self, qpos, qvel) -> None:
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def ray(self, agent: int, origin_xy, direction_xy, inside_reads_zero: bool = False) -> float:
        """Distance read by ``mujoco.mj_ray`` from origin along direction, or -1 if nothing is hit.

        ``inside_reads_zero``: an origin inside an obstacle or wall reads 0, as the task's rangefinders do
        (``mjflock.sensors``), where ``mj_ray`` reads the distance to where the ray leaves the geom. Only a step
        that ends in a collision can have such an origin, so the check (a loop over geoms) is asked for there.
        """
        pnt = np.array([origin_xy[0], origin_xy[1], self.arena.agent_height], np.float64)
        if inside_reads_zero and self._inside(pnt):
            return 0.0
        vec = np.array([direction_xy[0], direction_xy[1], 0.0], np.float64)
        return mujoco.mj_ray(self.model, self.data, pnt, vec, self._group, 1,
                             int(self.arena.agent_body[agent]), self._geomid)

    def _inside(self, pnt) -> bool:
        """Whether a point lies inside a geom the rays see (group 0), from the geoms' placed frames."""
        m, d = self.model, self.data
        for g in np.flatnonzero(m.geom_group == 0):
            local = d.geom_xmat[g].reshape(3, 3).T @ (pnt - d.geom_xpos[g])
            size, kind = m.geom_size[g], m.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                inside = np.all(np.abs(local) <= size)
            elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                inside = np.linalg.norm(local) <= size[0]
            elif kind in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
                inside = np.linalg.norm(local[:2]) <= size[0] and abs(local[2]) <= size[1]
            else:
                inside = False
            if inside:
                return True
        return False

    def rangefinders(self, pos, heading, inside_reads_zero: bool = False) -> np.ndarray:
        """Readings (n, K) of the heading-turned rays, clipped to the cutoff like the env's (``ray`` for the flag)."""
        a = self.arena
        out = np.zeros((a.num_agents, a.num_rays))
        for i in range(a.num_agents):
            c, s = np.cos(heading[i]), np.sin(heading[i])
            for k in range(a.num_rays):
                off = a.ray_offset[k]
                origin = pos[i] + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
                ang = heading[i] + a.ray_angle[k]
                d = self.ray(i, origin, (np.cos(ang), np.sin(ang)), inside_reads_zero)
                out[i, k] = a.ray_range if d < 0 else min(d, a.ray_range)
        return out

    def step(self, ctrl) -> None:
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data)


class CFlockEnv:
    """One flocking env stepped by MuJoCo C in Python, observations and rewards in numpy.

    Same task as :class:`mjflock.env.FlockEnv`; it takes its episode layouts from the MJX env's
    ``reset`` (``reset_from``) so that both can be compared state by state.
    """

    def __init__(self, arena: Arena, params):
        self.ref = CReference(arena)
        self.arena = arena
        self.p = params
        a = arena
        self._others = [[j for j in range(a.num_agents) if j != i] for i in range(a.num_agents)]
        self._w = np.array([params.w_nav, params.w_flock, params.w_col, params.w_cross, params.w_time,
                            params.w_stab]) / a.map_size

    def reset_from(self, state) -> np.ndarray:
        """Start from an MJX env state (its layout, positions and heading); returns observations."""
        self.layout = jax_to_numpy(state.layout)
        self.ref.place(self.layout.obstacles)
        self.scene = None
        self.ref.set_state(np.asarray(state.qpos, np.float64), np.asarray(state.qvel, np.float64))
        self.heading = np.asarray(state.heading, np.float64)
        self.t = 0
        pos = self.positions()
        self.d_target = np.linalg.norm(pos - self.layout.target, axis=-1)
        self.d_flock = np.linalg.norm(pos - pos.mean(0), axis=-1)
        self.readings = self.ref.rangefinders(pos, self.heading)
        return self.observe(pos, np.zeros_like(pos))

    def positions(self) -> np.ndarray:
        return self.arena.agent_home + self.ref.data.qpos[self.arena.qpos_adr]

    def velocities(self) -> np.ndarray:
        return self.ref.data.qvel[self.arena.dof_adr] * self.arena.timestep

    def observe(self, pos, vel) -> np.ndarray:
        rel_t = self.layout.target - pos
        rel_o = np.stack([(pos[o] - pos[i]).reshape(-1) for i, o in enumerate(self._others)])
        return np.concatenate([rel_t, rel_o, self.readings, vel], axis=-1)

    def ctrl_for(self, action) -> np.ndarray:
        """Motor commands that realise ``action`` under the speed and acceleration caps."""
        a, p = self.arena, self.p
        action = np.clip(action, -1, 1)
        force = (action[:, 0] + 1) / 2
        ang = np.pi * action[:, 1]
        vel = self.velocities()
        want = vel + (force * p.accel_max)[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        speed = np.linalg.norm(want, axis=-1, keepdims=True)
        new_vel = want * np.minimum(1.0, p.speed_max / np.maximum(speed, 1e-12))
        ctrl = np.zeros(a.model.nu)
        ctrl[a.ctrl_adr] = a.agent_mass[:, None] * (new_vel - vel) / a.timestep**2 / a.gear
        return ctrl, force, ang

    def step(self, action):
        """Returns (obs, reward, terminated, truncated, terms)."""
        a, p = self.arena, self.p
        ctrl, force, ang = self.ctrl_for(action)
        self.ref.step(ctrl)
        pos, vel = self.positions(), self.velocities()
        speed = np.linalg.norm(vel, axis=-1)
        self.heading = np.where(speed > 1e-6, np.arctan2(vel[:, 1], vel[:, 0]),
                                np.where(force > 0, ang, self.heading))
        collision = self._collided(pos)
        self.readings = self.ref.rangefinders(pos, self.heading, inside_reads_zero=collision)
        d_target = np.linalg.norm(pos - self.layout.target, axis=-1)
        d_flock = np.linalg.norm(pos - pos.mean(0), axis=-1)
        relu = lambda x: np.maximum(x, 0)  # noqa: E731
        d_obs = self.readings.min(-1)
        dij = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        close = (dij < p.th_cross) & ~np.eye(a.num_agents, dtype=bool)
        terms = np.stack([
            p.unit * (self.d_target - d_target),
            p.unit * (relu(self.d_flock - p.th_flock) - relu(d_flock - p.th_flock)),
            np.where(d_obs < p.th_col, (d_obs - p.th_col) ** 3, 0.0),
            np.where(close, (dij - p.th_cross) ** 3, 0.0).sum(-1),
            -np.ones(a.num_agents),
            -force,
        ])
        reward = self._w @ terms
        self.d_target, self.d_flock = d_target, d_flock
        success = bool(np.all(d_target < p.d_arrive)) and not collision
        self.t += 1
        terminated = success or collision
        truncated = self.t >= p.max_steps and not terminated
        return self.observe(pos, vel), reward, terminated, truncated, terms

    def _collided(self, pos) -> bool:
        a = self.arena
        r = a.agent_radius
        if np.any(np.abs(pos) + r[:, None] > a.map_size / 2):
            return True
        dij = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(a.num_agents) * 1e9
        if np.any(dij < r[:, None] + r[None]):
            return True
        ob = self.layout.obstacles
        circles = np.concatenate([ob.circle_pos, a.static_round_pos]), np.concatenate(
            [ob.circle_radius, a.static_round_radius])
        if len(circles[1]) and np.any(np.linalg.norm(pos[:, None] - circles[0], axis=-1) - circles[1] < r[:, None]):
            return True
        bpos = np.concatenate([ob.box_pos, a.static_square_pos])
        bhalf = np.concatenate([ob.box_half, a.static_square_half])
        byaw = np.concatenate([ob.box_yaw, a.static_square_yaw])
        for c, h, y in zip(bpos, bhalf, byaw, strict=True):
            rot = np.array([[np.cos(y), np.sin(y)], [-np.sin(y), np.cos(y)]])
            q = np.abs((pos - c) @ rot.T) - h
            dist = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
            if np.any(dist < r):
                return True
        return False


def jax_to_numpy(tree):
    import jax

    return jax.tree.map(lambda x: np.asarray(x, np.float64), tree)
