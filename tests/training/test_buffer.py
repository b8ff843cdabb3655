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


def test_rows_hold_every_field_exactly():
    """A transition is one float32 row (obs, action, reward, next_obs, flags side by side) and comes back bit for bit."""
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    data = rb.Transition(obs=jax.random.normal(k[0], (9, 3, 15)), action=jax.random.uniform(k[1], (9, 3, 2)),
                         reward=jax.random.normal(k[2], (9, 3)).at[0, 0].set(jnp.nan),
                         next_obs=jax.random.normal(k[3], (9, 3, 15)) * 1e30,
                         terminated=jnp.arange(9) % 2 == 0, truncated=jnp.arange(9) % 3 == 0)
    state = rb.from_arrays(data)
    assert state.rows.shape == (9, 45 + 6 + 3 + 45 + 1 + 1) and state.rows.dtype == jnp.float32
    assert rb.transition_bytes(jax.tree.map(lambda x: x[0], data)) == 4 * 101
    back = rb.gather(state, jnp.arange(9))
    for name in rb.Transition.__dataclass_fields__:
        a, b = getattr(back, name), getattr(data, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(np.asarray(a).view(np.uint8), np.asarray(b).view(np.uint8), err_msg=name)
    jax.tree.map(np.testing.assert_array_equal, state.data, data)


def test_fields_of_other_dtypes_are_refused():
    example = jax.tree.map(lambda x: x[0], _batch([0.0])).replace(reward=jnp.zeros((1,), jnp.int32))
    with pytest.raises(ValueError, match="reward has dtype int32; it stores float32 and bool"):
        rb.init(example, capacity=4)
