"""Every method's switches by name: the variants that ``--variants`` accepts."""

import jax
import jax.numpy as jnp

from training import maddpg, marlwd, pwd, svl

VARIANTS = {**pwd.VARIANTS, **maddpg.VARIANTS, **svl.VARIANTS, **marlwd.VARIANTS}


def stacked(names):
    """The switches of the named variants, one row per name: what ``jax.vmap(learner.init)`` takes."""
    return jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *[VARIANTS[v] for v in names])
