"""Every method as the learner's switches, in one table: the only place that names a method.

Each method is the one learner (``training/core/learner.py``) with other loss terms on (``Switches``), so methods
batch like seeds in one program. The method files (``maddpg.py``, ``pwd.py``, ``svl.py``, ``marlwd.py``) describe
them and start their command lines; ``python -m training.compare`` trains any of them side by side.

``PAPER``: the paper's methods and ablations (``training.compare``'s default set; ``results/study.py`` trains only
these). ``EXTENSIONS``: methods beyond the paper, trained only when named. ``FAMILIES``: what each entry point trains.
"""

import jax
import jax.numpy as jnp

from training.core.learner import Switches

_PWD = Switches(pretrain=1.0, pretrain_critic=1.0, pretrain_l2=1.0, pretrain_rl=1.0, pretrain_bc=1.0)

PAPER = {
    # PwD-MARL and its ablations, each the method minus one switch (training/pwd.py).
    "pwd": _PWD,
    "pwd_no_bc": _PWD.replace(pretrain_bc=0.0),
    "pwd_no_rl": _PWD.replace(pretrain_rl=0.0),
    "pwd_no_overfitting": _PWD.replace(pretrain_l2=0.0),
    # MADDPG: no demonstrations, no pretraining (training/maddpg.py).
    "maddpg": Switches(pretrain=0.0),
    # SVL-MARL: the actors pretrained by behaviour cloning alone, the critics not (training/svl.py).
    "svl": Switches(pretrain=1.0, pretrain_critic=0.0, pretrain_l2=0.0, pretrain_rl=0.0, pretrain_bc=1.0),
    # MARLwD: no pretraining; demonstrations in every online update, with a Q-filtered BC term (training/marlwd.py).
    "marlwd": Switches(pretrain=0.0, online_demo=1.0),
}

EXTENSIONS = {
    # PwD's pretraining, then MARLwD's online updates: does keeping the demonstrations keep what pretraining taught?
    "pwd_online_bc": _PWD.replace(online_demo=1.0),
}

VARIANTS = {**PAPER, **EXTENSIONS}

FAMILIES = {
    "training.pwd": ("pwd", "pwd_no_bc", "pwd_no_rl", "pwd_no_overfitting", "pwd_online_bc"),
    "training.maddpg": ("maddpg",),
    "training.svl": ("svl",),
    "training.marlwd": ("marlwd",),
}
"""The variants each method's entry point trains; ``training.compare`` trains any."""


def stacked(names):
    """The switches of the named variants, one row per name: what ``jax.vmap(learner.init)`` takes."""
    return jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *[VARIANTS[v] for v in names])
