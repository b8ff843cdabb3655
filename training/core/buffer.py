"""A circular replay buffer as a frozen bundle of pure functions over a pytree state (Flashbax style).

One buffer per run; every array has the capacity as its leading axis. A transition is
``(obs (n, o), action (n, 2), reward (n,), next_obs (n, o), terminated ())``: ``terminated`` stops
bootstrapping, a truncated episode stores its true last observation as ``next_obs`` and bootstraps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array  # kept for analysis; the TD target reads only ``terminated``


@struct.dataclass
class BufferState:
    data: Transition
    insert: jax.Array  # next write index
    size: jax.Array  # number of valid rows


def transition_bytes(example: Transition) -> int:
    """Bytes one stored transition takes."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(example))


def init(example: Transition, capacity: int) -> BufferState:
    """An empty buffer holding ``capacity`` transitions shaped like ``example``."""
    if capacity < 1:
        raise ValueError(f"replay buffer capacity must be at least 1, got {capacity}.")
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + x.shape, x.dtype), example)
    return BufferState(data, jnp.int32(0), jnp.int32(0))


def add(state: BufferState, batch: Transition) -> BufferState:
    """Append a batch of transitions (leading axis B), overwriting the oldest once full."""
    capacity = jax.tree.leaves(state.data)[0].shape[0]
    b = jax.tree.leaves(batch)[0].shape[0]
    idx = (state.insert + jnp.arange(b)) % capacity
    data = jax.tree.map(lambda buf, x: buf.at[idx].set(x), state.data, batch)
    return BufferState(data, (state.insert + b) % capacity, jnp.minimum(state.size + b, capacity))


def sample(state: BufferState, key: jax.Array, shape: tuple[int, ...]) -> Transition:
    """Uniform sample (with replacement) of valid rows; ``shape`` e.g. (agents, minibatch)."""
    return gather(state, jax.random.randint(key, shape, 0, jnp.maximum(state.size, 1)))


def indices(bits: jax.Array, size) -> jax.Array:
    """Row indices in [0, size) from random uint32 ``bits`` drawn beforehand (``jax.random.bits``).

    ``bits % size``: each row's chance is 1/size within a relative size/2**32 (7e-5 at 300,000 rows).
    A loop that draws its bits for many steps at once keeps the random-number kernels out of each step.
    """
    return (bits % jnp.maximum(size, 1).astype(jnp.uint32)).astype(jnp.int32)


def gather(state: BufferState, idx: jax.Array) -> Transition:
    """The rows ``idx`` (any shape) of the buffer."""
    return jax.tree.map(lambda buf: buf[idx], state.data)


def from_arrays(data: Transition) -> BufferState:
    """A full, read-only buffer over fixed arrays (the demonstrations)."""
    n = jax.tree.leaves(data)[0].shape[0]
    return BufferState(data, jnp.int32(0), jnp.int32(n))


def appended_size(state: BufferState, batch: Transition) -> jax.Array:
    """The buffer's size once ``batch`` is added."""
    return jnp.minimum(state.size + _appendable(state, batch), jax.tree.leaves(state.data)[0].shape[0])


def _appendable(state: BufferState, batch: Transition) -> int:
    capacity = jax.tree.leaves(state.data)[0].shape[0]
    b = jax.tree.leaves(batch)[0].shape[0]
    if b > capacity:
        raise ValueError(f"cannot append {b} transitions to a buffer of capacity {capacity}.")
    return b


def gather_appended(state: BufferState, batch: Transition, idx: jax.Array) -> Transition:
    """``gather(add(state, batch), idx)``, reading the appended rows from ``batch``, not from the buffer.

    Equal to gathering from the buffer after the write, row for row. It lets a training step gather its
    minibatch from the buffer as it was and write the new rows in place: gathered from ``add``'s
    result instead, the write is fused into the gather and XLA keeps the old buffer alive beside the
    new one, copying all of it every step (``benchmarks/train_throughput.py`` counts such copies).
    """
    b = _appendable(state, batch)
    capacity = jax.tree.leaves(state.data)[0].shape[0]
    offset = (idx - state.insert) % capacity
    fresh = offset < b
    pick = jnp.minimum(offset, b - 1)

    def rows(buf, x):
        mask = fresh.reshape(fresh.shape + (1,) * (buf.ndim - 1))
        return jnp.where(mask, x[pick], buf[idx])

    return jax.tree.map(rows, state.data, batch)


def written_after(batch: Transition, reads) -> Transition:
    """``batch`` unchanged, but computed from ``reads`` as far as XLA can tell: writing it waits for them.

    A training step that gathers its minibatch from the buffer and writes the new transitions into
    the same buffer must gather first. XLA does not see that order unless the write depends on the
    gather (an ``optimization_barrier`` did not do it): it then keeps a copy of the whole buffer for
    the gather, every step. Each written value gets a term that is 0 for any gathered value,
    finite or not, and that XLA cannot fold away.
    """
    firsts = [x.reshape(-1)[0].astype(jnp.float32) for x in jax.tree.leaves(reads)]
    zero = sum(jnp.where(jnp.isfinite(v), v * 0.0, 0.0) for v in firsts)

    def tie(x):
        return x | (zero != 0) if x.dtype == jnp.bool_ else x + zero.astype(x.dtype)

    return jax.tree.map(tie, batch)
