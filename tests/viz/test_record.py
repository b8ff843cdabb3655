"""rerun logging: trajectories rebuilt from rollouts and from observations, and .rrd files read back."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rerun.chunk import RrdReader

from mjflock import rewards
from viz import record


def test_trajectory_matches_the_env_episode_metrics(rollout):
    steps, traj = rollout.steps, rollout.traj
    last = traj.length - 1
    at_end = lambda key: np.asarray(steps.info[key])[last, np.arange(rollout.episodes)]  # noqa: E731
    np.testing.assert_array_equal(traj.length, at_end("episode/length"))
    np.testing.assert_allclose(traj.episode_return, at_end("episode/return"), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(traj.flock_distance, at_end("episode/flock_distance"), rtol=1e-5)
    np.testing.assert_allclose(traj.episode_force, at_end("episode/force"), rtol=1e-5)
    assert len(set(traj.length.tolist())) > 1, "the test policy should give episodes of different lengths"


def test_observations_alone_recover_positions_headings_and_reward_terms(env, rollout):
    states, steps, traj = rollout.states, rollout.steps, rollout.traj
    obs = np.swapaxes(np.asarray(states.obs), 0, 1)  # (E, T+1, n, obs)
    action = np.asarray(rollout.policy(jnp.asarray(obs[:, :-1])))
    terminated = np.asarray(steps.terminated)[traj.length - 1, np.arange(rollout.episodes)]
    seen = record.Trajectory.from_observations(env, obs, action, traj.reward, traj.length, terminated)
    assert seen.frame == "target" and seen.obstacles is None
    for e, n in enumerate(traj.length):
        np.testing.assert_allclose(seen.pos[e, :n + 1], traj.pos[e, :n + 1] - traj.target[e], atol=1e-4)
        turn = np.angle(np.exp(1j * (seen.heading[e, :n + 1] - traj.heading[e, :n + 1])))
        np.testing.assert_allclose(turn, 0, atol=1e-4)
        np.testing.assert_allclose(seen.readings[e, :n + 1], traj.readings[e, :n + 1], atol=1e-5)
        for name in rewards.TERMS:
            np.testing.assert_allclose(seen.terms[name][e, :n], traj.terms[name][e, :n], atol=1e-4, err_msg=name)
        weights = np.asarray(env.default_params.weights()) / env.arena.map_size
        summed = sum(w * seen.terms[name][e, :n] for w, name in zip(weights, rewards.TERMS, strict=True))
        np.testing.assert_allclose(summed, traj.reward[e, :n], atol=1e-5)
    # Observations cannot show a wall or obstacle hit in the step of arrival: the one allowed difference.
    final = seen.pos[np.arange(rollout.episodes), traj.length]
    arrived = np.all(np.linalg.norm(final, axis=-1) < env.default_params.d_arrive, axis=-1)
    unseen = traj.collision & arrived
    np.testing.assert_array_equal(seen.success & ~unseen, traj.success)
    np.testing.assert_array_equal(seen.collision | unseen, traj.collision)
    told = record.Trajectory.from_observations(env, obs, action, traj.reward, traj.length, terminated, traj.success)
    np.testing.assert_array_equal(told.collision, traj.collision)


def test_flat_transitions_give_the_same_episodes(env, rollout):
    states, steps, traj = rollout.states, rollout.steps, rollout.traj
    obs = np.swapaxes(np.asarray(states.obs), 0, 1)
    action = np.asarray(rollout.policy(jnp.asarray(obs[:, :-1])))
    done = np.asarray(steps.terminated).T
    flat = {k: [] for k in ("obs", "action", "reward", "next_obs", "terminated")}
    for e, n in enumerate(traj.length):
        flat["obs"].append(obs[e, :n])
        flat["next_obs"].append(obs[e, 1:n + 1])
        flat["action"].append(action[e, :n])
        flat["reward"].append(traj.reward[e, :n])
        flat["terminated"].append(done[e, :n])
    flat = {k: np.concatenate(v) for k, v in flat.items()}
    start = np.concatenate([[0], np.cumsum(traj.length)[:-1]])
    picked = record.Trajectory.from_transitions(env, **flat, episode_start=start, episode_length=traj.length,
                                                episodes=[2, 0])
    last = done[np.arange(rollout.episodes), traj.length - 1]
    whole = record.Trajectory.from_observations(env, obs, action, traj.reward, traj.length, last)
    np.testing.assert_array_equal(picked.length, traj.length[[2, 0]])
    for j, e in enumerate([2, 0]):
        n = traj.length[e]
        np.testing.assert_allclose(picked.pos[j, :n + 1], whole.pos[e, :n + 1])
        np.testing.assert_allclose(picked.reward[j, :n], traj.reward[e, :n])
    with pytest.raises(ValueError, match="episode indices"):
        record.Trajectory.from_transitions(env, **flat, episode_start=start, episode_length=traj.length, episodes=[3])


def test_rrd_holds_every_entity_and_step(env, rollout, tmp_path, read_rrd):
    traj = rollout.traj
    path = record.record_rollout(env, traj, tmp_path / "sub" / "episodes.rrd")
    got = read_rrd(path)
    rows, last_step, blueprints = got.rows, got.last_step, got.blueprints
    states, steps_ = int((traj.length + 1).sum()), int(traj.length.sum())
    assert last_step == states - 1
    assert blueprints == 1
    for entity in ("world/agents", "world/rays", "world/trails"):
        assert rows[f"/{entity}"] == states, entity
    for i in range(env.num_agents):
        for prefix in [f"reward/{t}" for t in ("total",) + rewards.TERMS] + ["speed", "force"]:
            assert rows[f"/{prefix}/agent{i}"] == steps_ + 1, prefix  # + 1: the static series style
        for k in range(env.num_rays):
            assert rows[f"/rangefinder/agent{i}/ray{k}"] == steps_ + 1
    for entity in ("world/obstacles/round", "world/obstacles/square", "world/target", "world/target/arrival"):
        assert rows[f"/{entity}"] == rollout.episodes + 1, entity  # + 1: the static style
    for entity in ("episodes", "episode/success", "episode/return"):
        assert rows[f"/{entity}"] == rollout.episodes, entity
    assert rows["/world/walls/square"] == 1 and rows["/world/map"] == 1


def test_rays_end_at_the_distance_they_read(env, rollout, tmp_path):
    traj = rollout.traj
    path = record.record_rollout(env, traj, tmp_path / "rays.rrd")
    chunk = next(c for c in RrdReader(path).stream() if c.entity_path == "/world/rays")
    batch = chunk.to_record_batch()
    first = np.array(batch.column("LineStrips3D:strips").to_pylist()[0], dtype=float)  # (n*K, 2, 3)
    labels = np.array(batch.column("LineStrips3D:labels").to_pylist()[0], dtype=float)
    np.testing.assert_allclose(np.linalg.norm(first[:, 1] - first[:, 0], axis=-1), labels, atol=6e-3)
    np.testing.assert_allclose(labels, traj.readings[0, 0].reshape(-1), atol=6e-3)


def test_record_policy_writes_a_file_and_observations_frame_has_no_walls(env, rollout, tmp_path, read_rrd):
    path = record.record_policy(env, rollout.policy, jax.random.PRNGKey(rollout.key), rollout.episodes,
                                tmp_path / "episodes.rrd")
    rows = read_rrd(path).rows
    traj = rollout.traj
    assert rows["/world/agents"] == int((traj.length + 1).sum())  # same key, same episodes
    seen = record.Trajectory(**{**traj.__dict__, "obstacles": None, "frame": "target"})
    rows = read_rrd(record.record_rollout(env, seen, tmp_path / "seen.rrd")).rows
    assert rows["/world/agents"] > 0 and "/world/walls/square" not in rows and "/world/obstacles/round" not in rows


def test_bad_input_is_refused_with_a_clear_message(env, rollout, tmp_path):
    traj = rollout.traj
    with pytest.raises(ValueError, match="length must lie"):
        record.Trajectory(**{**traj.__dict__, "length": traj.length * 0})
    with pytest.raises(ValueError, match="reward has shape"):
        record.Trajectory(**{**traj.__dict__, "reward": traj.reward[:, :-1]})
    with pytest.raises(TypeError, match="Trajectory.from_rollout"):
        record.record_rollout(env, {"pos": traj.pos}, tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="num_episodes"):
        record.simulate(env, rollout.policy, jax.random.PRNGKey(0), 0)


def column(path, entity, component):
    """Every row of one component of one entity in a .rrd file."""
    rows = []
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and component in batch.schema.names:
            rows += batch.column(component).to_pylist()
    return rows


def test_obstacles_and_target_have_their_real_shapes(env, rollout, tmp_path):
    traj = rollout.traj
    path = record.record_rollout(env, traj, tmp_path / "shapes.rrd")
    ob = traj.obstacles
    centers = np.array(column(path, "/world/obstacles/round", "Cylinders3D:centers"), float)
    radii = np.array(column(path, "/world/obstacles/round", "Cylinders3D:radii"), float)
    np.testing.assert_allclose(centers[..., :2], ob.circle_pos, atol=1e-5)
    np.testing.assert_allclose(radii, ob.circle_radius, atol=1e-5)
    half = np.array(column(path, "/world/obstacles/square", "Boxes3D:half_sizes"), float)
    np.testing.assert_allclose(half[..., :2], ob.box_half, atol=1e-5)
    target = np.array(column(path, "/world/target", "Cylinders3D:centers"), float)
    np.testing.assert_allclose(target[:, 0, :2], traj.target, atol=1e-5)
    circle = np.array(column(path, "/world/target/arrival", "LineStrips3D:strips")[0][0], float)
    np.testing.assert_allclose(np.linalg.norm(circle[:, :2] - traj.target[0], axis=-1), env.default_params.d_arrive,
                               atol=1e-4)


def test_recorded_episodes_are_the_first_evaluation_episodes(env, rollout):
    """An evaluation of E episodes from ``key`` plays ``split(key, E)``; the recording of e episodes from the same key
    plays ``split(key, e)``, which are the evaluation's first e (JAX's partitionable split): so the episodes.rrd a run
    writes with its evaluation key shows the episodes its first evaluation numbers come from."""
    from training.core.evaluate import rollout_episodes

    key = jax.random.PRNGKey(rollout.key)
    evaluated = rollout_episodes(env, rollout.policy, key, 8)
    np.testing.assert_array_equal(rollout.traj.length, evaluated["length"][:rollout.episodes])
    np.testing.assert_allclose(rollout.traj.episode_return, evaluated["return"][:rollout.episodes], rtol=1e-5)
