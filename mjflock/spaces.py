"""Observation and action spaces as gymnax and JaxMARL declare them: a ``Box`` whose ``sample`` takes a JAX key and
whose ``contains`` is a JAX function, so both run under ``jit`` and ``vmap``.

The bounds come from the arena and the task parameters (:func:`observation_bounds`); :meth:`mjflock.FlockEnv.
observation_space` and :meth:`~mjflock.FlockEnv.action_space` declare the whole flock's arrays, the wrappers
(:mod:`mjflock.jaxmarl`, :mod:`mjflock.pettingzoo`) one agent's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjflock.arena import Arena


class Box:
    """The product of intervals ``[low, high]``, of one shape and dtype (float32 here).

    ``low`` and ``high`` are numpy arrays of ``shape``; ``sample(key)`` draws uniformly inside, ``contains(x)`` is
    a boolean JAX scalar. The attributes and methods are those of ``gymnax.environments.spaces.Box`` and
    ``jaxmarl.environments.spaces.Box``, so code written for either reads these.
    """

    def __init__(self, low, high, shape: tuple[int, ...] | None = None, dtype=jnp.float32):
        low, high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        shape = tuple(np.broadcast_shapes(low.shape, high.shape)) if shape is None else tuple(shape)
        self.low, self.high = np.broadcast_to(low, shape).copy(), np.broadcast_to(high, shape).copy()
        if not np.all(self.low <= self.high):
            raise ValueError("Box: every low bound must be at most its high bound.")
        self.shape = shape
        self.dtype = dtype

    def sample(self, key: jax.Array) -> jax.Array:
        """A point drawn uniformly from the box."""
        return jax.random.uniform(key, self.shape, self.dtype, self.low, self.high)

    def contains(self, x) -> jax.Array:
        """Whether ``x`` has the box's shape and lies inside it (a boolean JAX scalar)."""
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.bool_(False)
        return jnp.all((x >= self.low) & (x <= self.high))

    def __repr__(self) -> str:
        return f"Box(shape={self.shape}, low={self.low.min():.3g}..., high={self.high.max():.3g}...)"


def observation_bounds(arena: Arena, params) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent observation bounds ``(low, high)``, each of shape ``(obs_size,)``, float32.

    Positions lie inside the map while an episode runs; in the step that ends it (leaving the map is a
    collision) an agent can be at most ``speed_max`` past the edge, so a difference of two positions
    is bounded by ``map_size + 2 speed_max``. Readings lie in ``[0, ray_range]``. Each velocity
    component is bounded by ``speed_max``, plus a relative 1e-5 for float32 rounding in the integrator.
    """
    n, k = arena.num_agents, arena.num_rays
    span = arena.map_size + 2.0 * float(params.speed_max)
    speed = float(params.speed_max) * (1.0 + 1e-5)
    high = np.concatenate([np.full(2 * n, span), np.full(k, arena.ray_range), np.full(2, speed)]).astype(np.float32)
    low = np.concatenate([np.full(2 * n, -span), np.zeros(k), np.full(2, -speed)]).astype(np.float32)
    return low, high


def agent_observation_space(arena: Arena, params) -> Box:
    """One agent's observation space, shape ``(obs_size,)``."""
    return Box(*observation_bounds(arena, params))


def agent_action_space() -> Box:
    """One agent's action space: force magnitude and world angle, each in ``[-1, 1]``."""
    return Box(-1.0, 1.0, (2,))
