"""Batched episodes of any controller (``mjflock.rollout``), chunked and compiled once; the paper's metrics."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import mjflock
from mjflock import rollout
from training.core.runfolder import EVAL_METRICS

METRICS = EVAL_METRICS
"""Evaluation metrics, named as in the paper's tables (means over episodes)."""

EPISODE_METRICS = rollout.EPISODE_METRICS
"""Per-episode metrics :func:`rollout_episodes` returns, each read from the step that ends the episode."""

TRAJECTORY_FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "truncated", "valid")
"""Per-step arrays :func:`rollout_episodes` returns with ``trajectories=True``, shaped (E, T, ...)."""


class Explorer(NamedTuple):
    """A controller with randomness and a state of its own (exploration noise), for :func:`run_episodes`.

    ``step(key, obs, carry) -> (action, carry)`` is called once per step with a key of that step's own;
    ``carry`` starts as given (leading axis: the episodes).
    """

    key: jax.Array
    carry: Any
    step: Callable


def run_episodes(env, policy_fn, keys, params, policy_params, max_steps: int, trajectories: bool = False,
                 explore: Explorer | None = None):
    """Pure, vmappable core of :func:`rollout_episodes`: one episode per key, frozen once it ends
    (``mjflock.rollout.episodes``, the rollout engine every caller shares).

    ``policy_fn(policy_params, obs)`` if ``policy_params`` is not None, else ``policy_fn(obs)``;
    ``explore``: an :class:`Explorer` that acts instead of ``policy_fn``.
    ``max_steps`` (a Python int) is the episode limit the scan runs for.
    """
    if explore is None:
        def act(obs, carry, t):
            return (policy_fn(policy_params, obs) if policy_params is not None else policy_fn(obs)), carry
        carry0 = ()
    else:
        def act(obs, carry, t):
            return explore.step(jax.random.fold_in(explore.key, t), obs, carry)
        carry0 = explore.carry

    def keep(state, action, _, out, alive):
        return {"obs": state.obs, "action": action, "reward": out.reward, "next_obs": out.obs,
                "terminated": out.terminated, "truncated": out.truncated, "valid": alive}

    _, final, steps = rollout.episodes(env, act, keys, params, max_steps, carry0, keep if trajectories else None)
    if trajectories:
        final = dict(final, **{k: jnp.swapaxes(v, 0, 1) for k, v in steps.items()})
    return final


@functools.lru_cache(maxsize=32)
def _compiled_rollout(env, policy_fn, max_steps: int, trajectories: bool, with_policy_params: bool):
    def run(keys, params, policy_params):
        return run_episodes(env, policy_fn, keys, params, policy_params if with_policy_params else None, max_steps,
                            trajectories)

    return jax.jit(run)


def rollout_episodes(env: mjflock.FlockEnv, policy_fn: Callable, key: jax.Array, num_episodes: int,
                     params: mjflock.Params | None = None, *, trajectories: bool = False, policy_params: Any = None,
                     chunk_size: int = 1000, progress: Callable[[int], Any] | None = None) -> dict[str, np.ndarray]:
    """Run ``num_episodes`` fresh episodes of a controller, in parallel, and return what happened.

    ``policy_fn(obs)`` maps observations (num_envs, n, obs_size) to actions (num_envs, n, 2); with
    ``policy_params`` given it is called as ``policy_fn(policy_params, obs)``, so that new weights
    (a pytree) need no recompile. Episode ``i`` starts from ``env.reset(split(key, num_episodes)[i])``
    and runs without auto-reset for ``params.max_steps`` steps; an episode that ends stays frozen.
    Episodes run ``chunk_size`` at a time (the last chunk padded), and ``progress(k)`` is called after
    each chunk with the ``k`` episodes it finished (``tqdm.update`` fits).

    Returns numpy arrays: per episode (E,) every :data:`EPISODE_METRICS` entry, read at its last step;
    with ``trajectories=True`` also every :data:`TRAJECTORY_FIELDS` entry shaped (E, T, ...) with
    T = ``max_steps``: ``obs`` and ``next_obs`` (E, T, n, obs_size), ``action`` (E, T, n, 2) as applied
    (clipped to [-1, 1]), ``reward`` (E, T, n), ``terminated``, ``truncated`` and ``valid`` (E, T): a
    step is valid while its episode had not yet ended.
    """
    if int(num_episodes) < 1 or int(chunk_size) < 1:
        raise ValueError(f"rollout_episodes: num_episodes ({num_episodes}) and chunk_size ({chunk_size}) must be >= 1.")
    params = env.default_params if params is None else params
    max_steps = int(params.max_steps)
    run = _compiled_rollout(env, policy_fn, max_steps, bool(trajectories), policy_params is not None)
    keys = jax.random.split(key, num_episodes)
    chunk = min(int(chunk_size), int(num_episodes))
    parts: list[dict[str, np.ndarray]] = []
    for start in range(0, num_episodes, chunk):
        chunk_keys = keys[start:start + chunk]
        real = chunk_keys.shape[0]
        if real < chunk:
            chunk_keys = jnp.concatenate([chunk_keys, jnp.broadcast_to(chunk_keys[-1:], (chunk - real,) + keys.shape[1:])])
        out = jax.device_get(run(chunk_keys, params, policy_params))
        parts.append({k: np.asarray(v)[:real] for k, v in out.items()})
        if progress is not None:
            progress(real)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def summarize(episodes: dict[str, np.ndarray]) -> dict[str, float]:
    """Means over episodes: ``success_rate``, ``return``, ``flock_distance``, ``length``, ``force``."""
    return {
        "success_rate": float(np.mean(episodes["success"])), "return": float(np.mean(episodes["return"])),
        "flock_distance": float(np.mean(episodes["flock_distance"])), "length": float(np.mean(episodes["length"])),
        "force": float(np.mean(episodes["force"])),
    }


def rollout_metrics(env: mjflock.FlockEnv, policy_fn, key: jax.Array, num_episodes: int,
                    params: mjflock.Params | None = None, explore: Explorer | None = None) -> dict[str, jax.Array]:
    """:data:`METRICS` over ``num_episodes`` episodes of ``policy_fn`` (or ``explore``), in pure JAX (vmappable)."""
    params = env.default_params if params is None else params
    keys = jax.random.split(key, num_episodes)
    f = run_episodes(env, policy_fn, keys, params, None, int(params.max_steps), explore=explore)
    return {"success_rate": f["success"].mean(), "return": f["return"].mean(),
            "flock_distance": f["flock_distance"].mean(), "length": f["length"].mean(), "force": f["force"].mean()}
