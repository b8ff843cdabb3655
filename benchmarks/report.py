"""What the benchmark scripts share: timing calls, and a markdown report kept with its raw rows beside ``--out``."""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import jax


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
