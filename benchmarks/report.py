"""What the benchmark scripts share: timing calls, and a markdown report kept with its raw rows beside ``--out``."""

from __future__ import annotations

import collections
import json
import re
import statistics
import time
from pathlib import Path

import jax

from training.core.hlo import NOT_KERNELS, computations, instruction, main_loop_body


def timed(fn, reps: int) -> tuple[float, float]:
    """Best and median seconds of ``reps`` calls of ``fn``, each waited for (``jax.block_until_ready``)."""
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t)
    return min(out), statistics.median(out)


def write(text: str, header: str, rows: list[dict], out: str | None, quiet: bool = False) -> None:
    """Print ``text`` unless ``quiet``; with ``out``, write {"header", "rows"} as JSON there, ``text`` as .md beside it."""
    if not quiet:
        print(text)
    if out:
        Path(out).write_text(json.dumps({"header": header, "rows": rows}, indent=2))
        Path(out).with_suffix(".md").write_text(text + "\n")


def loop_body_chain(hlo: str | dict[str, list[str]], carry_dim: int) -> int:
    """The longest chain of dependent instructions in the main loop body (see :func:`loop_body_ops`).

    What a GPU that runs independent kernels side by side (``--gpu-scheduling CONCURRENT``) must still
    run one after another: a lower bound on the kernels' count per iteration, from data dependencies
    only (an in-place write that must wait for the old value's readers can lengthen it).
    """
    comps = computations(hlo) if isinstance(hlo, str) else hlo
    body = main_loop_body(comps, carry_dim)
    depth: dict[str, int] = {}
    for parsed in map(instruction, comps.get(body, [])):
        if parsed is None:
            continue
        name, _, op, rest = parsed
        operands = re.findall(r"%([\w.\-]+)", rest.split("), ")[0])
        depth[name] = max((depth.get(o, 0) for o in operands), default=0) + (op not in NOT_KERNELS)
    return max(depth.values(), default=0)


def loop_body_ops(hlo: str | dict[str, list[str]], carry_dim: int) -> collections.Counter:
    """The instructions of a compiled program's main loop body by kind: what an iteration launches.

    The main loop is the ``while`` whose carry has an array with a dimension of ``carry_dim`` (the replay
    buffer's capacity, say). Custom calls count by target (``__cublas$gemm`` on a GPU), loops and
    conditionals nested in the body count with their own bodies' instructions under ``nested ...``.
    ``hlo`` is the program's text, or its :func:`training.core.hlo.computations` (parsed once for both).
    """
    comps = computations(hlo) if isinstance(hlo, str) else hlo
    body = main_loop_body(comps, carry_dim)
    counts: collections.Counter = collections.Counter()

    def visit(name, prefix):
        for line in comps.get(name, []):
            parsed = instruction(line)
            if parsed is None or parsed[2] in NOT_KERNELS:
                continue
            op = parsed[2]
            if op == "custom-call":
                target = re.search(r'custom_call_target="([^"]+)"', line)
                op = f"custom-call {target.group(1) if target else '?'}"
            counts[prefix + op] += 1
            for sub in re.findall(r"(?:body|true_computation|false_computation)=%?([\w.\-]+)", line):
                visit(sub, "nested ")
            for group in re.findall(r"branch_computations=\{([^}]*)\}", line):
                for sub in re.findall(r"%?([\w.\-]+)", group):
                    visit(sub, "nested ")

    if body is not None:
        visit(body, "")
    return counts
