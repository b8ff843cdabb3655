"""The actor's force head and the conversions between forces and the env's polar actions."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjflock.env import action_from_force, force_vector
from training.core.networks import MLP, Actor, Critic, Dense, cartesian_head, polar_head


def test_action_from_force_inverts_force_vector():
    a = jax.random.uniform(jax.random.PRNGKey(0), (500, 2), minval=-0.99, maxval=0.99)
    np.testing.assert_allclose(action_from_force(force_vector(a)), a, atol=2e-5)
    f = jax.random.uniform(jax.random.PRNGKey(1), (500, 2), minval=-0.7, maxval=0.7)
    np.testing.assert_allclose(force_vector(action_from_force(f)), f, atol=2e-6)


def test_action_from_force_cuts_long_forces_and_is_continuous_across_west():
    np.testing.assert_allclose(action_from_force(jnp.array([3.0, 4.0])), [1.0, np.arctan2(4, 3) / np.pi], atol=1e-6)
    # Just above and just below west: angles 1 and -1 in action space, the same force.
    above, below = action_from_force(jnp.array([[-0.5, 1e-6], [-0.5, -1e-6]]))
    assert above[1] > 0.99 and below[1] < -0.99
    np.testing.assert_allclose(force_vector(above), force_vector(below), atol=1e-5)


def test_actor_forces_lie_in_the_unit_disk_and_keep_direction_gradients():
    actor = Actor((8, 8))
    params = actor.init(jax.random.PRNGKey(0), jnp.zeros((15,)))

    def forces(p, x):
        return cartesian_head(actor.apply(p, x))

    obs = 50.0 * jax.random.normal(jax.random.PRNGKey(2), (256, 15))
    f = forces(params, obs)
    assert f.shape == (256, 2)
    assert float(jnp.linalg.norm(f, axis=-1).max()) <= 1.0 + 1e-6
    # The network's raw output y: kept inside the unit disk, shrunk to y / |y| outside it.
    raw = MLP((8, 8), 2).apply({"params": params["params"]["MLP_0"]}, obs)
    length = jnp.linalg.norm(raw, axis=-1)
    outside = np.asarray(length > 1.0)
    assert 20 < outside.sum() < 236, outside.sum()  # both kinds of samples are there
    np.testing.assert_allclose(f[outside], raw[outside] / length[outside, None], atol=1e-6)
    np.testing.assert_allclose(f[~outside], raw[~outside], atol=1e-6)
    # Outside the disk the output is shrunk, not clipped per component or cut off from the gradient: the
    # gradient of its direction over those samples alone is the raw output's, non-zero, and moves it.
    far = obs[outside]

    def angle(p):
        g = forces(p, far)
        return jnp.arctan2(g[:, 1], g[:, 0]).sum()

    def raw_angle(p):
        y = MLP((8, 8), 2).apply({"params": p["params"]["MLP_0"]}, far)
        return jnp.arctan2(y[:, 1], y[:, 0]).sum()

    grad = jax.grad(angle)(params)
    norm2 = float(sum(jnp.sum(x ** 2) for x in jax.tree.leaves(grad)))
    assert norm2 > 1e-3
    for a, b in zip(jax.tree.leaves(grad), jax.tree.leaves(jax.grad(raw_angle)(params)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
    # There the length stays 1 whatever the weights: the gradient only turns the force.
    radial = jax.grad(lambda p: jnp.linalg.norm(forces(p, far), axis=-1).sum())(params)
    assert max(float(jnp.abs(x).max()) for x in jax.tree.leaves(radial)) < 1e-3 * np.sqrt(norm2)
    # A small step up that gradient turns those forces by about step * |gradient| in all.
    step = 1e-4 / np.sqrt(norm2)
    before = forces(params, far)
    after = forces(jax.tree.map(lambda p, g: p + step * g, params, grad), far)
    turn = jnp.arctan2(before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0], jnp.sum(before * after, axis=-1))
    assert float(turn.sum()) == pytest.approx(1e-4 * np.sqrt(norm2), rel=0.05)


def test_the_polar_head_is_the_envs_action_through_a_tanh():
    """The paper's head: the network's two numbers squashed into [-1, 1]^2, the env's (magnitude, angle / pi)."""
    actor = Actor((8, 8))
    params = actor.init(jax.random.PRNGKey(0), jnp.zeros((15,)))
    obs = 50.0 * jax.random.normal(jax.random.PRNGKey(2), (256, 15))
    raw = actor.apply(params, obs)
    a = polar_head(raw)
    np.testing.assert_allclose(a, np.tanh(np.asarray(raw)), rtol=1e-6, atol=1e-7)
    assert float(jnp.abs(a).max()) <= 1.0 and float(jnp.abs(raw).max()) > 1.0  # squashed, not cut


def test_dense_is_flax_dense_with_its_weight_gradient_in_the_kernels_order():
    """Same parameters and numbers as ``flax.linen.Dense``; the weight gradient is one dot, not a dot + transpose."""
    x = jax.random.normal(jax.random.PRNGKey(3), (3, 32, 15))  # leading batch axes, as the vmapped losses give
    ours, flax_dense = Dense(64), nn.Dense(64)
    params = ours.init(jax.random.PRNGKey(4), x)
    assert jax.tree.all(jax.tree.map(lambda a, b: bool((a == b).all()), params, flax_dense.init(jax.random.PRNGKey(4), x)))

    def loss(module):
        return lambda p, x: jnp.sum(jnp.tanh(module.apply(p, x)) ** 2)

    np.testing.assert_array_equal(ours.apply(params, x), flax_dense.apply(params, x))
    got, want = jax.grad(loss(ours), (0, 1))(params, x), jax.grad(loss(flax_dense), (0, 1))(params, x)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    # flax's Dense differentiates to dot(g, x) [out, in] and a transpose; ours has no transpose at all.
    assert "transpose" in str(jax.make_jaxpr(jax.grad(loss(flax_dense)))(params, x))
    assert "transpose" not in str(jax.make_jaxpr(jax.grad(loss(ours)))(params, x))


def test_actor_and_critic_weight_gradients_hold_no_transpose():
    """The networks use :class:`Dense`: a transpose in their gradients is what made XLA copy the weights on a GPU."""
    obs, act = jnp.zeros((32, 3, 15)), jnp.zeros((32, 3, 2))
    actor, critic = Actor((64, 64)), Critic((64, 64))
    pa, pc = actor.init(jax.random.PRNGKey(0), obs[:, 0]), critic.init(jax.random.PRNGKey(1), obs, act)
    assert "transpose" not in str(jax.make_jaxpr(jax.grad(lambda p: actor.apply(p, obs[:, 0]).sum()))(pa))
    assert "transpose" not in str(jax.make_jaxpr(jax.grad(lambda p: critic.apply(p, obs, act).sum()))(pc))
