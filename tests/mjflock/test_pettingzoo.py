"""The PettingZoo wrapper: PettingZoo's own API and seed tests, plus what they do not check."""

import importlib.util
import sys

import jax
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import mjflock
from mjflock import ASSETS, Params
from mjflock.pettingzoo import ParallelFlockEnv, compiled


def _rollout(env, actions, seed):
    """Observations of every step over a fixed action sequence, resetting (unseeded) when an episode ends."""
    obs, _ = env.reset(seed=seed)
    seen = [np.stack([obs[a] for a in env.possible_agents])]
    for act in actions:
        if not env.agents:
            obs, _ = env.reset()
        else:
            obs, *_ = env.step({a: act[i] for i, a in enumerate(env.agents)})
        seen.append(np.stack([obs[a] for a in env.possible_agents]))
    return np.stack(seen)


def test_parallel_api():
    parallel_api_test(ParallelFlockEnv("flocking", seed=0), num_cycles=150)


def test_parallel_seed():
    parallel_seed_test(lambda: ParallelFlockEnv("flocking"), num_cycles=50)


def test_same_seed_same_actions_same_observations_over_many_steps():
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 3, 2)).astype(np.float32)
    a = _rollout(ParallelFlockEnv("flocking"), actions, seed=7)
    b = _rollout(ParallelFlockEnv("flocking"), actions, seed=7)
    c = _rollout(ParallelFlockEnv("flocking"), actions, seed=8)
    assert a.shape == (31, 3, 15)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], c[0]), "a different seed must draw a different layout"
    assert not np.array_equal(a[0], a[-1]), "the agents must move"


def test_matches_the_jax_env_step_for_step():
    env, reset, step = compiled(mjflock.resolve_arena("flocking"))
    pz = ParallelFlockEnv("flocking")
    obs, _ = pz.reset(seed=3)
    state = reset(jax.random.split(jax.random.PRNGKey(3))[1], env.default_params)
    np.testing.assert_array_equal(np.stack([obs[a] for a in pz.possible_agents]), state.obs)
    action = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, -0.5]], np.float32)
    for _ in range(3):
        obs, rewards, term, trunc, infos = pz.step({a: action[i] for i, a in enumerate(pz.possible_agents)})
        state, out = step(state, action, env.default_params)
        assert [rewards[a] for a in pz.possible_agents] == np.asarray(out.reward).tolist()
        np.testing.assert_array_equal(np.stack([obs[a] for a in pz.possible_agents]), out.obs)
        assert infos["agent_2"]["reward/stab"] == float(out.info["reward/stab"][2])
        assert infos["agent_0"]["success"] is bool(out.info["success"])
    np.testing.assert_array_equal(pz.state(), np.asarray(out.obs).reshape(-1))


def test_episode_ends_for_all_agents_together():
    env = ParallelFlockEnv("flocking", seed=1)
    env.reset()
    straight = {a: np.array([1.0, 0.0], np.float32) for a in env.possible_agents}  # full force east: hits the wall
    steps = 0
    while env.agents and steps < 200:
        _, _, term, trunc, _ = env.step(straight)
        steps += 1
    assert steps < 100 and env.agents == []
    assert len(set(term.values())) == 1 and len(set(trunc.values())) == 1 and (term["agent_0"] or trunc["agent_0"])
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(straight)


def test_spaces_contain_a_random_rollout():
    env = ParallelFlockEnv("flocking", seed=2)
    arena = env.env.arena
    space = env.observation_space("agent_0")
    assert space is env.observation_space("agent_0")
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert space.high[2 * arena.num_agents:-2].tolist() == [arena.ray_range] * arena.num_rays
    for a in env.possible_agents:
        env.action_space(a).seed(5)
    obs, _ = env.reset()
    for _ in range(250):
        if not env.agents:
            obs, _ = env.reset()
        assert all(env.observation_space(a).contains(obs[a]) for a in env.possible_agents), obs
        assert env.state_space.contains(env.state())
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def test_user_arena_path_and_params_set_the_bounds():
    path = str(ASSETS / "flocking.xml")
    env = ParallelFlockEnv(path, params=Params(speed_max=0.4), seed=0)
    assert env.env.arena.path == path and env.params.speed_max == 0.4
    space = env.observation_space("agent_1")
    assert space.high[0] == pytest.approx(36.8) and space.high[-1] == pytest.approx(0.4, rel=1e-4)
    obs, _ = env.reset()
    fastest = 0.0
    for _ in range(20):
        if not env.agents:
            obs, _ = env.reset()
        assert all(space.contains(obs[a]) for a in env.possible_agents)
        fastest = max(fastest, *(np.abs(obs[a][-2:]).max() for a in env.possible_agents))
        obs, *_ = env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    assert 0.39 < fastest <= 0.4 * (1 + 1e-5), "full force must reach the lowered speed cap, and no more"


def test_rgb_array_render_draws_the_current_state():
    from mjflock import render

    env = ParallelFlockEnv("flocking", seed=0, render_mode="rgb_array")
    assert "rgb_array" in env.metadata["render_modes"]
    with pytest.raises(RuntimeError, match="call reset"):
        env.render()
    env.reset(seed=4)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(first, render.render_state(env.env, env._state, trail=render.positions(
        env.env, env._state.qpos)[None]))
    for _ in range(3):
        env.step({a: np.array([1.0, -0.5], np.float32) for a in env.agents})
    moved = env.render()
    assert not np.array_equal(first, moved)
    path = np.stack(env._trail)
    assert path.shape == (4, 3, 2), "the paths since the reset"
    np.testing.assert_array_equal(moved, render.render_state(env.env, env._state, trail=path))
    with pytest.raises(RuntimeError, match="render_mode='rgb_array'"):
        ParallelFlockEnv("flocking", seed=0).render()


def test_refuses_bad_input():
    with pytest.raises(ValueError, match="opens no window.*viz.replay"):
        ParallelFlockEnv("flocking", render_mode="human")
    env = ParallelFlockEnv("flocking")
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['agent_2'\]"):
        env.step({"agent_0": np.zeros(2), "agent_1": np.zeros(2)})
    with pytest.raises(ValueError, match="agent_1 must be 2 finite numbers"):
        env.step({"agent_0": np.zeros(2), "agent_1": np.zeros(3), "agent_2": np.zeros(2)})
    with pytest.raises(KeyError, match="no agent named 'agent_9'"):
        env.action_space("agent_9")
    with pytest.raises(ValueError, match="non-negative integer"):
        env.reset(seed=-1)


def test_missing_pettingzoo_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pettingzoo", None)
    spec = importlib.util.spec_from_file_location("_mjflock_pettingzoo_probe", mjflock.pettingzoo.__file__)
    with pytest.raises(ImportError, match=r"pip install 'mjflock\[pettingzoo\]'"):
        spec.loader.exec_module(importlib.util.module_from_spec(spec))
