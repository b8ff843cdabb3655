"""Write flocking episodes to a rerun ``.rrd`` file, headlessly (no viewer is started).

This is the only module of the project that imports rerun. Open a written file with ``rerun FILE.rrd``.

What a file holds (entity paths use the metric vocabulary; one recording, application id ``mjflock``):

=================================  ===============================================================
``world/map``, ``world/walls``     the map's edge and the arena's static walls (static)
``world/obstacles/{round,square}`` the episode's obstacles, real shapes and sizes (logged per episode)
``world/target``                   the target, and ``world/target/arrival`` its arrival circle (d_arrive)
``world/agents``                   the agents (points with their real radius), ``world/trails`` their paths
``world/rays``                     every rangefinder ray, from its origin to the hit point, labelled with its reading
``reward/<term>/agent<i>``         the unweighted reward terms of ``mjflock.rewards.TERMS``, per step
``reward/total/agent<i>``          the summed (weighted) reward the agent received
``speed/agent<i>``, ``force/agent<i>``   speed (units per step) and force magnitude |F| in [0, 1]
``rangefinder/agent<i>/ray<k>``    every rangefinder reading
``episode/<metric>``               per episode: return, length, success, collision, flock_distance, force
``episodes``                       one text line per episode: its outcome
=================================  ===============================================================

Timelines: ``step`` counts states through the whole file, episode after episode (episode e's reset is
at the step right after episode e-1's last state), so playing the file plays every episode in turn;
``episode`` is the episode's index. The file opens on a blueprint with the arena in 3D beside the
time series. Time series are sent column-wise (``send_columns``), one call per entity.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import uuid
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mjflock import render, rewards, sensors
from mjflock.arena import geom_world_pos
from mjflock.arena_set import ArenaSetEnv
from mjflock.env import FlockEnv, Params, State, Step
from mjflock.layout import Scene
from mjflock.render import agent_colors
from mjflock.rollout import episodes

APP_ID = "mjflock"
"""Application id of every written recording (ids starting ``rerun_example_`` would seed global RNGs)."""

_WALL, _OBSTACLE, _TARGET = render.WALL, render.OBSTACLE, render.TARGET  # the colours of the frames, in 3D
_RAY_FAR = (*render.RAY_FAR, 90)
_RAY_NEAR = (*render.RAY_NEAR, 255)


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """E episodes of at most T steps, as numpy arrays. Entries past an episode's ``length`` are padding.

    Index t of a state field (``pos``, ``vel``, ``heading``, ``readings``) is the state after t steps
    (0 is the reset); index t of a step field (``force``, ``reward``, ``terms``) is the step from state t
    to state t+1. Build one with :meth:`from_rollout` (stacked env states and steps) or
    :meth:`from_observations` / :meth:`from_transitions` (what a demonstration dataset holds).
    """

    pos: np.ndarray
    """(E, T+1, n, 2) agent positions."""
    vel: np.ndarray
    """(E, T+1, n, 2) agent velocities, units per step."""
    heading: np.ndarray
    """(E, T+1, n) headings (radians): the rays turn with them."""
    readings: np.ndarray
    """(E, T+1, n, K) rangefinder readings."""
    force: np.ndarray
    """(E, T, n) applied force magnitude |F| in [0, 1]."""
    reward: np.ndarray
    """(E, T, n) reward each agent received."""
    terms: dict[str, np.ndarray]
    """Unweighted reward terms, name (``mjflock.rewards.TERMS``) -> (E, T, n)."""
    length: np.ndarray
    """(E,) steps each episode took."""
    success: np.ndarray
    """(E,) bool: the episode ended with every agent at the target."""
    collision: np.ndarray
    """(E,) bool: the episode ended in a collision."""
    target: np.ndarray
    """(E, 2) target position."""
    obstacles: Scene | None
    """Each episode's obstacles (numpy leaves with a leading E axis), or None where they are unknown."""
    frame: str = "world"
    """``"world"``: positions in the arena's frame, walls drawn; ``"target"``: positions relative to the
    target (at the origin), the map's placement and the obstacles unknown (demonstration datasets)."""

    def __post_init__(self):
        e, t1, n, _ = self.pos.shape
        want = {"vel": (e, t1, n, 2), "heading": (e, t1, n), "force": (e, t1 - 1, n), "reward": (e, t1 - 1, n),
                "length": (e,), "success": (e,), "collision": (e,), "target": (e, 2)}
        for name, shape in want.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"Trajectory.{name} has shape {got}, expected {shape} (from pos {self.pos.shape}).")
        if self.readings.shape[:3] != (e, t1, n):
            raise ValueError(f"Trajectory.readings has shape {self.readings.shape}, expected ({e}, {t1}, {n}, K).")
        if set(self.terms) != set(rewards.TERMS):
            raise ValueError(f"Trajectory.terms must hold exactly {', '.join(rewards.TERMS)}; got {sorted(self.terms)}.")
        if np.any(self.length < 1) or np.any(self.length > t1 - 1):
            raise ValueError(f"Trajectory.length must lie in [1, {t1 - 1}]; got {self.length.min()}..{self.length.max()}.")
        if self.frame not in ("world", "target"):
            raise ValueError(f"Trajectory.frame must be 'world' or 'target', not {self.frame!r}.")

    @property
    def num_episodes(self) -> int:
        return self.pos.shape[0]

    @property
    def num_agents(self) -> int:
        return self.pos.shape[2]

    @property
    def episode_return(self) -> np.ndarray:
        """(E,) undiscounted return, averaged over agents (``episode/return`` of the env)."""
        mask = np.arange(self.reward.shape[1])[None] < self.length[:, None]
        return (self.reward.mean(-1) * mask).sum(-1)

    @property
    def flock_distance(self) -> np.ndarray:
        """(E,) mean over the episode's steps of the agents' mean distance to the flock centre."""
        d = np.linalg.norm(self.pos - self.pos.mean(axis=2, keepdims=True), axis=-1).mean(-1)[:, 1:]
        mask = np.arange(d.shape[1])[None] < self.length[:, None]
        return (d * mask).sum(-1) / self.length

    @property
    def episode_force(self) -> np.ndarray:
        """(E,) sum of |F| over the episode, averaged over agents."""
        mask = np.arange(self.force.shape[1])[None] < self.length[:, None]
        return (self.force.mean(-1) * mask).sum(-1)

    @classmethod
    def from_rollout(cls, env: FlockEnv, states: State, steps: Step) -> Trajectory:
        """From stacked states (leaves ``(T+1, E, ...)``, the reset first) and steps (``(T, E, ...)``).

        A single episode (leaves ``(T+1, ...)`` and ``(T, ...)``) is accepted too. An episode's length is
        its first step with ``terminated`` or ``truncated`` (T if neither came); later entries are ignored.
        """
        if states.t.ndim == 1:
            states, steps = jax.tree.map(lambda a: a[:, None], (states, steps))
        if states.t.ndim != 2 or steps.terminated.ndim != 2:
            raise ValueError("from_rollout: states need leaves (T+1, E, ...) and steps (T, E, ...); got state.t of "
                             f"shape {states.t.shape} and terminated of shape {steps.terminated.shape}.")
        if states.t.shape[0] != steps.terminated.shape[0] + 1:
            raise ValueError(f"from_rollout: {states.t.shape[0]} states for {steps.terminated.shape[0]} steps; "
                             "pass the reset state followed by one state per step (T+1 states, T steps).")
        major = lambda a: np.swapaxes(np.asarray(a), 0, 1)  # noqa: E731  time-major -> episode-major
        pos = major(jax.vmap(jax.vmap(env.positions))(states))
        vel = major(jax.vmap(jax.vmap(env.velocities))(states))
        done = np.asarray(steps.terminated) | np.asarray(steps.truncated)
        num = done.shape[0]
        length = np.where(done.any(0), done.argmax(0) + 1, num)
        last = length - 1
        pick = lambda a: np.asarray(a)[last, np.arange(len(last))]  # noqa: E731
        obstacles = jax.tree.map(lambda a: np.asarray(a)[0], states.layout.obstacles)
        return cls(
            pos=pos, vel=vel, heading=major(states.heading), readings=major(states.readings),
            force=major(steps.info["force"]), reward=major(steps.reward),
            terms={k: major(steps.info[f"reward/{k}"]) for k in rewards.TERMS},
            length=length, success=pick(steps.info["success"]).astype(bool),
            collision=pick(steps.info["collision"]).astype(bool),
            target=np.asarray(states.layout.target)[0], obstacles=obstacles, frame="world",
        )

    @classmethod
    def from_observations(cls, env: FlockEnv, obs, action, reward, length, terminated, success=None,
                          params: Params | None = None) -> Trajectory:
        """From what an agent sees: observations ``(E, T+1, n, obs_size)``, actions ``(E, T, n, 2)``,
        rewards ``(E, T, n)``, ``length (E,)`` and the last step's ``terminated (E,)``.

        Positions come out relative to the target (``frame="target"``: observation [0:2] is the target
        minus the agent's position); headings are replayed with the env's rule (towards the target at
        the reset, then the direction of motion, or the force's direction at rest); readings and
        velocities are read off the observation; the reward terms are recomputed from these with
        ``params`` (the env's defaults if None). Obstacles and the map's placement are unknown.
        ``success (E,)`` is used where given; otherwise an episode succeeded when it terminated with every
        agent within ``d_arrive`` of the target and no two agents touching (a collision with an obstacle
        or the map's edge in the very step of arrival cannot be seen in observations and counts as success).
        """
        params = env.default_params if params is None else params
        n, k = env.num_agents, env.num_rays
        obs = np.asarray(obs, np.float32)
        action = np.clip(np.asarray(action, np.float32), -1, 1)
        if obs.ndim != 4 or obs.shape[2:] != (n, env.obs_size):
            raise ValueError(f"from_observations: obs must be (E, T+1, {n}, {env.obs_size}) for arena "
                             f"{env.arena.name}; got {obs.shape}.")
        e, t1 = obs.shape[:2]
        if action.shape != (e, t1 - 1, n, 2):
            raise ValueError(f"from_observations: action must be {(e, t1 - 1, n, 2)}; got {action.shape}.")
        length = np.asarray(length, np.int64)
        terminated = np.asarray(terminated, bool)
        pos = -obs[..., 0:2]
        readings = obs[..., 2 * n:2 * n + k]
        vel = obs[..., 2 * n + k:]
        force = (action[..., 0] + 1) / 2
        angle = np.pi * action[..., 1]
        heading = np.zeros((e, t1, n), np.float32)
        heading[:, 0] = np.arctan2(obs[:, 0, :, 1], obs[:, 0, :, 0])
        for t in range(1, t1):
            speed = np.linalg.norm(vel[:, t], axis=-1)
            moving = np.arctan2(vel[:, t, :, 1], vel[:, t, :, 0])
            heading[:, t] = np.where(speed > 1e-6, moving, np.where(force[:, t - 1] > 0, angle[:, t - 1], heading[:, t - 1]))
        terms = _terms(pos, readings, force, params)
        if success is None:
            final = pos[np.arange(e), length]  # (E, n, 2)
            arrived = np.all(np.linalg.norm(final, axis=-1) < float(params.d_arrive), axis=-1)
            gap = np.linalg.norm(final[:, :, None] - final[:, None], axis=-1) + np.eye(n) * 1e9
            touching = np.any(gap < env.arena.agent_radius[:, None] + env.arena.agent_radius[None], axis=(1, 2))
            success = terminated & arrived & ~touching
        success = np.asarray(success, bool)
        return cls(
            pos=pos, vel=vel, heading=heading, readings=readings, force=force,
            reward=np.asarray(reward, np.float32), terms=terms, length=length, success=success,
            collision=terminated & ~success, target=np.zeros((e, 2), np.float32), obstacles=None, frame="target",
        )

    @classmethod
    def from_transitions(cls, env: FlockEnv, obs, action, reward, next_obs, terminated, episode_start,
                         episode_length, episodes=None, success=None, params: Params | None = None) -> Trajectory:
        """From flat transitions (a demonstration dataset): ``obs``, ``action``, ``reward``, ``next_obs``,
        ``terminated`` with a leading transition axis, episode e being transitions
        ``episode_start[e] : episode_start[e] + episode_length[e]``. ``episodes`` picks episodes by index
        (all if None); ``success`` (one flag per episode of the dataset) is used where given. See
        :meth:`from_observations` for what can be recovered.
        """
        start = np.asarray(episode_start, np.int64)
        lengths = np.asarray(episode_length, np.int64)
        picked = np.arange(len(start)) if episodes is None else np.asarray(episodes, np.int64)
        if picked.size == 0 or picked.min() < 0 or picked.max() >= len(start):
            raise ValueError(f"from_transitions: episode indices must lie in [0, {len(start) - 1}]; got {picked.tolist()}.")
        obs, action, reward, next_obs = (np.asarray(a) for a in (obs, action, reward, next_obs))
        terminated = np.asarray(terminated, bool)
        t = int(lengths[picked].max())
        e = len(picked)
        o = np.zeros((e, t + 1) + obs.shape[1:], np.float32)
        a = np.zeros((e, t) + action.shape[1:], np.float32)
        r = np.zeros((e, t) + reward.shape[1:], np.float32)
        for j, ep in enumerate(picked):
            s, m = start[ep], lengths[ep]
            o[j, :m] = obs[s:s + m]
            o[j, m:] = next_obs[s + m - 1]
            a[j, :m] = action[s:s + m]
            r[j, :m] = reward[s:s + m]
        flags = None if success is None else np.asarray(success, bool)[picked]
        return cls.from_observations(env, o, a, r, lengths[picked], terminated[start[picked] + lengths[picked] - 1],
                                     flags, params)


