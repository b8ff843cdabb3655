"""Reading a compiled XLA program's text (``jax.jit(f).lower(...).compile().as_text()``).

The checks that XLA writes large state in place (the replay buffer, the networks) count ``copy``
instructions whose result has an array dimension no other array of the program has; the benchmarks
count a training loop's instructions per iteration (:func:`main_loop_body`).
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


def computations(hlo: str) -> dict[str, list[str]]:
    """Each computation's instruction lines by name."""
    comps, cur = {}, None
    for line in hlo.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) ", line)
        if head and line.rstrip().endswith("{"):
            cur = comps.setdefault(head.group(1), [])
        elif cur is not None:
            cur.append(line)
    return comps


def main_loop_body(comps: dict[str, list[str]], carry_dim: int) -> str | None:
    """The body of the outermost ``while`` whose carry has an array with a dimension of ``carry_dim``."""
    dim = has_dim(carry_dim)
    bodies = [re.search(r"body=%?([\w.\-]+)", line).group(1) for lines in comps.values() for line in lines
              if " while(" in line and dim.search(line.split(" while(")[0])]
    return bodies[-1] if bodies else None  # the outermost such loop is printed last


NOT_KERNELS = frozenset({"parameter", "get-tuple-element", "tuple", "constant", "bitcast"})
"""Opcodes that launch nothing on a device: they name, bundle or reinterpret buffers."""

_INSTRUCTION = re.compile(r"\s*(?:ROOT )?%([\w.\-]+) = (.*?) ([a-z][\w\-]*)\((.*)")


def instruction(line: str) -> tuple[str, str, str, str] | None:
    """An instruction line's name, result shape, opcode and the text after its opening parenthesis (None if
    the line is not an instruction)."""
    m = _INSTRUCTION.match(line)
    return m.groups() if m else None

