"""What the benchmark scripts share: timing calls, and a markdown report kept with its raw rows beside ``--out``."""

from __future__ import annotations

import collections
import json
import re
import statistics
import time
from pathlib import Path

import jax
from hlo import NOT_KERNELS, computations, instruction, main_loop_body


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
    ``hlo`` is the program's text, or its :func:`hlo.computations` (parsed once for both).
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


PARTS = (
    ("physics (MJX)", "/mujoco/mjx/"),
    ("env (mjflock)", "/mjflock/"),
    ("replay buffer", "/training/core/buffer.py"),
    ("update", "/training/core/networks.py"),
    ("update", "/training/core/losses.py"),
    ("update", "/training/core/optim.py"),
)
"""Where a kernel comes from: the part of the first (innermost) frame of its source whose file matches."""


def loop_body_parts(hlo: str, carry_dim: int) -> collections.Counter:
    """The main loop body's kernels (see :func:`loop_body_ops`) by the part of the iteration they come from.

    Read from the source frames XLA keeps with each instruction (the text's ``StackFrames`` tables): the
    innermost frame in one of :data:`PARTS`' files names the part; frames only in ``learner.py`` count as
    ``update`` inside ``Learner.update``/``_agent_losses`` and as ``loop`` elsewhere; an instruction without
    a frame (copies, fusions XLA made from several sources) as ``no source``. Nested loops' bodies are not
    opened. ``hlo`` is the program's text.
    """
    def table(name):
        block = re.search(rf"^{name}\n(.*?)(?:\n\n|\Z)", hlo, re.M | re.S)
        return block.group(1).splitlines() if block else []

    files = dict(re.match(r'(\d+) "(.*)"', line).groups() for line in table("FileNames"))
    funcs = dict(re.match(r'(\d+) "(.*)"', line).groups() for line in table("FunctionNames"))
    locs = {m.group(1): (files[m.group(2)], funcs[m.group(3)]) for line in table("FileLocations")
            if (m := re.match(r"(\d+) \{file_name_id=(\d+) function_name_id=(\d+)", line))}
    frames = {m.group(1): (m.group(2), m.group(3)) for line in table("StackFrames")
              if (m := re.match(r"(\d+) \{file_location_id=(\d+) parent_frame_id=(\d+)", line))}

    def part(frame):
        seen = set()
        learner = None
        while frame in frames and frame not in seen:
            seen.add(frame)
            loc, frame = frames[frame]
            path, func = locs[loc]
            for name, needle in PARTS:
                if needle in path:
                    return name
            if learner is None and path.endswith("/training/core/learner.py"):
                learner = "update" if func.startswith(("Learner.update", "Learner._agent_losses")) else "loop"
        return learner or "no source"

    comps = computations(hlo)
    counts: collections.Counter = collections.Counter()
    for line in comps.get(main_loop_body(comps, carry_dim), []):
        parsed = instruction(line)
        if parsed is None or parsed[2] in NOT_KERNELS:
            continue
        frame = re.search(r"stack_frame_id=(\d+)", line)
        counts[part(frame.group(1)) if frame else "no source"] += 1
    return counts
