"""The kernels of one ``paper``-preset iteration on an H100, counted without a GPU.

XLA can compile for a GPU it does not have ("deviceless" ahead-of-time compilation): JAX's CUDA plugin
builds a topology from a description of the card (``h100_target_config.txtpb``, an H100 80GB HBM3's
numbers) and compiles for it on the CPU. The optimised program is the one a GPU would run, so the
compiled online loop's body tells what an iteration launches: its kernels by kind and by the part of
the iteration they come from (``report.loop_body_parts``), and its longest chain of dependent kernels,
what ``--gpu-scheduling CONCURRENT`` would still run one after another. It tells nothing of their time:
on one H100 the 174 kernels of f0898db's body took 203 µs (``iteration_latency_gpu.md``).

Checked against that GPU: the tree of f0898db, compiled here, has the same 174 kernels (update 72,
env 36, MJX 21, replay buffer 18, loop 17, no source 10; the H100's own compile of it: 69, 35, 21,
18, 18, 13), with JAX 0.10.2's XLA where the GPU machine runs 0.11.2's.

Needs JAX's CUDA plugin, not a GPU or a CUDA install. Put it in an environment of its own: beside the
CPU-only JAX of this package's pins it makes every JAX import look for CUDA first::

    python3 -m venv .venv-aot && .venv-aot/bin/pip install -e '.[gpu-compile]'
    .venv-aot/bin/python benchmarks/gpu_kernels.py                      # this tree, the tuned preset
    .venv-aot/bin/python benchmarks/gpu_kernels.py --sample-first --baseline 771687c --out kernels.json

``--baseline DIR`` (repeatable) compiles an older checkout (a folder with its ``mjflock/`` and
``training/``, e.g. ``git archive f0898db mjflock training | tar x -C f0898db``) in a subprocess, counted
by this tree's ``report``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TARGET = HERE / "h100_target_config.txtpb"
sys.path.insert(0, str(HERE))  # run as a script or with -m
import trees  # noqa: E402


class NoPlugin(RuntimeError):
    pass


def compile_chunk(out: str, runs: int, sample_first: bool, scheduling: str | None, iterations: int,
                  dot_merger: bool = True) -> None:
    """Write the optimised HLO of ``runs`` vmapped PwD-MARL runs' online chunk, compiled for the H100 target.

    Built as training builds it (the online chunk vmapped over runs, jitted with its TrainState donated).
    """
    os.environ.setdefault("JAX_SKIP_CUDA_CONSTRAINTS_CHECK", "1")  # no CUDA install to check: nothing runs
    os.environ["CUDA_VISIBLE_DEVICES"] = "-1"
    import jax
    import jax.numpy as jnp
    from jax.experimental import topologies

    try:
        topo = topologies.get_topology_desc(platform="cuda", target_config=TARGET.read_text(), topology="1x1x1")
    except NotImplementedError:
        raise NoPlugin("compiling for a GPU needs JAX's CUDA plugin (no GPU or CUDA install): in an environment of "
                       "its own, pip install -e '.[gpu-compile]' (benchmarks/gpu_kernels.py says why).") from None
    where = jax.sharding.NamedSharding(topologies.make_mesh(topo, (1,), ("x",)), jax.sharding.PartitionSpec())
    from functools import partial

    import mjflock
    from training.core.config import PRESETS
    from training.core.interact import online_chunk
    from training.core.learner import Learner
    from training.variants import stacked

    cfg = dataclasses.replace(PRESETS["tuned"][1], sample_first=sample_first)
    learner = Learner(mjflock.make("flocking"), cfg)
    ts = jax.jit(jax.vmap(learner.init))(jax.vmap(jax.random.PRNGKey)(jnp.arange(runs)), stacked(["pwd"] * runs))
    options = {} if scheduling is None else {"xla_gpu_command_buffer_scheduling_mode": scheduling}
    if not dot_merger:  # XlaConfig.dot_merger off
        options["xla_gpu_dot_merger_threshold_mb"] = 0
    options = options or None
    chunk = jax.jit(jax.vmap(partial(online_chunk, learner), in_axes=(0, None, None, None)), static_argnums=2,
                    donate_argnums=0, compiler_options=options)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=where), ts)
    Path(out).write_text(chunk.lower(abstract, None, iterations, 10**9).compile().as_text())


def count(hlo: str, capacity: int) -> dict:
    """The loop body's kernels: how many, by kind, by part, and the longest dependent chain."""
    sys.path.insert(0, str(HERE))
    import report
    from hlo import computations

    comps = computations(hlo)
    ops = report.loop_body_ops(comps, capacity)
    return {"kernels": sum(ops.values()), "chain": report.loop_body_chain(comps, capacity),
            "by kind": dict(ops.most_common()), "by part": dict(report.loop_body_parts(hlo, capacity).most_common())}


