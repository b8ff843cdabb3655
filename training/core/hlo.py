"""Reading a compiled XLA program's text (``jax.jit(f).lower(...).compile().as_text()``).

The checks that XLA writes large state in place (the replay buffer, the networks) count ``copy``
instructions whose result has an array dimension no other array of the program has.
"""

from __future__ import annotations

import re


def has_dim(dim: int) -> re.Pattern:
    """Matches a shape text (``f32[3,300000,15]``) with ``dim`` among its dimensions."""
    return re.compile(rf"[\[,]{dim}[,\]]")


def copies_with_dim(hlo: str, dim: int) -> list[str]:
    """The program's ``copy`` instructions whose result shape has the dimension ``dim``."""
    sized = has_dim(dim)
    return [line for line in hlo.splitlines() if " copy(" in line and sized.search(line.split(" copy(")[0])]
