"""The environment's contract: shapes, determinism, layouts, termination vs truncation."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjflock
from mjflock import sensors


@pytest.fixture(scope="module")
def batch(env):
    reset = jax.jit(lambda k: env.reset_batch(k, 256))
    return reset(jax.random.PRNGKey(7))


def test_entry_points_are_compiled(env):
    # Called outside any jit, MJX's step would otherwise run op by op (tens of seconds for a first step).
    for name in ("draw", "reset", "reset_from", "step", "step_autoreset", "step_autoreset_from",
                 "step_autoreset_to", "reset_batch", "step_batch", "step_autoreset_batch"):
        assert hasattr(getattr(env, name), "lower"), f"env.{name} is not jitted"


@pytest.mark.slow  # two programs compiled beside the entry points': 50 s on a 2-core CPU, for CI's 15 minutes
def test_the_compiled_entry_points_equal_the_plain_functions(env):
    s = env.reset(jax.random.PRNGKey(2))
    plain_reset = jax.jit(lambda k: mjflock.FlockEnv.reset(env, k))  # the class's function, not the attribute
    jax.tree.map(np.testing.assert_array_equal, s, plain_reset(jax.random.PRNGKey(2)))
    a = jnp.full((env.num_agents, 2), 0.3)
    plain = jax.jit(lambda s, a: mjflock.FlockEnv.step(env, s, a))  # the class's function, not the attribute
    jax.tree.map(np.testing.assert_array_equal, env.step(s, a), plain(s, a))
    assert env.reset_batch(jax.random.PRNGKey(2), num_envs=3).obs.shape == (3, env.num_agents, env.obs_size)


def test_observation_shape_and_layout(env, jit_reset):
    s = jit_reset(jax.random.PRNGKey(0))
    n, k = env.num_agents, env.num_rays
    assert (n, k, env.obs_size) == (3, 7, 15)
    assert s.obs.shape == (n, env.obs_size)
    pos = np.asarray(env.positions(s))
    np.testing.assert_allclose(s.obs[:, 0:2], np.asarray(s.layout.target) - pos, atol=1e-5)
    np.testing.assert_allclose(s.obs[0, 2:4], pos[1] - pos[0], atol=1e-5)
    np.testing.assert_allclose(s.obs[2, 4:6], pos[1] - pos[2], atol=1e-5)
    np.testing.assert_allclose(s.obs[:, 2 * n:2 * n + k], s.readings)
    np.testing.assert_array_equal(s.obs[:, -2:], 0.0)


def test_no_episode_starts_in_collision(env, batch):
    scenes = jax.vmap(env.scene)(batch.layout)
    pos = jax.vmap(env.positions)(batch)
    hit = jax.vmap(env.collisions)(pos, scenes)
    assert not bool(hit.any())
    gap = jax.vmap(sensors.clearance)(pos, scenes) - env.arena.agent_radius
    assert float(gap.min()) >= env.default_params.start_clearance


def test_layouts_are_redrawn(env, batch):
    centres = np.asarray(batch.layout.obstacles.circle_pos)
    assert np.unique(centres.reshape(len(centres), -1), axis=0).shape[0] == len(centres)
    radius = np.asarray(batch.layout.obstacles.circle_radius)
    lo, hi = env.arena.obstacle_size_range
    assert radius.min() >= lo / 2 and radius.max() <= hi / 2 and radius.std() > 0.2
    half = np.asarray(batch.layout.obstacles.box_half)
    assert half.min() >= lo / 2 and half.max() <= hi / 2
    area = env.arena.obstacle_area
    assert np.abs(centres).max() <= area
    target = np.asarray(batch.layout.target)
    edge = env.arena.map_size / 2 - env.arena.target_margin
    np.testing.assert_allclose(np.abs(target).max(axis=-1), edge, atol=1e-5)


def test_same_key_same_trajectory_bit_for_bit(env, jit_reset, jit_step):
    def rollout(seed):
        s = jit_reset(jax.random.PRNGKey(seed))
        obs = [np.asarray(s.obs)]
        for t in range(20):
            a = jax.random.uniform(jax.random.PRNGKey(t), (3, 2), minval=-1, maxval=1)
            s, o = jit_step(s, a)
            obs.append(np.asarray(o.obs))
        return np.stack(obs)

    a, b, c = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# A scan of step_autoreset_batch of its own (47 s on a 2-core CPU): the training tests step batches by default.
@pytest.mark.slow
def test_observations_finite_and_not_constant(env):
    @jax.jit
    def roll(key):
        k0, k1, k2 = jax.random.split(key, 3)
        s = env.reset_batch(k0, 64)

        def body(s, k):
            ka, kr = jax.random.split(k)
            a = jax.random.uniform(ka, (64, 3, 2), minval=-1, maxval=1)
            s, o = env.step_autoreset_batch(kr, s, a)
            return s, (o.obs, o.reward)

        return jax.lax.scan(body, s, jax.random.split(k1, 40))[1]

    obs, reward = roll(jax.random.PRNGKey(1))
    assert bool(jnp.isfinite(obs).all()) and bool(jnp.isfinite(reward).all())
    flat = np.asarray(obs).reshape(-1, obs.shape[-1])
    assert np.all(flat.std(axis=0) > 1e-3)


def test_step_limit_truncates(env, jit_reset, jit_step):
    # A layout with nothing to hit and the target far away: standing still until step 100.
    s = jit_reset(jax.random.PRNGKey(0))
    far = s.layout.obstacles.replace(circle_pos=s.layout.obstacles.circle_pos + 100,
                                     box_pos=s.layout.obstacles.box_pos + 100)
    s = s.replace(layout=s.layout.replace(obstacles=far))
    still = jnp.stack([-jnp.ones(3), jnp.zeros(3)], axis=-1)  # |F| = 0
    for t in range(100):
        s, o = jit_step(s, still)
        assert not bool(o.terminated)
        assert bool(o.truncated) == (t == 99)
    assert int(o.info["episode/length"]) == 100


def test_collision_terminates_and_is_not_truncation(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    # Put the first round obstacle just ahead of agent 0 and push agent 0 into it.
    pos = env.positions(s)
    obst = s.layout.obstacles
    centre = pos[0] + jnp.array([obst.circle_radius[0] + 0.2 + 0.3, 0.0])
    s = s.replace(layout=s.layout.replace(obstacles=obst.replace(circle_pos=obst.circle_pos.at[0].set(centre))))
    push = jnp.array([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    s, o = jit_step(s, push)
    assert bool(o.info["collision"]) and bool(o.terminated) and not bool(o.truncated)
    assert bool(o.info["collided"][0]) and not bool(o.info["success"])


def test_success_terminates(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    target = env.positions(s).mean(axis=0)
    s = s.replace(layout=s.layout.replace(target=target))
    still = jnp.stack([-jnp.ones(3), jnp.zeros(3)], axis=-1)
    s, o = jit_step(s, still)
    assert bool(o.info["success"]) and bool(o.terminated) and not bool(o.truncated)


def test_autoreset_starts_new_episode_and_keeps_final_obs(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    s = s.replace(layout=s.layout.replace(target=env.positions(s).mean(axis=0)))
    still = jnp.stack([-jnp.ones(3), jnp.zeros(3)], axis=-1)
    s2, o = env.step_autoreset(jax.random.PRNGKey(5), s, still)
    assert bool(o.terminated) and int(s2.t) == 0
    np.testing.assert_array_equal(o.obs, s2.obs)
    assert not np.allclose(o.info["final_obs"], o.obs)
    # A layout drawn beforehand gives the same step: what training does to keep draws out of its loop.
    draw, reset_from = env.draw, env.reset_from
    s3, o3 = env.step_autoreset_from(draw(jax.random.PRNGKey(5)), s, still)
    jax.tree.map(np.testing.assert_array_equal, (s3, o3), (s2, o))
    jax.tree.map(np.testing.assert_array_equal, reset_from(draw(jax.random.PRNGKey(7))), jit_reset(jax.random.PRNGKey(7)))
    # So does a first state made beforehand, in a batch of them as training makes them (vmapped
    # reset_from), and one step later a step that does not end its episode keeps its own state.
    keys = jnp.stack([jax.random.PRNGKey(5), jax.random.PRNGKey(6)])
    fresh = jax.jit(lambda k: jax.vmap(env.reset_from)(jax.vmap(env.draw)(k)))(keys)
    s4, o4 = env.step_autoreset_to(jax.tree.map(lambda x: x[0], fresh), s, still)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6), (s4, o4), (s2, o))
    go = jnp.stack([jnp.ones(3), jnp.zeros(3)], axis=-1)
    s5, o5 = env.step_autoreset_to(jax.tree.map(lambda x: x[1], fresh), s2, go)
    assert not bool(o5.terminated | o5.truncated) and int(s5.t) == 1
    stepped, out = jit_step(s2, go)
    jax.tree.map(np.testing.assert_array_equal, s5, stepped)
    np.testing.assert_array_equal(o5.obs, out.obs)


def test_params_refuse_nonsense():
    with pytest.raises(ValueError, match="max_steps"):
        mjflock.Params(max_steps=0).validate()
    with pytest.raises(ValueError, match="speed_max"):
        mjflock.Params(speed_max=-1.0).validate()


def test_params_are_traced_without_recompiling(env):
    calls = []

    @jax.jit
    def f(params, key):
        calls.append(1)
        s = env.reset(key, params)
        return env.step(s, jnp.zeros((3, 2)), params)[1].reward

    p = env.default_params
    r1 = f(p, jax.random.PRNGKey(0))
    r2 = f(dataclasses.replace(p, w_time=100.0), jax.random.PRNGKey(0))
    assert len(calls) == 1
    assert not np.allclose(r1, r2)


@pytest.mark.slow  # 64 envs and random actions compiled beside the default run's 8 (tests/mjflock/test_layout.py)
def test_batched_autoreset_resets_only_ended_envs_with_the_same_result(env):
    # 64 envs under random actions, resets in rounds of 8; the per-env function is the reference.
    num = 64

    def roll(step):
        def body(s, k):
            ka, kr = jax.random.split(k)
            a = jax.random.uniform(ka, (num, 3, 2), minval=-1, maxval=1)
            s, o = step(kr, s, a)
            return s, (o.obs, o.reward, o.terminated | o.truncated)
        return jax.jit(lambda k: jax.lax.scan(body, env.reset_batch(k, num), jax.random.split(k, 30))[1])

    per_env = lambda k, s, a: jax.vmap(env.step_autoreset, in_axes=(0, 0, 0))(jax.random.split(k, num), s, a)  # noqa: E731
    a, b = roll(env.step_autoreset_batch)(jax.random.PRNGKey(3)), roll(per_env)(jax.random.PRNGKey(3))
    assert int(a[2].sum()) > 0
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), atol=1e-5)


@pytest.mark.slow  # a second env path compiled beside the first: behind the marker for CI's 15 minutes
def test_mass_matrix_sparse_by_default_same_trajectory_as_dense(env, jit_reset, jit_step, tmp_path):
    """MJX's default dense M costs a Cholesky and two triangular solves per step (LAPACK here, cuSOLVER on a
    GPU); the env asks for the sparse one unless the MJCF names one, and the states agree bit for bit."""
    xml = (mjflock.ASSETS / "flocking.xml").read_text()
    assert 'integrator="Euler"' in xml
    path = tmp_path / "dense.xml"
    path.write_text(xml.replace('integrator="Euler"', 'integrator="Euler" jacobian="dense"'))
    dense = mjflock.make(path)
    dense_step = jax.jit(dense.step)
    s = d = jit_reset(jax.random.PRNGKey(5))
    for t in range(20):
        a = jax.random.uniform(jax.random.PRNGKey(t), (3, 2), minval=-1, maxval=1)
        s, o = jit_step(s, a)
        d, od = dense_step(d, a)
        np.testing.assert_array_equal(o.obs, od.obs)
    np.testing.assert_array_equal(s.qpos, d.qpos)

    def solver_calls(e):
        hlo = jax.jit(e.step).lower(s, a).compile().as_text()
        return re.findall(r'custom_call_target="[^"]*(?:potrf|trsm|cholesky)[^"]*"', hlo)

    assert not solver_calls(env)
    assert solver_calls(dense)  # the check can see them


@pytest.mark.slow  # a second env path compiled beside the first: behind the marker for CI's 15 minutes
def test_controls_follow_the_actuators_order_and_other_actuators_keep_theirs(env, jit_reset, jit_step, tmp_path):
    """The step's controls are gathered in the actuators' order: an arena listing its motors in another order,
    or with an actuator that is no agent's (then the controls are written as before), steps as the shipped one."""
    xml = (mjflock.ASSETS / "flocking.xml").read_text()
    motors = re.findall(r"\s*<motor name=\"agent\d_[xy]\"[^>]*/>", xml)
    assert len(motors) == 6
    shuffled = tmp_path / "shuffled.xml"
    shuffled.write_text(xml.replace("".join(motors), "".join(motors[2:] + motors[:2])))  # not its own inverse
    extra = tmp_path / "extra.xml"
    spare = '\n    <motor name="spare" site="agent0_rf0" gear="0 0 0 0 0 0" ctrlrange="-1 1"/>'
    extra.write_text(xml.replace(motors[0], motors[0] + spare))
    assert env._ctrl_from is not None
    others = [mjflock.make(p) for p in (shuffled, extra)]
    assert others[0]._ctrl_from is not None and not np.array_equal(others[0]._ctrl_from, env._ctrl_from)
    assert others[1]._ctrl_from is None  # seven actuators, six of them the agents'
    steps = [jax.jit(e.step) for e in others]
    s = jit_reset(jax.random.PRNGKey(6))
    states = [s, s]
    for t in range(5):
        a = jax.random.uniform(jax.random.PRNGKey(10 + t), (3, 2), minval=-1, maxval=1)
        s, _ = jit_step(s, a)
        states = [step(x, a)[0] for step, x in zip(steps, states, strict=True)]
        for x in states:
            np.testing.assert_allclose(x.qpos, s.qpos, atol=1e-6)
    assert float(jnp.abs(s.qvel).sum()) > 0
