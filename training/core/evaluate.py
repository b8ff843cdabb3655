"""Batched evaluation episodes: every episode runs in its own env, frozen once it ends."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjflock.env import FlockEnv, Params

METRICS = ("success_rate", "return", "flock_distance", "length", "force")


def rollout(env: FlockEnv, policy_fn, key: jax.Array, num_episodes: int, params: Params | None = None,
            trajectory: bool = False):
    """Run ``num_episodes`` fresh episodes in parallel for ``params.max_steps`` steps.

    ``policy_fn(obs (E, n, obs)) -> action (E, n, 2)``. Returns per-episode ``success``, ``return``,
    ``flock_distance``, ``length``, ``force`` (each (E,)) and, with ``trajectory=True``, the per-step
    ``obs``, ``action``, ``reward``, ``next_obs``, ``terminated``, ``truncated``, ``valid`` (T, E, ...)
    and ``states`` (the env states, T+1 leading) for logging.
    """
    params = env.default_params if params is None else params
    state = env.reset_batch(key, num_episodes, params)
    done = jnp.zeros((num_episodes,), bool)
    final = {k: jnp.zeros((num_episodes,)) for k in ("success", "return", "flock_distance", "length", "force")}

    def body(carry, _):
        state, done, final = carry
        action = policy_fn(state.obs)
        new, out = env.step_batch(state, action, params)
        ended = (out.terminated | out.truncated) & ~done
        now = {"success": out.info["success"].astype(jnp.float32), "return": out.info["episode/return"],
               "flock_distance": out.info["episode/flock_distance"],
               "length": out.info["episode/length"].astype(jnp.float32), "force": out.info["episode/force"]}
        final = {k: jnp.where(ended, now[k], final[k]) for k in final}
        keep = jax.tree.map(lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), b, a), new, state)
        step = {"obs": state.obs, "action": action, "reward": out.reward, "next_obs": out.obs,
                "terminated": out.terminated, "truncated": out.truncated, "valid": ~done,
                "info": {k: v for k, v in out.info.items() if k.startswith("reward/") or k == "force"}}
        return (keep, done | ended, final), (step if trajectory else None, keep if trajectory else None)

    (state, done, final), (steps, states) = jax.lax.scan(body, (state, done, final), None, length=params.max_steps)
    if trajectory:
        return final, steps, states
    return final


def rollout_metrics(env: FlockEnv, policy_fn, key, num_episodes: int, params: Params | None = None):
    """Means over ``num_episodes`` noise-free episodes, named as in the paper's tables."""
    f = rollout(env, policy_fn, key, num_episodes, params)
    return {"success_rate": f["success"].mean(), "return": f["return"].mean(),
            "flock_distance": f["flock_distance"].mean(), "length": f["length"].mean(), "force": f["force"].mean()}