def _terms(pos, readings, force, params: Params) -> dict[str, np.ndarray]:
    """The six unweighted reward terms (E, T, n) of steps between states pos (E, T+1, n, 2), as ``FlockEnv.step``
    computes them (r_nav and r_flock in ``params.unit`` pixels per unit)."""
    pos, readings, force = jnp.asarray(pos), jnp.asarray(readings), jnp.asarray(force)
    n = pos.shape[2]
    both = lambda f: jax.vmap(jax.vmap(f))  # noqa: E731  over episodes and steps
    d_target = jnp.linalg.norm(pos, axis=-1)  # the target is at the origin of this frame
    d_flock = both(rewards.flock_distance)(pos)
    terms = {
        "nav": params.unit * rewards.nav(d_target[:, :-1], d_target[:, 1:]),
        "flock": params.unit * rewards.flock(d_flock[:, :-1], d_flock[:, 1:], params.th_flock),
        "col": both(lambda r: rewards.col(r, params.th_col))(readings[:, 1:]),
        "cross": both(lambda p: rewards.cross(p, params.th_cross))(pos[:, 1:]),
        "time": jnp.broadcast_to(rewards.time(n), force.shape),
        "stab": rewards.stab(force),
    }
    return {name: np.asarray(v, np.float32) for name, v in terms.items()}


