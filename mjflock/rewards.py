"""The six reward terms of Qiu et al. (2022), Section III.B, each a small pure function.

Every function works on one environment and returns one value per agent, shape (n,). The env
multiplies r_nav and r_flock by ``Params.unit`` (pixels per unit, Table I), weighs all six with
``Params.w_* / map_size`` (Table I: rho = c / L) and keeps each unweighted term in
``info["reward/<term>"]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjflock.sensors import length

TERMS = ("nav", "flock", "col", "cross", "time", "stab")


def flock_distance(pos):
    """Distance of each agent to the flock centre (mean position): (n, 2) -> (n,)."""
    return length(pos - pos.mean(axis=0))


def target_distance(pos, target):
    """Distance of each agent to the target: (n, 2), (2,) -> (n,)."""
    return length(pos - target)


def nav(d_target_prev, d_target):
    """r_nav = d_tar(t-1) - d_tar(t): positive when the agent moved closer to the target."""
    return d_target_prev - d_target


def flock(d_flock_prev, d_flock, threshold):
    """r_flock = relu(d_f(t-1) - th_f) - relu(d_f(t) - th_f)."""
    return jax.nn.relu(d_flock_prev - threshold) - jax.nn.relu(d_flock - threshold)


def col(readings, threshold):
    """r_col = (d_obs - th_col)^3 where the nearest rangefinder reading d_obs < th_col, else 0.

    readings: (n, K) -> (n,).
    """
    d_obs = readings.min(axis=-1)
    return jnp.where(d_obs < threshold, (d_obs - threshold) ** 3, 0.0)


def cross(pos, threshold):
    """r_cross = sum over the other agents j of (d_ij - th_cross)^3 where d_ij < th_cross.

    d_ij is the distance between agent centres. pos: (n, 2) -> (n,).
    """
    n = pos.shape[0]
    d = length(pos[:, None] - pos[None])
    close = (d < threshold) & ~jnp.eye(n, dtype=bool)
    return jnp.where(close, (d - threshold) ** 3, 0.0).sum(axis=-1)


def time(n):
    """r_time = -1 for every agent at every step."""
    return -jnp.ones((n,))


def stab(force):
    """r_stab = -|F|, the magnitude of the force the agent applied (in units of the maximum force)."""
    return -force
