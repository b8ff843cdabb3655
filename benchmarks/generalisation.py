"""Policies on arenas they never saw: train on one arena or on a set of them, score every run on every arena.

    python -m benchmarks.generalisation --out benchmarks/generalisation_cpu.md     # 2-core CPU, about 40 min

The arenas have 3 agents and 7 rays each, so one policy plays them all: the shipped ``flocking`` (the paper's),
``dense`` and ``corridor``, and two made by ``mjflock.arenas.build``: ``open`` (no walls, a 30-unit map, 2 round
and 7 square obstacles of 2-4) and ``pillars`` (walls, 12 round obstacles of 1.5-2.5 and no boxes). Each training
(``--train``, as ``training.compare --arena``: an arena, or a set of them joined by commas, whose every episode
plays one member) writes a run folder under ``--runs`` (a folder already there is resumed, or only scored if finished);
every run of it then plays ``--episodes`` fresh episodes of every arena of ``--test`` (``training.evaluate``: the
same layouts for every run). The table: success per training and test arena, the mean over seeds and its 95%
bootstrap interval; a star marks an arena the training never played.
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import sys
import time
from pathlib import Path

import jax

from benchmarks.reset_cost import cpu_name
from mjflock import arenas
from training.cli import parse, program, train
from training.core.runfolder import run_seconds
from training.core.stats import summary_cell
from training.evaluate import evaluate_folder

GENERATED = {
    "open": dict(walls=False, map_size=30.0, round_obstacles=2, square_obstacles=7, obstacle_size_range=(2.0, 4.0)),
    "pillars": dict(round_obstacles=12, square_obstacles=0, obstacle_size_range=(1.5, 2.5)),
}
"""The arenas made here, by ``mjflock.arenas.build``'s numbers (the rest are the paper's)."""


def arena_files(folder: Path) -> dict[str, str]:
    """The generated arenas written to ``folder`` (kept where they are: a run folder names its arena's file)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, numbers in GENERATED.items():
        path = folder / f"{name}.xml"
        xml = arenas.build(**numbers)
        if not path.exists() or path.read_text() != xml:
            path.write_text(xml)
        out[name] = str(path)
    return out


def resolve(spec: str, files: dict[str, str]) -> str:
    """An arena (or a set, joined by commas) with the generated names replaced by their files."""
    return ",".join(files.get(part, part) for part in spec.split(","))


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", nargs="+", default=["flocking", "dense", "flocking,corridor,open"],
                    help="one training per entry: an arena or a set of arenas joined by commas")
    ap.add_argument("--test", nargs="+", default=["flocking", "dense", "corridor", "open", "pillars"])
    ap.add_argument("--variant", default="maddpg")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes-train", type=int, default=6_000, help="training episodes (the cpu preset's schedule)")
    ap.add_argument("--episodes", type=int, default=1_000, help="evaluation episodes per run and test arena")
    ap.add_argument("--runs", type=Path, default=Path("runs/generalisation"))
    ap.add_argument("--out", type=Path, help="also write the table here (Markdown)")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.episodes < 1 or args.episodes_train < 1:
        ap.error("--seeds, --episodes and --episodes-train must be at least 1")
    files = arena_files(args.runs / "arenas")
    results = []
    for spec in args.train:
        run_dir = args.runs / spec.replace(",", "+")
        if not (run_dir / "results.md").exists():  # written when a run finishes
            flags = (["--resume"] if (run_dir / "config.json").exists() else
                     ["--preset", "cpu", "--variants", args.variant, "--num-seeds", str(args.seeds),
                      "--arena", resolve(spec, files), "--protocol.episodes", str(args.episodes_train),
                      "--protocol.eval-points", str(args.episodes_train), "--protocol.record-episodes", "0"])
            start = time.perf_counter()
            out = train(program(parse((args.variant,), flags + ["--run-dir", str(run_dir)])))
            if out.get("stopped"):  # a signal: the run is checkpointed, and the same command resumes it
                raise SystemExit(f"{spec}: stopped before the end; run the same command again to resume it.")
            print(f"{spec}: trained in {time.perf_counter() - start:.0f} s", file=sys.stderr)
        seconds = run_seconds(run_dir)
        for test in args.test:
            scored = evaluate_folder(run_dir, resolve(test, files), args.episodes, progress=False)
            results.append({"train": spec, "test": test, "seen": test in spec.split(","), "train_seconds": seconds,
                            "success": scored["methods"][0]["success_rate"]})
    table = report(args, results, argv)
    print(table)
    if args.out is not None:
        args.out.write_text(table + "\n")
        (args.out.with_suffix(".json")).write_text(json.dumps(results, indent=2) + "\n")
    return results


def report(args, results: list[dict], argv) -> str:
    device = jax.devices()[0]
    lines = [
        f"Command: `python -m benchmarks.generalisation {shlex.join(sys.argv[1:] if argv is None else argv)}`  ",
        f"Date: {datetime.date.today()}; device: {device.device_kind} ({device.platform}), {cpu_name()}; "
        f"jax {jax.__version__}; {args.variant}, preset cpu, {args.episodes_train:,} training episodes, "
        f"{args.seeds} seeds; {args.episodes:,} evaluation episodes per run and arena.",
        "", "Success rate, mean over seeds [95% bootstrap interval]; * an arena the training never played; the "
        "training's seconds (every seed in one program, compiles and its own evaluations included).", "",
        f"| trained on | {' | '.join(args.test)} | training s |", "| --- |" + " ---: |" * (len(args.test) + 1)]
    for spec in args.train:
        cells = []
        for test in args.test:
            r = next(r for r in results if r["train"] == spec and r["test"] == test)
            cells.append(summary_cell(r["success"]) + ("" if r["seen"] else " *"))
        lines.append(f"| {spec.replace(',', ' + ')} | {' | '.join(cells)} | {r['train_seconds']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