def simulate(env: FlockEnv, policy_fn: Callable[[jax.Array], jax.Array], key: jax.Array, num_episodes: int,
             params: Params | None = None) -> tuple[State, Step]:
    """Run ``num_episodes`` episodes at once (jit, batched) for ``params.max_steps`` steps, episode ``e`` from
    ``env.reset(split(key, num_episodes)[e])`` as an evaluation from ``key`` plays them (``mjflock.rollout``).

    ``policy_fn(obs (E, n, obs_size)) -> action (E, n, 2)`` must be traceable by JAX (actions are clipped to
    [-1, 1]). An episode that ends is frozen: its state no longer changes. Returns the states (leaves
    ``(T+1, E, ...)``, the reset first) and the steps (``(T, E, ...)``); the compiled program is kept for the next
    call with the same arguments.
    """
    params = env.default_params if params is None else params
    if num_episodes < 1:
        raise ValueError(f"simulate: num_episodes must be at least 1, not {num_episodes}.")
    return _compiled(env, policy_fn, int(num_episodes), int(params.max_steps))(key, params)


@functools.lru_cache(maxsize=16)
def _compiled(env: FlockEnv, policy_fn, num_episodes: int, num_steps: int):
    @jax.jit
    def run(key, params):
        def act(obs, carry, t):
            return policy_fn(obs), carry

        first, _, (states, outs) = episodes(env, act, jax.random.split(key, num_episodes), params, num_steps,
                                            keep=lambda state, action, nxt, out, alive: (nxt, out))
        states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, states)
        return states, outs

    return run


