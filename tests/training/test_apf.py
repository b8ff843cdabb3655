"""The APF demonstrator: its field on hand-made observations, determinism, and a success-rate guard."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from training import apf, demos
from training.core import evaluate

# The field's geometry is checked on hand-made observations of 3 agents and 7 rays (obs_size 15).
RAYS = np.deg2rad(np.arange(-90, 91, 30)).astype(np.float32)
RANGE = 5.0

# Measured on the 200 episodes of seed 0 (2-core CPU, jax 0.10.2): standard 0.775, worse 0.695.
# The band allows a few episodes to flip where floating point differs (another jax, another CPU);
# a change to the controller that moves its success by more than 4 points fails.
REGRESSION = {"standard": 0.775, "worse": 0.695}
BAND = 0.04

# Jitted once per shape: op-by-op dispatch of the field costs seconds on a busy CPU.
apf_action = jax.jit(apf.apf_action)


def make_obs(to_target, others=((0.0, 2.0), (0.0, -2.0)), readings=None, vel=(0.0, 0.0)):
    """One agent's observation; by default the others sit 2 apart on either side (no separation, no cohesion)."""
    readings = np.full(7, RANGE) if readings is None else np.asarray(readings, float)
    return np.concatenate([to_target, np.ravel(others), readings, vel]).astype(np.float32)


def direction(action):
    """World direction of an action's force."""
    angle = np.pi * action[1]
    return np.array([np.cos(angle), np.sin(angle)])


def single(config, obs):
    """Action of one agent; the observation is repeated for the three agents."""
    return np.asarray(apf_action(config, jnp.asarray(np.stack([obs] * 3)), RAYS))[0]


@pytest.fixture(scope="module")
def episodes(env):
    # The same chunk size and trajectories flag as tests/training/test_demos.py: one compile for both.
    out = {}
    for setting in REGRESSION:
        policy_fn, policy_params = apf.apf_policy(env, apf.preset(setting))
        out[setting] = apf.rollout_episodes(env, policy_fn, jax.random.PRNGKey(0), 200, policy_params=policy_params,
                                            trajectories=True, chunk_size=100)
    return out


def test_preset_names_and_unknown_setting():
    assert set(apf.PRESETS) == {"standard", "worse"}
    assert apf.preset("standard") == apf.APFConfig()
    with pytest.raises(ValueError, match="unknown APF setting 'best': choose one of standard, worse"):
        apf.preset("best")


def test_config_refuses_negative_gains():
    with pytest.raises(ValueError, match="APFConfig.obstacle_gain must be a number >= 0"):
        apf.APFConfig(obstacle_gain=-1.0).validate()
    with pytest.raises(ValueError, match="APFConfig.speed must be positive"):
        apf.APFConfig(speed=0.0).validate()


def test_alone_at_rest_full_force_towards_target():
    # Nothing in sight: desired velocity = speed * unit(to_target) = 0.5 * (0.6, 0.8); from rest the gap
    # is 0.5, so the force is min(1, response 2 * 0.5) = 1 (a0 = 1) at the target's angle.
    a = single(apf.APFConfig(), make_obs((3.0, 4.0)))
    np.testing.assert_allclose(a[0], 1.0, atol=1e-6)
    np.testing.assert_allclose(direction(a), [0.6, 0.8], atol=1e-6)


def test_cruising_at_desired_velocity_needs_no_force():
    a = single(apf.APFConfig(), make_obs((0.0, 10.0), vel=(0.0, 0.5)))
    np.testing.assert_allclose(a[0], -1.0, atol=1e-5)


