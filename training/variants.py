"""Every method's switches by name: the variants that ``--variants`` accepts."""

from training import maddpg, marlwd, pwd, svl

VARIANTS = {**pwd.VARIANTS, **maddpg.VARIANTS, **svl.VARIANTS, **marlwd.VARIANTS}