def rollout(env: FlockEnv, policy_fn: Callable[[jax.Array], jax.Array], key: jax.Array, num_episodes: int,
            params: Params | None = None) -> Trajectory:
    """:func:`simulate`, as a :class:`Trajectory`."""
    return Trajectory.from_rollout(env, *simulate(env, policy_fn, key, num_episodes, params))


def record_policy(env: FlockEnv, policy_fn: Callable[[jax.Array], jax.Array], key: jax.Array, num_episodes: int,
                  path: str | os.PathLike, params: Params | None = None) -> Path:
    """Run ``num_episodes`` episodes with ``policy_fn`` (see :func:`rollout`) and write them to ``path``."""
    return record_rollout(env, rollout(env, policy_fn, key, num_episodes, params), path, params)


def blueprint(env: FlockEnv) -> rrb.Blueprint:
    """The layout a written file opens on: the arena in 3D (with the episode log) beside the time series."""
    half = env.arena.map_size / 2
    eye = rrb.EyeControls3D(position=(0.0, -1.35 * half, 2.2 * half), look_target=(0.0, 0.0, 0.0), eye_up=(0, 0, 1))
    world = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name="arena", eye_controls=eye),
        rrb.TextLogView(origin="episodes", name="episodes"),
        row_shares=[5, 1],
    )
    series = [rrb.TimeSeriesView(origin="reward/total", name="reward (weighted sum)")]
    series += [rrb.TimeSeriesView(origin=f"reward/{term}", name=f"reward/{term}") for term in rewards.TERMS]
    series += [rrb.TimeSeriesView(origin="speed", name="speed (units/step)"),
               rrb.TimeSeriesView(origin="force", name="force |F|"),
               rrb.TimeSeriesView(origin="rangefinder", name="rangefinder readings"),
               rrb.TimeSeriesView(origin="episode", name="per episode")]
    return rrb.Blueprint(
        rrb.Horizontal(world, rrb.Grid(*series), column_shares=[3, 2]),
        rrb.TimePanel(timeline="step"),
        collapse_panels=True,
    )


