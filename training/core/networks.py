"""Actor and centralised critic networks (Section V.A: 3 hidden layers of 64 tanh units).

Every agent has its own actor and critic; their parameters are stacked along a leading agent axis
and applied with ``jax.vmap``, so one call serves all agents.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax import lax


@jax.custom_vjp
def matmul(x, w):
    """``x @ w`` over ``x``'s last axis, whose weight gradient comes out in ``w``'s own [in, out] order.

    JAX differentiates ``x @ w`` with respect to ``w`` as ``dot(g, x)``, an [out, in] matrix, followed by a
    transpose. On a GPU XLA fused that transpose into the multi-output fusion that updates the weight, its
    Adam moments and its target network together, and a fusion that reads its operands transposed may not
    write its result in place: the loop body copied 22 of the networks' weight matrices every iteration
    (``benchmarks/iteration_latency_gpu.md``). Here the weight gradient is ``dot(x, g)`` contracted over
    the batch axes, the same products, already in [in, out] order, so the update reads every operand
    at the index it writes. Being a ``jax.custom_vjp``, it has reverse-mode derivatives only (``jax.grad``,
    ``jax.vjp``, of any order); JAX refuses ``jax.jvp`` through it.
    """
    return x @ w


def _matmul_fwd(x, w):
    return x @ w, (x, w)


def _matmul_bwd(res, g):
    x, w = res
    batch = tuple(range(x.ndim - 1))
    gx = lax.dot_general(g, w, (((g.ndim - 1,), (1,)), ((), ())))
    gw = lax.dot_general(x, g, ((batch, batch), ((), ())))
    return gx, gw


matmul.defvjp(_matmul_fwd, _matmul_bwd)


class Dense(nn.Module):
    """``flax.linen.Dense``'s layer (the same parameters, names, shapes and initialisers) on :func:`matmul`."""

    features: int

    @nn.compact
    def __call__(self, x):
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return matmul(x, kernel) + bias


class MLP(nn.Module):
    """Fully connected tanh network."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.tanh(Dense(h)(x))
        return Dense(self.out)(x)


class Actor(nn.Module):
    """pi_i(o_i) before its head: two numbers per agent, which :func:`cartesian_head` or :func:`polar_head`
    makes into the agent's output (``LearnerConfig.action_head``)."""

    hidden: Sequence[int]
    action_size: int = 2

    @nn.compact
    def __call__(self, obs):
        return MLP(self.hidden, self.action_size)(obs)


def cartesian_head(y):
    """A force on the unit disk from the network's two numbers: ``y`` shrunk radially (``y / max(1, |y|)``).

    Ours. The env's action is polar, (magnitude, world angle / pi), and its angle jumps from 1 to -1 where a
    force turns through west: a network with tanh outputs cannot follow a demonstrator across that seam,
    and cloning the APF in that parameterisation reached success 0.02-0.11 where this one reached
    0.51-0.60 (the same demonstrations, networks and updates; ``benchmarks/learning_cpu.md``). Outside the
    disk the shrink keeps the gradient along the force's direction; ``mjflock.env.action_from_force``
    turns the force into the env's action, and the critics see forces.
    """
    # |y| summed by hand over its few components: as a reduction it is a GPU kernel of its own, here it
    # joins its neighbours' fusion (mjflock.sensors.dot says more).
    length = jnp.sqrt(sum(y[..., k] ** 2 for k in range(y.shape[-1])))
    return y / jnp.maximum(1.0, length)[..., None]


def polar_head(y):
    """(magnitude, angle / pi) in [-1, 1]^2: ``tanh(y)``, as DDPG bounds its actions.

    The paper's: its actors output "the magnitude and angle of the force". What the magnitude's number means
    is the head's reading (``LearnerConfig.action_head``): the env's action, where -1 is no force
    (:func:`polar_action`), or a signed magnitude, where 0 is no force (:func:`signed_polar_force`).
    """
    return jnp.tanh(y)


def signed_polar_force(u):
    """The force (..., 2) that a signed magnitude and an angle ``u = (m, angle / pi)`` mean: ``m`` along the
    angle, a negative ``m`` pushing the other way; ``u`` is clipped to [-1, 1]^2 first.

    With the env's own action, magnitude ``(a_0 + 1) / 2``, no force lies at ``a_0 = -1``, where the tanh has
    no slope: r_stab = -|F| pushes every actor there early in training, and its gradient cannot bring it back
    (``docs/results.md``). Here no force lies at the tanh's centre, where its slope is largest.
    """
    u = jnp.clip(u, -1.0, 1.0)
    angle = jnp.pi * u[..., 1]
    return u[..., :1] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def signed_polar_of_action(action):
    """The signed magnitude and angle ``(m, angle / pi)`` with ``m >= 0`` that mean the env's ``action``."""
    return jnp.stack([(action[..., 0] + 1.0) / 2.0, action[..., 1]], axis=-1)


class Critic(nn.Module):
    """Q_i(o_1..o_n, u_1..u_n): joint observations and the agents' outputs (forces or polar actions), flattened."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs.reshape(obs.shape[:-2] + (-1,)), action.reshape(action.shape[:-2] + (-1,))], -1)
        return MLP(self.hidden, 1)(x)[..., 0]


def init_agents(module: nn.Module, key: jax.Array, num_agents: int, *example):
    """Parameters of ``num_agents`` independent copies of ``module``, stacked on axis 0."""
    return jax.vmap(lambda k: module.init(k, *example))(jax.random.split(key, num_agents))