def test_obstacle_ahead_turns_towards_the_target_side():
    # Moving +x towards the target at (10, 1); the middle ray (straight ahead) reads 1.0: repulsion
    # 1/1 - 1/3 = 2/3 straight back, the sidestep 0.9 * 2/3 perpendicular, on the target's (+y) side.
    readings = [RANGE] * 3 + [1.0] + [RANGE] * 3
    a = single(apf.APFConfig(), make_obs((10.0, 1.0), readings=readings, vel=(0.5, 0.0)))
    d = direction(a)
    assert d[0] < 0 and d[1] > 0
    mirrored = single(apf.APFConfig(), make_obs((10.0, -1.0), readings=readings, vel=(0.5, 0.0)))
    assert direction(mirrored)[1] < 0


def test_heading_comes_from_velocity_not_target():
    # Moving +y while the target lies along +x: the left-most ray (heading - 90 deg) points along +x,
    # so an obstacle it reads close pushes the agent towards -x, against the target.
    readings = [0.5] + [RANGE] * 6
    cfg = dataclasses.replace(apf.APFConfig(), tangent_gain=0.0)
    a = single(cfg, make_obs((10.0, 0.0), readings=readings, vel=(0.0, 0.5)))
    assert direction(a)[0] < 0


def test_separation_and_cohesion():
    cfg = dataclasses.replace(apf.APFConfig(), goal_gain=0.0)
    # Another agent 0.5 to the east: pushed west.
    a = single(cfg, make_obs((10.0, 0.0), others=((0.5, 0.0), (0.0, -1.2))))
    assert direction(a)[0] < -0.5
    # Both others far to the north: the flock centre (8/3 north) is past cohesion_distance: pulled north.
    a = single(cfg, make_obs((10.0, 0.0), others=((-0.5, 4.0), (0.5, 4.0))))
    assert direction(a)[1] > 0.9 and a[0] > -1.0


def test_actions_in_range_batched_and_deterministic(env, episodes):
    obs = episodes["standard"]["obs"][:4, :3]  # (env, step, agent, obs): real observations, perturbed
    obs = jnp.asarray(obs + np.random.default_rng(4).normal(size=obs.shape).astype(np.float32))
    a1 = apf_action(apf.APFConfig(), obs, env.arena.ray_angle)
    a2 = apf_action(apf.APFConfig(), obs, env.arena.ray_angle)
    assert a1.shape == (4, 3, env.num_agents, 2)
    assert np.all(np.abs(np.asarray(a1)) <= 1.0)
    np.testing.assert_array_equal(np.asarray(a1), np.asarray(a2))
    per_env = jax.jit(jax.vmap(lambda o: apf.apf_action(apf.APFConfig(), o, env.arena.ray_angle)))(obs)
    np.testing.assert_allclose(np.asarray(per_env), np.asarray(a1), atol=1e-6)


def test_wrong_observation_size_is_refused():
    with pytest.raises(ValueError, match="do not fit 7 rays"):
        apf.apf_action(apf.APFConfig(), jnp.zeros((3, 14)), RAYS)


@pytest.mark.parametrize("setting", sorted(REGRESSION))
def test_success_rate_regression(episodes, setting):
    rate = float(np.mean(episodes[setting]["success"]))
    assert abs(rate - REGRESSION[setting]) <= BAND, f"{setting}: success {rate:.3f}, measured {REGRESSION[setting]}"


def test_worse_is_worse(episodes):
    assert episodes["standard"]["success"].mean() > episodes["worse"]["success"].mean() + 0.05


def test_rollout_masks_freeze_each_episode_at_its_end(env, episodes):
    ep = episodes["standard"]
    valid, term, trunc = ep["valid"], ep["terminated"], ep["truncated"]
    length = ep["length"]
    steps = np.arange(valid.shape[1])
    np.testing.assert_array_equal(valid, steps[None] < length[:, None])  # valid is a prefix
    last = (length - 1)[:, None]
    ended = (term | trunc) & valid
    np.testing.assert_array_equal(ended, steps[None] == last)  # only the last valid step ends it
    rows = np.arange(len(length))
    np.testing.assert_array_equal(trunc[rows, length - 1], length == env.default_params.max_steps)
    assert not np.any(ep["success"] & ep["collision"])
    # Within an episode the next observation is the following step's observation.
    within = valid[:, 1:]
    np.testing.assert_array_equal(ep["next_obs"][:, :-1][within], ep["obs"][:, 1:][within])
    # Frozen: after the end the state (hence the observation) no longer changes.
    after = ~valid[:, 1:] & ~valid[:, :-1]
    np.testing.assert_array_equal(ep["obs"][:, 1:][after], ep["obs"][:, :-1][after])