def record_rollout(env: FlockEnv, traj: Trajectory, path: str | os.PathLike, params: Params | None = None,
                   trail: int | None = None) -> Path:
    """Write the episodes of ``traj`` to the ``.rrd`` file ``path`` (its folder is created) and return the path.

    ``params`` gives d_arrive for the arrival circle and th_col for the ray colours (the env's defaults if
    None); ``trail`` keeps only each agent's last ``trail`` steps in its trail (the whole episode if None).
    """
    params = env.default_params if params is None else params
    if isinstance(env, ArenaSetEnv):
        raise ValueError(f"record_rollout: {env.arena.name} is a set of arenas, whose shapes differ per episode; "
                         "record episodes of one member arena: env.members[i].")
    if not isinstance(traj, Trajectory):
        raise TypeError(f"record_rollout: traj must be a viz.record.Trajectory, not {type(traj).__name__}; build one "
                        "with Trajectory.from_rollout or Trajectory.from_transitions.")
    if traj.num_agents != env.num_agents or traj.readings.shape[-1] != env.num_rays:
        raise ValueError(f"record_rollout: the trajectory has {traj.num_agents} agents and {traj.readings.shape[-1]} "
                         f"rays but arena {env.arena.name} has {env.num_agents} and {env.num_rays}; record it with its "
                         "own arena.")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
    rec.save(path, default_blueprint=blueprint(env))
    try:
        _log_static(rec, env, traj)
        offsets = np.concatenate([[0], np.cumsum(traj.length + 1)[:-1]])
        _log_episodes(rec, env, traj, offsets, params)
        _log_world(rec, env, traj, offsets, params, trail)
        _log_series(rec, env, traj, offsets)
    finally:
        rec.disconnect()  # writes the file's footer: without it the file does not open
    return path


