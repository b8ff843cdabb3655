"""The replay buffer: wrap-around, size, and sampling only valid rows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from training.core import buffer as rb


def _batch(values):
    v = jnp.asarray(values, jnp.float32)
    b = v.shape[0]
    return rb.Transition(obs=v[:, None, None], action=jnp.zeros((b, 1, 2)), reward=v[:, None],
                         next_obs=v[:, None, None], terminated=jnp.zeros(b, bool), truncated=jnp.zeros(b, bool))


def test_wrap_around_overwrites_oldest():
    state = rb.init(jax.tree.map(lambda x: x[0], _batch([0.0])), capacity=5)
    state = rb.add(state, _batch([1, 2, 3]))
    assert int(state.size) == 3 and int(state.insert) == 3
    state = rb.add(state, _batch([4, 5, 6, 7]))
    # rows: 6 7 3 4 5 (6 and 7 wrapped onto the oldest rows 0 and 1)
    np.testing.assert_array_equal(state.data.reward[:, 0], [6, 7, 3, 4, 5])
    assert int(state.size) == 5 and int(state.insert) == 2


def test_sampling_reads_only_filled_rows():
    state = rb.init(jax.tree.map(lambda x: x[0], _batch([0.0])), capacity=100)
    state = rb.add(state, _batch([10, 20, 30]))
    s = rb.sample(state, jax.random.PRNGKey(0), (3, 400))
    assert s.reward.shape == (3, 400, 1)
    assert set(np.unique(np.asarray(s.reward))) == {10.0, 20.0, 30.0}


def test_capacity_must_be_positive():
    with pytest.raises(ValueError, match="capacity"):
        rb.init(jax.tree.map(lambda x: x[0], _batch([0.0])), capacity=0)


def test_gather_appended_equals_gathering_after_the_write():
    """Row for row, across the wrap-around: the new rows come from the batch, the rest from the buffer."""
    state = rb.init(jax.tree.map(lambda x: x[0], _batch([0.0])), capacity=7)
    state = rb.add(state, _batch([1, 2, 3, 4, 5]))
    new = _batch([6, 7, 8])  # rows 5, 6 and (wrapped) 0
    assert int(rb.appended_size(state, new)) == 7
    for seed in range(5):
        bits = jax.random.bits(jax.random.PRNGKey(seed), (3, 64), jnp.uint32)
        idx = rb.indices(bits, rb.appended_size(state, new))
        appended = rb.gather_appended(state, new, idx)
        jax.tree.map(np.testing.assert_array_equal, appended, rb.gather(rb.add(state, new), idx))
        assert 8.0 in np.asarray(appended.reward)  # the wrapped row is drawn, from the batch
    with pytest.raises(ValueError, match="capacity"):
        rb.gather_appended(state, _batch(range(8)), jnp.zeros((4,), jnp.int32))


def test_written_after_changes_no_value_even_for_non_finite_reads():
    batch = _batch([1.5, -2.0])
    batch = batch.replace(terminated=jnp.array([True, False]))
    for read in (0.0, -3.0, jnp.nan, jnp.inf, -jnp.inf):
        reads = _batch([read])
        tied = jax.jit(rb.written_after)(batch, reads)
        jax.tree.map(np.testing.assert_array_equal, tied, batch)


def test_indices_from_bits_cover_the_rows_uniformly():
    bits = jax.random.bits(jax.random.PRNGKey(0), (300_000,), jnp.uint32)
    idx = np.asarray(rb.indices(bits, jnp.int32(7)))
    assert idx.min() == 0 and idx.max() == 6
    counts = np.bincount(idx, minlength=7)
    assert np.all(np.abs(counts / idx.size - 1 / 7) < 0.003)  # about 5 standard deviations
    assert np.all(np.asarray(rb.indices(bits[:10], jnp.int32(0))) == 0)  # an empty buffer reads row 0
