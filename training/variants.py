"""Every method's switches by name: the variants that ``--variants`` accepts.

``PAPER``: the paper's methods and ablations (``training.compare``'s default set; ``results/study.py`` trains
only these);
``VARIANTS``: those and the extensions (``training.pwd.EXTENSIONS``), trained only when named.
"""

import jax
import jax.numpy as jnp

from training import maddpg, marlwd, pwd, svl

PAPER = {**pwd.VARIANTS, **maddpg.VARIANTS, **svl.VARIANTS, **marlwd.VARIANTS}
VARIANTS = {**PAPER, **pwd.EXTENSIONS}


def stacked(names):
    """The switches of the named variants, one row per name: what ``jax.vmap(learner.init)`` takes."""
    return jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *[VARIANTS[v] for v in names])