def _log_static(rec: rr.RecordingStream, env: FlockEnv, traj: Trajectory):
    a = env.arena
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    n = env.num_agents
    for i, color in enumerate(agent_colors(n)):
        for prefix in ("speed", "force") + tuple(f"reward/{t}" for t in ("total",) + rewards.TERMS):
            rec.log(f"{prefix}/agent{i}", rr.SeriesLines(colors=[color], names=[f"agent{i}"]), static=True)
        for k in range(env.num_rays):
            rec.log(f"rangefinder/agent{i}/ray{k}", rr.SeriesLines(colors=[color], names=[f"agent{i} ray{k}"]),
                    static=True)
    if traj.frame != "world":
        return
    half = a.map_size / 2
    corners = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0], [-half, -half, 0]])
    rec.log("world/map", rr.LineStrips3D([corners], colors=[(40, 40, 40)], radii=[0.05]), static=True)
    z = _heights(a, a.static_geom)
    nr = len(a.static_round_pos)
    if nr:
        rec.log("world/walls/round", rr.Cylinders3D(
            centers=np.c_[a.static_round_pos, z[:nr].mean(1)], radii=a.static_round_radius,
            lengths=z[:nr, 1] - z[:nr, 0], colors=[_WALL], fill_mode="solid"), static=True)
    if len(a.static_square_pos):
        rec.log("world/walls/square", _boxes(a.static_square_pos, a.static_square_half, a.static_square_yaw, z[nr:],
                                              _WALL), static=True)


def _heights(arena, geoms) -> np.ndarray:
    """(G, 2) bottom and top z of the given geoms in the MJCF (a capsule's straight part, a sphere's diameter)."""
    m = arena.model
    out = np.zeros((len(geoms), 2))
    for j, g in enumerate(geoms):
        z = float(geom_world_pos(m, int(g))[2])
        half = {mujoco.mjtGeom.mjGEOM_BOX: 2, mujoco.mjtGeom.mjGEOM_CAPSULE: 1}.get(m.geom_type[g], 0)
        out[j] = z - m.geom_size[g, half], z + m.geom_size[g, half]
    return out


def _yaw_quaternions(yaw) -> np.ndarray:
    """(G, 4) xyzw quaternions of turns by ``yaw`` about z."""
    yaw = np.asarray(yaw, float)
    return np.c_[np.zeros((len(yaw), 2)), np.sin(yaw / 2), np.cos(yaw / 2)]


def _boxes(pos, half, yaw, z, color) -> rr.Boxes3D:
    return rr.Boxes3D(centers=np.c_[pos, z.mean(1)], half_sizes=np.c_[half, (z[:, 1] - z[:, 0]) / 2],
                      quaternions=_yaw_quaternions(yaw), colors=[color], fill_mode="solid")


def _circle(centre, radius, z, segments=64) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, segments + 1)
    return np.c_[centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(segments + 1, z)]