def test_same_key_same_episodes_bit_for_bit(env, episodes):
    again = demos.generate_demos(env, "standard", 200, seed=0, chunk_size=100, verbose=False)
    ep = episodes["standard"]
    np.testing.assert_array_equal(again.obs, ep["obs"][ep["valid"]])
    np.testing.assert_array_equal(again.action, ep["action"][ep["valid"]])
    np.testing.assert_array_equal(again.episode_success, ep["success"])


# Each summarized metric and the per-episode value it is the mean of.
SUMMARIZED = {"success_rate": "success", "return": "return", "flock_distance": "flock_distance", "length": "length",
              "force": "force"}


def test_summarize_means_over_episodes(episodes):
    ep = episodes["standard"]
    summary = apf.summarize(ep)
    assert set(summary) == set(SUMMARIZED) == set(evaluate.METRICS)
    for metric, per_episode in SUMMARIZED.items():
        assert summary[metric] == pytest.approx(float(np.mean(ep[per_episode]))), metric
    assert 10 < summary["length"] < 100 and summary["flock_distance"] > 0 and summary["force"] > 0
    # Numbers whose mean differs from their sum, median, max and min: only the mean gives these.
    made = {"success": np.array([True, False, False, False]), "collision": np.array([False, True, True, False]),
            "return": np.array([1.0, 2.0, 3.0, 10.0]), "flock_distance": np.array([0.5, 0.5, 1.0, 4.0]),
            "length": np.array([10, 20, 30, 100], np.int32), "force": np.array([1.0, 1.0, 2.0, 8.0])}
    assert apf.summarize(made) == pytest.approx({"success_rate": 0.25, "return": 4.0, "flock_distance": 1.5,
                                                 "length": 40.0, "force": 3.0})


@pytest.mark.slow  # a rollout program of its own: 45 s on a 2-core CPU, for CI's 15 minutes
def test_rollout_pads_the_last_chunk_and_trims_the_padding(env):
    """5 episodes in chunks of 2 (the last one padded) are the 5 episodes of one chunk of 5, in the same order."""
    policy_fn, policy_params = apf.apf_policy(env, apf.preset("standard"))
    done = []
    chunked = apf.rollout_episodes(env, policy_fn, jax.random.PRNGKey(7), 5, policy_params=policy_params,
                                   trajectories=True, chunk_size=2, progress=done.append)
    whole = apf.rollout_episodes(env, policy_fn, jax.random.PRNGKey(7), 5, policy_params=policy_params,
                                 trajectories=True, chunk_size=5)
    assert done == [2, 2, 1]
    assert set(chunked) == set(whole) == set(evaluate.EPISODE_METRICS) | set(evaluate.TRAJECTORY_FIELDS)
    for name, a in whole.items():
        assert a.shape[0] == 5 and chunked[name].shape == a.shape, name
        np.testing.assert_allclose(chunked[name], a, rtol=1e-6, atol=1e-6, err_msg=name)
    assert len(set(whole["length"].tolist())) > 1  # the episodes differ: an order mix-up would show


@pytest.mark.slow
@pytest.mark.parametrize("setting,target", [("standard", 0.80), ("worse", 0.72)])
def test_tuned_success_rates_on_5000_fresh_episodes(env, setting, target):
    # The tuning targets (the paper's 0.803 and 0.724), on episodes no setting was tuned on.
    summary = apf.evaluate_apf(env, apf.preset(setting), jax.random.PRNGKey(2027), 5000)
    assert abs(summary["success_rate"] - target) <= 0.02, summary
