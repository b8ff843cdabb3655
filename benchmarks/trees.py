"""Running a script against another checkout's code, as ``--baseline DIR`` does in program_hash.py, gpu_kernels.py
and iteration_latency.py. A checkout is a folder with that commit's ``mjflock/`` and ``training/``, e.g.
``mkdir -p old-tree && git archive REV mjflock training benchmarks assets | tar x -C old-tree``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def checkout(path: str | Path) -> Path:
    """``path`` resolved, or one clear error (SystemExit) if it is not a checkout of this package."""
    tree = Path(path).resolve()
    if not (tree / "training").is_dir():
        raise SystemExit(f"error: --baseline {path} is not a checkout (no training/ in it).")
    return tree


def run(tree: Path, argv: list[str], what: str, env: dict | None = None, timeout: float | None = None) -> str:
    """The stdout of ``python argv...`` run in ``tree`` with ``tree`` first on its import path (before any
    PYTHONPATH already set, e.g. mujoco installed from wheels into a folder of its own). If it fails: SystemExit
    with "error: {what} failed: " and the last line it wrote to stderr."""
    path = os.pathsep.join([str(tree)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))
    p = subprocess.run([sys.executable, *argv], cwd=tree, env=os.environ | {"PYTHONPATH": path} | (env or {}),
                       capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        lines = [line for line in p.stderr.splitlines() if line.strip()]
        raise SystemExit(f"error: {what} failed: {lines[-1] if lines else f'exit status {p.returncode}'}")
    return p.stdout
