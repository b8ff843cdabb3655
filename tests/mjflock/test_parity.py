"""MJX dynamics and mjflock's rays against MuJoCo C on the same states."""

import re
from pathlib import Path

import jax
import numpy as np
import pytest

import mjflock
from mjflock.reference import CFlockEnv, CReference


@pytest.fixture(scope="module")
def trajectories(env, jit_reset, jit_step):
    """Random-action trajectories over 12 layouts, cut at the first collision."""
    out = []
    for seed in range(12):
        s = jit_reset(jax.random.PRNGKey(seed))
        for t in range(25):
            a = jax.random.uniform(jax.random.PRNGKey(10_000 + 100 * seed + t), (env.num_agents, 2),
                                   minval=-1, maxval=1)
            s2, o = jit_step(s, a)
            if bool(o.info["collision"]):
                break
            out.append((s, a, s2, o))
            s = s2
    assert len(out) > 100
    return out


def test_rays_match_mj_ray(env, trajectories):
    ref = CReference(env.arena)
    worst = 0.0
    hits = 0
    for _, _, s, _ in trajectories:
        ref.place(s.layout.obstacles)
        ref.set_state(np.asarray(s.qpos, np.float64), np.asarray(s.qvel, np.float64))
        expected = ref.rangefinders(np.asarray(env.positions(s)), np.asarray(s.heading))
        worst = max(worst, float(np.abs(expected - np.asarray(s.readings)).max()))
        hits += int((expected < env.arena.ray_range).sum())
    assert hits > 200, "too few rays hit anything for the comparison to mean much"
    assert worst < 2e-5


def test_one_step_matches_mujoco_c(env, trajectories):
    """Motor commands from numpy, integrated by mj_step; rays by mj_ray; rewards and obs in numpy."""
    ref = CFlockEnv(env.arena, env.default_params)
    worst = {"qpos": 0.0, "qvel": 0.0, "obs": 0.0, "reward": 0.0}
    for s, a, s2, out in trajectories:
        ref.reset_from(s)
        ref.d_target, ref.d_flock = np.asarray(s.d_target, np.float64), np.asarray(s.d_flock, np.float64)
        obs, reward, terminated, truncated, _ = ref.step(np.asarray(a, np.float64))
        worst["qpos"] = max(worst["qpos"], float(np.abs(ref.ref.data.qpos - np.asarray(s2.qpos)).max()))
        worst["qvel"] = max(worst["qvel"], float(np.abs(ref.ref.data.qvel - np.asarray(s2.qvel)).max()))
        worst["obs"] = max(worst["obs"], float(np.abs(obs - np.asarray(s2.obs)).max()))
        worst["reward"] = max(worst["reward"], float(np.abs(reward - np.asarray(out.reward)).max()))
        assert terminated == bool(out.terminated) and truncated == bool(out.truncated)
    assert worst["qpos"] < 1e-5 and worst["qvel"] < 1e-5, worst
    assert worst["obs"] < 5e-5 and worst["reward"] < 1e-4, worst


def test_caps_hold(env, trajectories):
    for s, _, s2, _ in trajectories:
        v0, v1 = np.asarray(env.velocities(s)), np.asarray(env.velocities(s2))
        assert np.all(np.linalg.norm(v1, axis=-1) <= env.default_params.speed_max + 1e-5)
        assert np.all(np.linalg.norm(v1 - v0, axis=-1) <= env.default_params.accel_max + 1e-5)


def _ending(ref, pos) -> str:
    """How the reference says an episode at positions ``pos`` ended: 'map', 'agents', 'round', 'box' or 'none'."""
    a, ob = ref.arena, ref.layout.obstacles
    r = a.agent_radius
    if np.any(np.abs(pos) + r[:, None] > a.map_size / 2):
        return "map"
    dij = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(a.num_agents) * 1e9
    if np.any(dij < r[:, None] + r[None]):
        return "agents"
    if len(ob.circle_radius) and np.any(np.linalg.norm(pos[:, None] - ob.circle_pos, axis=-1) - ob.circle_radius
                                        < r[:, None]):
        return "round"
    return "box" if ref._collided(pos) else "none"


def _aim(env, s, kind, k):
    """Full force for each agent towards what ``kind`` names (the target is for the APF), from state ``s``."""
    pos = np.asarray(env.positions(s))
    ob = s.layout.obstacles
    if kind == "box":
        goal = np.asarray(ob.box_pos)[k % len(ob.box_pos)][None]
    elif kind == "round":
        goal = np.asarray(ob.circle_pos)[k % len(ob.circle_pos)][None]
    elif kind == "agents":
        goal = pos.mean(0, keepdims=True)
    else:  # "map": straight out in one of 8 directions
        ang = np.pi * k / 4
        goal = pos + 100.0 * np.array([[np.cos(ang), np.sin(ang)]])
    d = goal - pos
    return np.stack([np.ones(len(pos)), np.arctan2(d[:, 1], d[:, 0]) / np.pi], -1)


@pytest.fixture(scope="module")
def open_env(tmp_path_factory):
    """The paper's arena without its four walls, so that an agent can leave the map without touching one."""
    text = re.sub(r'\s*<geom name="wall_\w+" class="wall"[^>]*/>', "", Path(mjflock.make("flocking").arena.path).read_text())
    path = tmp_path_factory.mktemp("open") / "open.xml"
    path.write_text(text)
    return mjflock.make(str(path))


def test_every_way_an_episode_ends_matches_mujoco_c(env, open_env):
    """Episodes driven into boxes (walls among them), round obstacles, each other and out of a map without walls,
    and the APF's arrivals: at every step MJX and MuJoCo C agree on terminated, truncated, success and reward, and
    each way of ending occurs."""
    from training.apf import apf_policy, preset

    apf, apf_params = apf_policy(env, preset("standard"))
    seen = {}
    for kind in ("box", "round", "agents", "map", "target"):
        e = open_env if kind == "map" else env
        ref = CFlockEnv(e.arena, e.default_params)
        for k in range(16):
            if kind in seen:
                break
            s = e.reset(jax.random.PRNGKey(100 * k + len(seen)))
            ref.reset_from(s)
            for _ in range(e.default_params.max_steps):
                a = np.asarray(apf(apf_params, s.obs[None])[0]) if kind == "target" else _aim(e, s, kind, k)
                s2, out = e.step(s, a)
                _, reward, terminated, truncated, _ = ref.step(np.asarray(a, np.float64))
                assert (terminated, truncated) == (bool(out.terminated), bool(out.truncated)), kind
                pos = ref.positions()
                ending = _ending(ref, pos)
                # At a collision a ray may start a hair from an obstacle's surface, inside it in float32 (reading 0)
                # and outside in float64 (reading 1e-3 at a grazing angle): r_col's cube then differs by ~0.007.
                np.testing.assert_allclose(reward, np.asarray(out.reward), atol=1e-2 if ending != "none" else 2e-4)
                assert bool(out.info["collision"]) == (ending != "none")
                assert bool(out.info["success"]) == (terminated and ending == "none")
                if terminated:
                    if (kind == "target" and ending == "none") or ending == kind:
                        seen[kind] = ending
                    break
                s = s2
    assert set(seen) == {"box", "round", "agents", "map", "target"}, seen
