"""Episodes of any controller, batched and jitted: one episode per key, each frozen once it ends.

The one rollout engine of the project: training evaluates its actors with it, the APF makes its demonstrations
with it, and ``viz.record`` records episodes with it. A controller is ``act(obs, carry, t) -> (action, carry)``
(a policy ignores ``carry`` and ``t``; exploration noise keeps its process in ``carry``); ``keep`` says what to
keep of every step (nothing: only each episode's final metrics).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

EPISODE_METRICS = ("success", "collision", "return", "flock_distance", "length", "force")
"""Per-episode metrics :func:`episodes` returns, each read from the step that ends the episode."""

_INFO = {"success": "success", "collision": "collision", "return": "episode/return",
         "flock_distance": "episode/flock_distance", "length": "episode/length", "force": "episode/force"}


def _where_env(mask, a, b):
    return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b)


def episodes(env, act: Callable, keys: jax.Array, params, max_steps: int, carry: Any = (),
             keep: Callable | None = None):
    """Play one episode per key (``env.reset(key, params)``) for ``max_steps`` steps (a Python int).

    ``act(obs (E, n, obs_size), carry, t) -> (action (E, n, 2), carry)``; actions are clipped to [-1, 1].
    ``keep(state, action, next_state, step, alive)``, if given, returns what to keep of each step (stacked
    ``(T, E, ...)``); ``next_state`` is the state after the step, or the last one for an episode that has ended
    (``alive`` is false from the step after its end). Pure and vmappable: returns ``(first, final, kept)``, the
    first states, a dict of :data:`EPISODE_METRICS` ``(E,)`` and the kept steps (None without ``keep``).
    """
    first = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    num = keys.shape[0]
    final = {"success": jnp.zeros(num, bool), "collision": jnp.zeros(num, bool), "return": jnp.zeros(num),
             "flock_distance": jnp.zeros(num), "length": jnp.zeros(num, jnp.int32), "force": jnp.zeros(num)}

    def body(loop, t):
        state, alive, final, policy_carry = loop
        action, policy_carry = act(state.obs, policy_carry, t)
        action = jnp.clip(action, -1.0, 1.0)
        new, out = env.step_batch(state, action, params)
        done = out.terminated | out.truncated
        ending = alive & done
        now = {name: out.info[key] for name, key in _INFO.items()}
        final = jax.tree.map(lambda f, m: jnp.where(ending, m, f), final, now)
        # Episodes that ended stay frozen at their last state; their later steps are masked out.
        nxt = jax.tree.map(lambda a, b: _where_env(alive, a, b), new, state)
        kept = None if keep is None else keep(state, action, nxt, out, alive)
        return (nxt, alive & ~done, final, policy_carry), kept

    (_, _, final, _), kept = jax.lax.scan(body, (first, jnp.ones(num, bool), final, carry), jnp.arange(max_steps))
    return first, final, kept
