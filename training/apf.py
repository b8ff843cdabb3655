"""The artificial potential field (APF) demonstrator, and batched rollouts of any controller.

The demonstrations of Qiu et al. (2022, Section V.A) come from an APF controller adapted to
flocking (after Park et al. 2001). Ours uses only what each agent observes (its row of ``obs``):

* **goal attraction**: a unit pull towards the target;
* **obstacle repulsion** from the agent's own rangefinders: each ray ``k`` that reads
  ``d_k < obstacle_range`` pushes along minus the ray's direction (``heading + ray_angle[k]``) with
  strength ``obstacle_gain * (1 / d_k - 1 / obstacle_range)`` (Khatib's potential), plus a sidestep
  ``tangent_gain`` times as strong, perpendicular to it on the target's side, so that an agent slides
  round an obstacle instead of stopping in front of it. The heading is not observed: it is the
  direction of the observed velocity when moving, else the direction to the target (which is what
  the environment's heading is at reset);
* **separation** from every other agent closer than ``separation_distance`` and **cohesion** towards
  the flock centre (the mean of all agents' positions, seen relative to oneself) when farther than
  ``cohesion_distance``.

The sum is a desired velocity (clipped to ``speed``); the action is the force that closes the gap
to it, ``response`` of full force per unit of velocity gap, in the env's convention (force magnitude
``(a0 + 1) / 2``, world angle ``pi * a1``). The controller is deterministic: the same observations
give the same actions, bit for bit.

Two settings are tuned on the default arena (``flocking``) by one gain, ``tangent_gain`` (the
sidestep), on 10,000 episodes (seeds 123 and 12345), then measured on 5,000 fresh episodes (seed
2027) with ``python -m benchmarks.demos_throughput`` (2-core CPU, shared/busy, jax 0.10.2,
2026-12-14; ``benchmarks/demos_throughput.md``). Means at each episode's end:

========  ============  =======  ==========  ==========  ==============  =====  ======
setting   tangent_gain  success  collision   time steps  flock distance  force  reward
========  ============  =======  ==========  ==========  ==============  =====  ======
standard  0.9           0.800    0.185       38.3        1.10            13.2   -2.72
worse     0.38          0.718    0.279       36.5        1.06            13.6   -2.26
========  ============  =======  ==========  ==========  ==============  =====  ======

The paper's demonstrations: success 0.803 and 0.724. Time steps is the mean episode length, flock
distance ``info["episode/flock_distance"]``, force ``info["episode/force"]`` and reward
``info["episode/return"]`` (means over agents, then over episodes). Failures are mostly collisions
with obstacles (standard, 2,000 episodes of seed 123: 16% obstacle, 2% agent-agent, none off the
map); in the failures we traced, an agent chattered in a local minimum among obstacles (the field has
no memory) before it hit one. Rollouts (:func:`rollout_episodes`) work for any controller.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

import mjflock

# Rollouts of any controller live in training/core/evaluate.py; they stay importable from here.
from training.core.evaluate import EPISODE_METRICS, TRAJECTORY_FIELDS, rollout_episodes, summarize  # noqa: F401


@struct.dataclass
class APFConfig:
    """Gains of the potential field. A pytree of numbers: a new setting needs no recompile."""

    goal_gain: float = 1.0
    """Strength of the pull towards the target (the field's unit: 1 is a full-speed pull on its own)."""
    obstacle_gain: float = 1.0
    """Strength of Khatib's repulsion ``gain * (1/d - 1/obstacle_range)`` from each ray reading ``d``."""
    obstacle_range: float = 3.0
    """Rays reading less than this repel; at most the arena's ray range (longer readings are clipped)."""
    tangent_gain: float = 0.9
    """Sidestep along the obstacle, as a fraction of the repulsion, turned towards the target's side."""
    separation_gain: float = 2.0
    """Strength of the push away from each other agent closer than ``separation_distance``, per unit."""
    separation_distance: float = 1.5
    """Distance between agent centres below which they push apart."""
    cohesion_gain: float = 0.5
    """Strength of the pull towards the flock centre, per unit beyond ``cohesion_distance``."""
    cohesion_distance: float = 1.0
    """Distance from the flock centre beyond which an agent is pulled back."""
    speed: float = 0.5
    """Largest desired speed (units per step); the env caps the speed at ``Params.speed_max``."""
    response: float = 2.0
    """Fraction of full force per unit of velocity gap; ``1 / Params.accel_max`` closes it in one step."""

    def validate(self) -> APFConfig:
        """Refuse nonsense gains with one sentence; returns self."""
        for f in dataclasses.fields(self):
            if not float(getattr(self, f.name)) >= 0:
                raise ValueError(f"APFConfig.{f.name} must be a number >= 0 (got {getattr(self, f.name)}).")
        for name in ("obstacle_range", "speed", "response"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"APFConfig.{name} must be positive (got {getattr(self, name)}).")
        return self

    def asdict(self) -> dict[str, float]:
        """The gains as plain floats (for metadata and logs)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


PRESETS: dict[str, APFConfig] = {
    "standard": APFConfig(),
    # A weaker sidestep: agents slide round obstacles less readily and collide more often.
    "worse": APFConfig(tangent_gain=0.38),
}
"""Named settings tuned on the default arena: ``standard`` (paper: success 0.803) and ``worse`` (0.724)."""


def preset(name: str) -> APFConfig:
    """The named APF setting (a key of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown APF setting '{name}': choose one of {', '.join(sorted(PRESETS))}.")
    return PRESETS[name]


def _unit(v, eps=1e-9):
    norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.maximum(norm, eps), norm[..., 0]


def apf_action(config: APFConfig, obs: jax.Array, ray_angle: jax.Array) -> jax.Array:
    """Actions (n, 2) in [-1, 1] for observations (n, obs_size); ``ray_angle`` (K,) is ``arena.ray_angle``.

    Works on any leading batch axes of ``obs`` (..., n, obs_size) -> (..., n, 2).
    """
    ray_angle = jnp.asarray(ray_angle, obs.dtype)
    k = ray_angle.shape[0]
    n = (obs.shape[-1] - k - 2) // 2
    if 2 * n + k + 2 != obs.shape[-1] or obs.shape[-2] != n:
        raise ValueError(
            f"apf_action: observations of shape {obs.shape} do not fit {k} rays (expected (..., n, 2n + {k} + 2)); "
            "pass the arena's ray_angle and the env's observations."
        )
    to_target = obs[..., 0:2]
    others = obs[..., 2:2 * n].reshape(obs.shape[:-1] + (n - 1, 2))
    readings = obs[..., 2 * n:2 * n + k]
    vel = obs[..., 2 * n + k:]

    goal_dir, _ = _unit(to_target)
    vel_dir, speed = _unit(vel)
    moving = (speed > 1e-6)[..., None]
    heading_dir = jnp.where(moving, vel_dir, goal_dir)
    heading = jnp.arctan2(heading_dir[..., 1], heading_dir[..., 0])

    angle = heading[..., None] + ray_angle
    ray_dir = jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)  # (..., n, K, 2)
    d = jnp.maximum(readings, 1e-3)
    push = config.obstacle_gain * jnp.maximum(1.0 / d - 1.0 / config.obstacle_range, 0.0)
    repulsion = -(push[..., None] * ray_dir).sum(axis=-2)
    perp = jnp.stack([-repulsion[..., 1], repulsion[..., 0]], axis=-1)
    side = jnp.where(jnp.sum(perp * goal_dir, axis=-1, keepdims=True) >= 0, 1.0, -1.0)
    sidestep = config.tangent_gain * side * perp

    away, gap = _unit(-others)
    separation = (config.separation_gain * jnp.maximum(config.separation_distance - gap, 0.0)[..., None]
                  * away).sum(axis=-2)
    centre = others.sum(axis=-2) / n
    centre_dir, centre_gap = _unit(centre)
    cohesion = config.cohesion_gain * jnp.maximum(centre_gap - config.cohesion_distance, 0.0)[..., None] * centre_dir

    field = config.goal_gain * goal_dir + repulsion + sidestep + separation + cohesion
    field_dir, field_norm = _unit(field)
    want = field_dir * (config.speed * jnp.minimum(field_norm, 1.0))[..., None]
    gap_dir, gap_norm = _unit(want - vel)
    force = jnp.clip(config.response * gap_norm, 0.0, 1.0)
    return jnp.stack([2.0 * force - 1.0, jnp.arctan2(gap_dir[..., 1], gap_dir[..., 0]) / jnp.pi], axis=-1)


def _apf_policy(policy_params, obs):
    config, ray_angle = policy_params
    return apf_action(config, obs, ray_angle)


def apf_policy(env: mjflock.FlockEnv, config: APFConfig) -> tuple[Callable[[Any, jax.Array], jax.Array], Any]:
    """``(policy_fn, policy_params)`` for :func:`rollout_episodes`: the APF with ``config`` on ``env``'s rays."""
    return _apf_policy, (config.validate(), jnp.asarray(env.arena.ray_angle, jnp.float32))




def evaluate_apf(env: mjflock.FlockEnv, config: APFConfig, key: jax.Array, num_episodes: int,
                 params: mjflock.Params | None = None) -> dict[str, float]:
    """Success rate and the mean episode return, flock distance, length and force of the APF on fresh episodes."""
    policy_fn, policy_params = apf_policy(env, config)
    return summarize(rollout_episodes(env, policy_fn, key, num_episodes, params, policy_params=policy_params))
