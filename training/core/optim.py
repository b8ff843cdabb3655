"""Adam whose step a traced flag keeps or drops, with ``optax.adam``'s arithmetic and state.

Runs batched in one program must not all learn at every iteration (before ``learning_starts``; after a
run's last episode; a variant with no pretraining while the others pretrain), so each update is kept or
dropped by a traced flag. Written as ``optax.adam``'s update followed by a select of every leaf between
the new and the old networks, the step made XLA copy two of each parameter's three buffers (the
parameter, ``mu``, ``nu``) every iteration: the parameter's new value was computed from the *unselected*
new ``mu`` and ``nu``, which therefore had to outlive the in-place write of the selected ones. On this
CPU that was 39 extra copies in the loop body of a scanned update (76 against 37 unflagged) and 88
copies against 50 in the compiled online loop's body (``benchmarks/iteration_latency.py`` times the
flagged update beside the plain one). Here every result is selected as soon as it is made and
everything after reads the selected value, so each buffer is read before it is overwritten.

Where ``keep`` holds, every number equals ``optax.adam(lr)``'s to the last bit (``tests/training/
test_optim.py``); the state is optax's own, ``(ScaleByAdamState(count, mu, nu), EmptyState())``, made by
``optax.adam(lr).init``, so checkpoints are unchanged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

B1, B2, EPS = 0.9, 0.999, 1e-8  # optax.adam's defaults


def init(lr: float):
    """The optimiser whose ``init`` makes the state :func:`step` takes (``optax.adam(lr)``)."""
    return optax.adam(lr)


def step(grads, state, params, keep, lr: float):
    """One Adam step of ``params`` along ``grads``, kept where ``keep`` (a traced bool); returns (params, state).

    Where ``keep`` is false, params and state come back unchanged.
    """
    adam, rest = state[0], state[1:]

    def kept(new, old):
        return jnp.where(keep, new, old)

    # optax.tree.update_moment / update_moment_per_elem_norm / safe_increment / bias_correction, in order.
    mu = jax.tree.map(lambda g, m: kept((1 - B1) * g + B1 * m, m), grads, adam.mu)
    nu = jax.tree.map(lambda g, v: kept((1 - B2) * (g ** 2) + B2 * v, v), grads, adam.nu)
    top = jnp.array(jnp.iinfo(adam.count.dtype).max, adam.count.dtype)
    count = kept(jnp.where(adam.count < top, adam.count + 1, top), adam.count)
    bc1, bc2 = 1 - B1 ** count, 1 - B2 ** count

    def new_param(p, m, v):
        update = (m / bc1.astype(m.dtype)) / (jnp.sqrt(v / bc2.astype(v.dtype) + 0.0) + EPS)
        return kept(jnp.asarray(p + (-lr) * update).astype(p.dtype), p)

    params = jax.tree.map(new_param, params, mu, nu)
    return params, (adam._replace(count=count, mu=mu, nu=nu), *rest)


def soft_update(target, online, keep, tau: float):
    """Polyak averaging of target networks, ``(1 - tau) * target + tau * online``, kept where ``keep``."""
    return jax.tree.map(lambda t, s: jnp.where(keep, (1 - tau) * t + tau * s, t), target, online)