def _compiled(tree: Path, args, out: str) -> None:
    """Compile in a subprocess whose imports come from ``tree`` (this file's ``--compile-only``)."""
    cmd = [str(Path(__file__).resolve()), "--compile-only", out, "--runs", str(args.runs),
           "--iterations", str(args.iterations)] + (["--sample-first"] if args.sample_first else []) + \
          (["--scheduling", args.scheduling] if args.scheduling else []) + \
          (["--no-dot-merger"] if args.no_dot_merger else [])
    trees.run(tree, cmd, f"compiling {tree}")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1, help="vmapped runs in the program")
    ap.add_argument("--iterations", type=int, default=1_000, help="iterations per chunk (the scan's length)")
    ap.add_argument("--sample-first", action="store_true", help="LearnerConfig.sample_first (a --baseline "
                                                                "tree must know it)")
    ap.add_argument("--scheduling", default=None, help="xla_gpu_command_buffer_scheduling_mode (e.g. CONCURRENT)")
    ap.add_argument("--no-dot-merger", action="store_true", help="XLA's dot merger off (XlaConfig.dot_merger)")
    ap.add_argument("--baseline", action="append", default=[], help="repeat: an older checkout to count beside")
    ap.add_argument("--hlo-out", default=None, help="also keep this tree's optimised HLO text here")
    ap.add_argument("--out", default=None, help="write the rows as JSON here (a .md of the table beside it)")
    ap.add_argument("--compile-only", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        raise SystemExit("error: --runs and --iterations must be at least 1.")
    if args.compile_only:
        try:
            compile_chunk(args.compile_only, args.runs, args.sample_first, args.scheduling, args.iterations,
                          not args.no_dot_merger)
        except NoPlugin as e:
            raise SystemExit(f"error: {e}") from None
        return []
    from training.core.config import PRESETS

    capacity = PRESETS["tuned"][1].buffer_size
    checkouts = [("this tree", ROOT)] + [(b, trees.checkout(b)) for b in args.baseline]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, tree in checkouts:
            out = args.hlo_out if tree == ROOT and args.hlo_out else str(Path(tmp) / "chunk.txt")
            t = time.perf_counter()
            _compiled(tree, args, out)
            rows.append({"tree": name, **count(Path(out).read_text(), capacity),
                         "compile_s": round(time.perf_counter() - t, 1)})
            print(f"{name}: {rows[-1]['kernels']} kernels, chain {rows[-1]['chain']}; by part {rows[-1]['by part']}",
                  flush=True)
    options = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in
                       (("runs", args.runs), ("scheduling", args.scheduling)) if v) + \
        (" --sample-first" if args.sample_first else "") + (" --no-dot-merger" if args.no_dot_merger else "")
    header = (f"target: {TARGET.name} (NVIDIA H100 80GB HBM3), compiled on the CPU; {time.strftime('%Y-%m-%d')}\n"
              f"command: python benchmarks/gpu_kernels.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    parts = sorted({p for r in rows for p in r["by part"]})
    lines = [header, "", f"options: {options.strip() or 'the paper preset as it is'}", "",
             "| tree | kernels | longest chain | " + " | ".join(parts) + " |", "| --- " * (3 + len(parts)) + "|"]
    lines += [f"| {r['tree']} | {r['kernels']} | {r['chain']} | " + " | ".join(str(r["by part"].get(p, 0)) for p in parts)
              + " |" for r in rows]
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(json.dumps({"header": header, "rows": rows}, indent=2))
        Path(args.out).with_suffix(".md").write_text(text + "\n")
    return rows


if __name__ == "__main__":
    if "--compile-only" not in sys.argv:  # a compile-only subprocess imports the tree its PYTHONPATH names
        sys.path.insert(0, str(ROOT))
    main()
