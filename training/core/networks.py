"""Actor and centralised critic networks (Section V.A: 3 hidden layers of 64 tanh units).

Every agent has its own actor and critic; their parameters are stacked along a leading agent axis
and applied with ``jax.vmap``, so one call serves all agents.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    """Fully connected tanh network."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.tanh(nn.Dense(h)(x))
        return nn.Dense(self.out)(x)


class Actor(nn.Module):
    """pi_i(o_i) -> the force agent i asks for, a 2-vector of length at most 1 (units of the largest force).

    The env's action is polar, (magnitude, world angle / pi), and its angle jumps from 1 to -1 where a
    force turns through west: a network with tanh outputs cannot follow a demonstrator across that seam,
    and cloning the APF in that parameterisation reached success 0.02-0.11 where this one reached
    0.51-0.60 (the same demonstrations, networks and updates; ``benchmarks/learning_cpu.md``). So the
    actor outputs a Cartesian force, shrunk radially onto the unit disk (``y / max(1, |y|)``, which keeps
    its direction's gradient outside the disk), and ``mjflock.env.action_from_force`` turns it into the
    env's action. The critics see forces too.
    """

    hidden: Sequence[int]
    action_size: int = 2

    @nn.compact
    def __call__(self, obs):
        y = MLP(self.hidden, self.action_size)(obs)
        return y / jnp.maximum(1.0, jnp.linalg.norm(y, axis=-1, keepdims=True))


class Critic(nn.Module):
    """Q_i(o_1..o_n, F_1..F_n): joint observations and the forces the agents' actions mean, flattened."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs.reshape(obs.shape[:-2] + (-1,)), action.reshape(action.shape[:-2] + (-1,))], -1)
        return MLP(self.hidden, 1)(x)[..., 0]


def init_agents(module: nn.Module, key: jax.Array, num_agents: int, *example):
    """Parameters of ``num_agents`` independent copies of ``module``, stacked on axis 0."""
    return jax.vmap(lambda k: module.init(k, *example))(jax.random.split(key, num_agents))
