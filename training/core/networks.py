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
    """pi_i(o_i) -> a_i in [-1, 1]^2."""

    hidden: Sequence[int]
    action_size: int = 2

    @nn.compact
    def __call__(self, obs):
        return nn.tanh(MLP(self.hidden, self.action_size)(obs))


class Critic(nn.Module):
    """Q_i(o_1..o_n, a_1..a_n): joint observations and actions, flattened."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs.reshape(obs.shape[:-2] + (-1,)), action.reshape(action.shape[:-2] + (-1,))], -1)
        return MLP(self.hidden, 1)(x)[..., 0]


def init_agents(module: nn.Module, key: jax.Array, num_agents: int, *example):
    """Parameters of ``num_agents`` independent copies of ``module``, stacked on axis 0."""
    return jax.vmap(lambda k: module.init(k, *example))(jax.random.split(key, num_agents))