def _log_episodes(rec: rr.RecordingStream, env: FlockEnv, traj: Trajectory, offsets, params: Params):
    """What changes once per episode, sent at each episode's first state: target, obstacles, outcome."""
    a = env.arena
    e_count = traj.num_episodes
    times = [rr.TimeColumn("step", sequence=offsets), rr.TimeColumn("episode", sequence=np.arange(e_count))]
    ones = np.ones(e_count, np.int64)
    rec.log("world/target", rr.Cylinders3D.from_fields(colors=[_TARGET], radii=[0.2], lengths=[0.02],
                                                       labels=["target"]), static=True)
    rec.send_columns("world/target", indexes=times, columns=rr.Cylinders3D.columns(
        centers=np.c_[traj.target, np.full(e_count, 0.01)]).partition(ones))
    rec.log("world/target/arrival", rr.LineStrips3D.from_fields(colors=[_TARGET], radii=[0.04]), static=True)
    circles = np.stack([_circle(t, float(params.d_arrive), 0.02) for t in traj.target])
    rec.send_columns("world/target/arrival", indexes=times,
                     columns=rr.LineStrips3D.columns(strips=circles).partition(ones))
    ob = traj.obstacles
    if ob is not None and ob.circle_pos.shape[1]:
        z = _heights(a, a.round_geom)
        g = ob.circle_pos.shape[1]
        rec.log("world/obstacles/round", rr.Cylinders3D.from_fields(colors=[_OBSTACLE], fill_mode="solid"), static=True)
        rec.send_columns("world/obstacles/round", indexes=times, columns=rr.Cylinders3D.columns(
            centers=np.c_[ob.circle_pos.reshape(-1, 2), np.tile(z.mean(1), e_count)],
            radii=ob.circle_radius.reshape(-1), lengths=np.tile(z[:, 1] - z[:, 0], e_count),
        ).partition(np.full(e_count, g)))
    if ob is not None and ob.box_pos.shape[1]:
        z = _heights(a, a.square_geom)
        g = ob.box_pos.shape[1]
        rec.log("world/obstacles/square", rr.Boxes3D.from_fields(colors=[_OBSTACLE], fill_mode="solid"), static=True)
        rec.send_columns("world/obstacles/square", indexes=times, columns=rr.Boxes3D.columns(
            centers=np.c_[ob.box_pos.reshape(-1, 2), np.tile(z.mean(1), e_count)],
            half_sizes=np.c_[ob.box_half.reshape(-1, 2), np.tile((z[:, 1] - z[:, 0]) / 2, e_count)],
            quaternions=_yaw_quaternions(ob.box_yaw.reshape(-1)),
        ).partition(np.full(e_count, g)))

    returns, flock, force = traj.episode_return, traj.flock_distance, traj.episode_force
    lines, levels = [], []
    for e in range(e_count):
        outcome = "success" if traj.success[e] else "collision" if traj.collision[e] else "time limit"
        lines.append(f"episode {e}: {outcome} after {traj.length[e]} steps, return {returns[e]:.3f}, "
                     f"flock distance {flock[e]:.2f}, force {force[e]:.1f}")
        levels.append("INFO" if traj.success[e] else "WARN")
    rec.send_columns("episodes", indexes=times, columns=rr.TextLog.columns(text=lines, level=levels))

    last = offsets + traj.length
    times = [rr.TimeColumn("step", sequence=last), rr.TimeColumn("episode", sequence=np.arange(e_count))]
    summary = {"return": returns, "length": traj.length, "success": traj.success, "collision": traj.collision,
               "flock_distance": flock, "force": force}
    for name, values in summary.items():
        rec.send_columns(f"episode/{name}", indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def _state_rows(traj: Trajectory, offsets):
    """(episode, t) of every logged state, and their global step and episode timelines."""
    ep = np.concatenate([np.full(n + 1, e) for e, n in enumerate(traj.length)])
    t = np.concatenate([np.arange(n + 1) for n in traj.length])
    return ep, t, [rr.TimeColumn("step", sequence=offsets[ep] + t), rr.TimeColumn("episode", sequence=ep)]


def _log_world(rec: rr.RecordingStream, env: FlockEnv, traj: Trajectory, offsets, params: Params, trail: int | None):
    a = env.arena
    n, k = env.num_agents, env.num_rays
    ep, t, times = _state_rows(traj, offsets)
    rows = len(ep)
    z = a.agent_height
    pos = traj.pos[ep, t]  # (S, n, 2)
    colors = agent_colors(n)
    rec.send_columns("world/agents", indexes=times, columns=rr.Points3D.columns(
        positions=np.c_[pos.reshape(-1, 2), np.full(rows * n, z)],
        radii=np.tile(a.agent_radius, rows), colors=np.tile(colors, (rows, 1)),
        labels=np.tile([f"agent{i}" for i in range(n)], rows),
    ).partition(np.full(rows, n)))

    heading = traj.heading[ep, t].reshape(-1)
    flat = pos.reshape(-1, 2)
    origin = np.asarray(sensors.ray_origins(flat, heading, a.ray_offset))  # (S*n, K, 2)
    direction = np.asarray(sensors.ray_directions(heading, a.ray_angle))
    reading = traj.readings[ep, t].reshape(-1, k)
    hit = origin + reading[..., None] * direction
    strips = np.stack([origin, hit], axis=-2).reshape(-1, 2, 2)
    strips = np.concatenate([strips, np.full(strips.shape[:-1] + (1,), z)], axis=-1)
    near = reading.reshape(-1) < float(params.th_col)
    far = reading.reshape(-1) >= a.ray_range - 1e-6
    ray_colors = np.c_[np.repeat(np.tile(colors, (rows, 1)), k, axis=0), np.full(len(near), 200)].astype(np.uint8)
    ray_colors[far] = _RAY_FAR
    ray_colors[near] = _RAY_NEAR
    rec.send_columns("world/rays", indexes=times, columns=rr.LineStrips3D.columns(
        strips=strips, colors=ray_colors, radii=np.full(len(near), 0.02),
        labels=[f"{r:.2f}" for r in reading.reshape(-1)],
    ).partition(np.full(rows, n * k)))

    window = None if trail is None else max(int(trail), 1)
    trails = []
    for e_, t_ in zip(ep, t, strict=True):
        lo = 0 if window is None else max(0, t_ - window)
        path = traj.pos[e_, lo:t_ + 1]  # (m, n, 2)
        for i in range(n):
            trails.append(np.c_[path[:, i], np.full(len(path), z)])
    rec.send_columns("world/trails", indexes=times, columns=rr.LineStrips3D.columns(
        strips=trails, colors=np.tile(colors, (rows, 1)), radii=np.full(rows * n, 0.04),
    ).partition(np.full(rows, n)))


def _log_series(rec: rr.RecordingStream, env: FlockEnv, traj: Trajectory, offsets):
    n, k = env.num_agents, env.num_rays
    ep = np.concatenate([np.full(n_, e) for e, n_ in enumerate(traj.length)])
    t = np.concatenate([np.arange(n_) for n_ in traj.length])  # step t leads from state t to state t+1
    times = [rr.TimeColumn("step", sequence=offsets[ep] + t + 1), rr.TimeColumn("episode", sequence=ep)]
    series = {"reward/total": traj.reward[ep, t], "force": traj.force[ep, t],
              "speed": np.linalg.norm(traj.vel[ep, t + 1], axis=-1)}
    series.update({f"reward/{name}": traj.terms[name][ep, t] for name in rewards.TERMS})
    for prefix, values in series.items():
        for i in range(n):
            rec.send_columns(f"{prefix}/agent{i}", indexes=times, columns=rr.Scalars.columns(scalars=values[:, i]))
    readings = traj.readings[ep, t + 1]
    for i in range(n):
        for j in range(k):
            rec.send_columns(f"rangefinder/agent{i}/ray{j}", indexes=times,
                             columns=rr.Scalars.columns(scalars=readings[:, i, j]))
