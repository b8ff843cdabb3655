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
    idx = jax.random.randint(key, shape, 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda buf: buf[idx], state.data)


def from_arrays(data: Transition) -> BufferState:
    """A full, read-only buffer over fixed arrays (the demonstrations)."""
    n = jax.tree.leaves(data)[0].shape[0]
    return BufferState(data, jnp.int32(0), jnp.int32(n))
