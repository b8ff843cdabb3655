"""The actor's force head and the conversions between forces and the env's polar actions."""

import jax
import jax.numpy as jnp
import numpy as np

from mjflock.env import action_from_force, force_vector
from training.core.networks import Actor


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
    obs = 50.0 * jax.random.normal(jax.random.PRNGKey(2), (256, 15))
    f = actor.apply(params, obs)
    assert f.shape == (256, 2)
    assert float(jnp.linalg.norm(f, axis=-1).max()) <= 1.0 + 1e-6
    # Outside the disk the output is shrunk, not clipped per component: its direction still moves.
    g = jax.grad(lambda p: actor.apply(p, obs)[:, 1].sum())(params)
    assert float(sum(jnp.abs(x).sum() for x in jax.tree.leaves(g))) > 0
