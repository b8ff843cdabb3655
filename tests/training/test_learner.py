"""The compiled online loop writes the replay buffer in place: no copy of it per iteration."""


import jax
import jax.numpy as jnp
import pytest

from training.core import buffer as rb
from training.core.hlo import copies_with_dim
from training.core.learner import Learner, LearnerConfig
from training.variants import stacked

CAPACITY = 3_001  # a size no other array of the program has


@pytest.mark.parametrize("num_envs, updates", [(1, 1), (4, 2)])
def test_online_chunk_writes_the_buffer_in_place(env, num_envs, updates):
    """Counts copies of buffer-sized arrays in the compiled chunk (once 5 per iteration, see buffer.written_after)."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=CAPACITY, num_envs=num_envs, updates_per_iteration=updates,
                        learning_starts=8)
    learner = Learner(env, cfg)
    names = ["pwd", "marlwd"]  # MARLwD: the demonstration minibatch enters every update
    switches = stacked(names)
    ts = jax.eval_shape(jax.vmap(learner.init), jax.vmap(jax.random.PRNGKey)(jnp.arange(2)), switches)
    demos = rb.from_arrays(jax.tree.map(lambda x: jnp.zeros((50,) + x.shape, x.dtype), learner.example))
    chunk = jax.jit(jax.vmap(learner.online_chunk, in_axes=(0, None, None, None)), static_argnums=2, donate_argnums=0)
    hlo = chunk.lower(ts, demos, 3, 10**9).compile().as_text()
    copies = copies_with_dim(hlo, CAPACITY)
    assert not copies, copies[:3]
