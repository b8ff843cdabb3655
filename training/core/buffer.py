"""A circular replay buffer as a frozen bundle of pure functions over a pytree state (Flashbax style).

One buffer per run, its rows (capacity, width) in one array. A transition is
``(obs (n, o), action (n, 2), reward (n,), next_obs (n, o), terminated ())``: ``terminated`` stops
bootstrapping, a truncated episode stores its true last observation as ``next_obs`` and bootstraps.

The buffer keeps a transition as one row of float32 numbers, its fields side by side (:func:`pack`;
flags as 0 and 1), and hands out :class:`Transition` views of the rows it gathers (:func:`unpack`,
exact both ways). One array instead of one per field: on a GPU every field's write and gather was a
kernel of its own each training iteration (13 of the 174 in the loop body kept in
``benchmarks/iteration_latency_gpu.md``), where one row array needs one of each.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array  # kept for analysis; the TD target reads only ``terminated``


Layout = tuple[tuple[tuple[int, ...], str], ...]
"""Each :class:`Transition` field's shape (per transition) and dtype name, in field order."""


def layout(example: Transition) -> Layout:
    """The row layout of transitions shaped like ``example`` (float32 and bool fields)."""
    out = []
    for name, x in zip(Transition.__dataclass_fields__, jax.tree.leaves(example), strict=True):
        dtype = np.dtype(x.dtype)
        if dtype not in (np.float32, np.bool_):
            raise ValueError(f"replay buffer field {name} has dtype {dtype}; it stores float32 and bool fields only.")
        out.append((tuple(x.shape), dtype.name))
    return tuple(out)


def width(lay: Layout) -> int:
    """Numbers in one row."""
    return sum(math.prod(shape) for shape, _ in lay)


def _lead(batch: Transition, lay: Layout) -> tuple[int, ...]:
    """The leading axes of a batch of transitions (before each field's own shape)."""
    x = jax.tree.leaves(batch)[0]
    return x.shape[:x.ndim - len(lay[0][0])]


def pack(batch: Transition, lay: Layout) -> jax.Array:
    """Transitions (any leading axes) as rows (..., :func:`width`) of float32."""
    lead = _lead(batch, lay)
    return jnp.concatenate([x.reshape(lead + (-1,)).astype(jnp.float32) for x in jax.tree.leaves(batch)], axis=-1)


def unpack(rows: jax.Array, lay: Layout) -> Transition:
    """Rows (..., :func:`width`) as transitions: each field sliced, shaped and cast back (exact)."""
    fields, start = [], 0
    for shape, dtype in lay:
        size = math.prod(shape)
        x = rows[..., start:start + size].reshape(rows.shape[:-1] + shape)
        fields.append(x > 0.5 if dtype == "bool" else x)
        start += size
    return Transition(*fields)


@struct.dataclass
class BufferState:
    rows: jax.Array  # (capacity, width) float32: one transition per row (pack)
    insert: jax.Array  # next write index
    size: jax.Array  # number of valid rows
    layout: Layout = struct.field(pytree_node=False)

    @property
    def data(self) -> Transition:
        """Every row as transitions (leaves (capacity, ...)), for looking at a buffer; training gathers rows."""
        return unpack(self.rows, self.layout)


def transition_bytes(example: Transition) -> int:
    """Bytes one stored transition takes (a row of float32)."""
    return 4 * width(layout(example))


def init(example: Transition, capacity: int) -> BufferState:
    """An empty buffer holding ``capacity`` transitions shaped like ``example``."""
    if capacity < 1:
        raise ValueError(f"replay buffer capacity must be at least 1, got {capacity}.")
    lay = layout(example)
    return BufferState(jnp.zeros((capacity, width(lay)), jnp.float32), jnp.int32(0), jnp.int32(0), lay)


def _capacity(state: BufferState) -> int:
    return state.rows.shape[0]


def _count(batch: Transition, lay: Layout) -> int:
    return _lead(batch, lay)[-1]


def add(state: BufferState, batch: Transition) -> BufferState:
    """Append a batch of transitions (leading axis B), overwriting the oldest once full."""
    capacity = _capacity(state)
    b = _count(batch, state.layout)
    idx = (state.insert + jnp.arange(b)) % capacity
    rows = state.rows.at[idx].set(pack(batch, state.layout))
    return state.replace(rows=rows, insert=(state.insert + b) % capacity, size=jnp.minimum(state.size + b, capacity))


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
    return unpack(state.rows[idx], state.layout)


def from_arrays(data: Transition) -> BufferState:
    """A full, read-only buffer over fixed arrays (the demonstrations; leaves (N, ...))."""
    lay = layout(jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), data))
    return BufferState(pack(data, lay), jnp.int32(0), jnp.int32(jax.tree.leaves(data)[0].shape[0]), lay)


def appended_size(state: BufferState, batch: Transition) -> jax.Array:
    """The buffer's size once ``batch`` is added."""
    return jnp.minimum(state.size + _appendable(state, batch), _capacity(state))


def _appendable(state: BufferState, batch: Transition) -> int:
    capacity = _capacity(state)
    b = _count(batch, state.layout)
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
    offset = (idx - state.insert) % _capacity(state)
    fresh = offset < b
    pick = jnp.minimum(offset, b - 1)

    # Field by field, not on packed rows: a field of the result then waits only for its own field of
    # ``batch`` (a training step's observations exist before its env step, the rewards only after it).
    def rows(x, old):
        return jnp.where(fresh.reshape(fresh.shape + (1,) * (old.ndim - fresh.ndim)), x[pick], old)

    return jax.tree.map(rows, batch, gather(state, idx))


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
