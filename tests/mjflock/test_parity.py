"""MJX dynamics and mjflock's rays against MuJoCo C on the same states."""

import jax
import numpy as np
import pytest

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
