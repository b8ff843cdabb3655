"""The loss terms every method is built from, each a small pure function.

Arrays are per agent: ``q`` has shape (M,) for a minibatch of M samples.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def td_target(reward, terminated, q_next, gamma):
    """y = r + gamma * Q'(o', pi'(o')), not bootstrapped through a true terminal state.

    A time-limit truncation is not ``terminated``: it bootstraps from its true last observation.
    """
    return reward + gamma * (1.0 - terminated.astype(reward.dtype)) * q_next


def pooled_td_loss(q, y, q_demo, y_demo, w_demo):
    """The TD loss over one minibatch of online and demonstration samples together (MARLwD, Nair et al. 2018).

    Each demonstration sample counts ``w_demo`` (0 or 1) times as much as an online one: the mean
    squared error over the ``M + w_demo * M_d`` samples, not a mean of each part added with equal
    weight (which gave 8 demonstrations the weight of 32 online samples).
    """
    se = jnp.sum((q - jax.lax.stop_gradient(y)) ** 2)
    se_demo = jnp.sum((q_demo - jax.lax.stop_gradient(y_demo)) ** 2)
    return (se + w_demo * se_demo) / (q.size + w_demo * q_demo.size)


def critic_td_loss(q, y):
    """Mean squared TD error; the target carries no gradient."""
    return jnp.mean((q - jax.lax.stop_gradient(y)) ** 2)


def l2_norm(params):
    """||theta||_2, the L2 norm of all parameters (PwD's overfitting term, Eq. for L_critic^pretrain)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(p)) for p in jax.tree.leaves(params)))


def policy_loss(q_pi):
    """-Q(o, pi(o)): the deterministic policy gradient objective (MADDPG)."""
    return -jnp.mean(q_pi)


def bc_loss(pi, a_demo, mask=None):
    """(1/M) sum over samples of ||pi(o) - a_demo||^2, optionally only where ``mask`` holds."""
    se = jnp.sum((pi - a_demo) ** 2, axis=-1)
    if mask is not None:
        se = se * mask
    return jnp.mean(se)


def q_filter(q_demo, q_pi):
    """Nair et al. (2018): clone the demonstration only where the critic prefers it to the policy."""
    return jax.lax.stop_gradient((q_demo > q_pi).astype(q_pi.dtype))


def bc_scale(q_pi, alpha, form):
    """Weights (w_rl, w_bc) that put the BC term on the RL term's scale; no gradient flows through them.

    ``form`` 0 (the paper's): beta = alpha / M * sum |Q(o, pi(o))| multiplies the BC term.
    ``form`` 1 (TD3+BC, Fujimoto & Gu 2021): lambda = alpha / mean |Q| multiplies the RL term.
    """
    mean_abs_q = jax.lax.stop_gradient(jnp.mean(jnp.abs(q_pi)))
    paper = (jnp.ones_like(mean_abs_q), alpha * mean_abs_q)
    td3bc = (alpha / jnp.maximum(mean_abs_q, 1e-6), jnp.ones_like(mean_abs_q))
    return tuple(jnp.where(form == 1, b, a) for a, b in zip(paper, td3bc, strict=True))
