"""Which arenas rank methods: MADDPG against PwD-MARL on every gallery arena, the same schedule for both.

    python -m benchmarks.headroom --parallel 5 --out FILE.md     # one GPU: five programs of 10 runs at once

A benchmark on which every method ends at the same number cannot rank methods. For each arena of ``--arenas``
(default: the shipped gallery) one ``training.compare`` program trains ``--variants`` at ``--seeds`` seeds under
``--preset`` (default ``paper_force_critic``: the paper's method in the one reading of it that learns), on the
paper's 200,000-episode schedule stopped at ``--episodes`` (the noise decays as in a whole run), and scores every
run on the same ``--eval-episodes`` noise-free episodes there. Its demonstrations are the APF's on that arena.

The table: success per method (mean over seeds, 95% bootstrap interval), the second method minus the first with
its interval (each method's seeds resampled on their own), and whether that interval is clear of zero (the arena
separates the two); the same for the exploring success of the training episodes (every episode up to
``--episodes``, the area under the paper's learning curve). ``--parallel`` programs run at once, each its own
process: on a GPU a program of 10 runs leaves most of the card idle (its time goes in launching small kernels),
so several share it well. A program stopped by ``--budget-seconds`` is checkpointed in its folder under ``--runs``,
and the same command resumes it (on the same machine).
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

from training.core.runfolder import read_rows, run_seconds
from training.core.stats import diff_cell, summary_cell, summary_stats


def gallery() -> list[str]:
    import mjflock

    return list(mjflock.registered())


def point_name(episodes: int) -> str:
    return f"episodes_{episodes}"


def scores(run_dir: Path, episodes: int) -> dict[str, dict[int, dict]]:
    """Per method and seed: the noise-free success after pretraining and at ``episodes``, and the exploring success
    of every training episode up to ``episodes`` (episode-weighted); the runs that have not reached ``episodes``
    are left out."""
    out: dict[str, dict[int, dict]] = {}
    for _, row in read_rows(run_dir):
        entry = out.setdefault(row.get("algo"), {}).setdefault(row.get("seed"), {"successes": 0.0, "episodes": 0})
        if row.get("kind") == "eval":
            entry[row["point"]] = row["eval/success_rate"]
        elif row.get("kind") == "train" and row.get("phase") == "online":
            done = min(row["episodes"], episodes) - entry["episodes"]  # the episodes this row adds before the stop
            if done > 0:
                entry["successes"] += row["charts/success_rate"] * done
                entry["episodes"] += done
    finished = {}
    for algo, seeds in out.items():
        kept = {seed: e | {"exploring": e["successes"] / e["episodes"]} for seed, e in seeds.items()
                if point_name(episodes) in e and e["episodes"] > 0}
        if kept:
            finished[algo] = kept
    return finished


def eval_points(episodes: int) -> list[int]:
    """The stop point and the paper's later ones (its table's 100,000 and 200,000), so that a program can be resumed
    past ``--episodes`` to the whole protocol."""
    return sorted({episodes} | {p for p in (100_000, 200_000) if p > episodes})


def complete(got: dict[str, dict[int, dict]], variants: list[str], seeds: int) -> bool:
    """Whether :func:`scores` holds every seed of every variant."""
    return all(len(got.get(v, {})) == seeds for v in variants)


def finished(run_dir: Path, variants: list[str], seeds: int, episodes: int) -> bool:
    return (run_dir / "config.json").exists() and complete(scores(run_dir, episodes), variants, seeds)


def command(args, arena: str, run_dir: Path) -> list[str]:
    base = [sys.executable, "-m", "training.compare", "--run-dir", str(run_dir),
            "--stop-after-episodes", str(args.episodes)]
    if args.budget_seconds:
        base += ["--stop-after-seconds", str(args.budget_seconds)]
    if (run_dir / "config.json").exists():
        return base + ["--resume"]
    return base + ["--preset", args.preset, "--variants", *args.variants, "--num-seeds", str(args.seeds),
                   "--arena", arena, "--protocol.eval-episodes", str(args.eval_episodes),
                   "--protocol.record-episodes", "0",
                   "--protocol.eval-points", *map(str, eval_points(args.episodes)), *args.extra]


def train_all(args, todo: list[tuple[str, Path]]) -> None:
    """Run the programs of ``todo``, ``--parallel`` at once, each logging to ``<folder>.log`` beside its folder."""
    waiting, running = list(todo), []
    while waiting or running:
        while waiting and len(running) < args.parallel:
            arena, run_dir = waiting.pop(0)
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            log = open(run_dir.parent / f"{run_dir.name}.log", "a")
            cmd = command(args, arena, run_dir)
            print(f"{arena}: {shlex.join(cmd[1:])}", file=sys.stderr)
            running.append((arena, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log, time.time()))
        time.sleep(2)
        for item in list(running):
            arena, proc, log, start = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                print(f"{arena}: exited with {proc.returncode} after {time.time() - start:.0f} s", file=sys.stderr)


def verdict(eval_clear: bool, exploring_clear: bool, means: list[float], exploring_means: list[float],
            floor: float) -> str:
    """Which measures separate the methods: an interval clear of zero counts only where a method's mean reaches
    ``floor`` (two methods that both all but never succeed are not told apart by a few lucky episodes)."""
    ev = eval_clear and max(means) >= floor
    ex = exploring_clear and max(exploring_means) >= floor
    if not ev and not ex and max(means) < floor and max(exploring_means) < floor:
        return "neither learns"
    return {(True, True): "both", (True, False): "evaluation", (False, True): "exploring", (False, False): "no"}[
        (ev, ex)]


def header(args, argv) -> list[str]:
    """The table's first two lines: the command, and the date, machine and schedule."""
    import jax

    from benchmarks.reset_cost import cpu_name

    device = jax.devices()[0]
    return [
        f"Command: `python -m benchmarks.headroom {shlex.join(sys.argv[1:] if argv is None else argv)}`  ",
        f"Date: {datetime.date.today()}; device: {device.device_kind} ({device.platform}), {cpu_name()}; "
        f"jax {jax.__version__}; preset {args.preset}, its schedule stopped at {args.episodes:,} episodes, "
        f"{args.seeds} seeds, {args.eval_episodes:,} noise-free evaluation episodes."]


def report(args, rows: list[dict], head: list[str]) -> str:
    first, second = args.variants
    lines = [
        *head,
        "",
        f"Noise-free success at {args.episodes:,} episodes and the exploring success of the training episodes up to "
        f"there: mean over seeds [95% bootstrap interval]; {second} − {first} with its interval (* clear of zero); "
        f"separates: the measures whose interval is clear of zero where a method's mean reaches {args.floor} "
        f"(\"neither learns\": both below it on both); the program's seconds (every run of both methods in one "
        "program, compiles, pretraining and evaluations included).",
        "",
        f"| arena | agents | {second} after pretraining | {first} | {second} | {second} − {first} | "
        f"exploring, {first} | exploring, {second} | {second} − {first} | separates | program s |",
        "| --- | ---: |" + " ---: |" * 7 + " --- | ---: |"]
    for r in rows:
        a, b = r["scores"][first], r["scores"][second]
        point = point_name(args.episodes)
        ea, eb = [a[s][point] for s in sorted(a)], [b[s][point] for s in sorted(b)]
        xa, xb = [a[s]["exploring"] for s in sorted(a)], [b[s]["exploring"] for s in sorted(b)]
        pre = [b[s]["pretrain"] for s in sorted(b) if "pretrain" in b[s]]
        diff, clear = diff_cell(eb, ea)
        xdiff, xclear = diff_cell(xb, xa)
        means = [sum(ea) / len(ea), sum(eb) / len(eb)]
        exploring_means = [sum(xa) / len(xa), sum(xb) / len(xb)]
        lines.append(f"| {r['arena']} | {r['agents']} | {summary_cell(summary_stats(pre)) if pre else '-'} | "
                     f"{summary_cell(summary_stats(ea))} | {summary_cell(summary_stats(eb))} | {diff} | "
                     f"{summary_cell(summary_stats(xa))} | {summary_cell(summary_stats(xb))} | {xdiff} | "
                     f"{verdict(clear, xclear, means, exploring_means, args.floor)} | {r['seconds']:.0f} |")
    return "\n".join(lines)


def rebuild(ap: argparse.ArgumentParser, table: Path) -> str:
    """``table`` (.md) made again from its numbers (the .json beside it) under today's reading: its command is
    parsed from its first line, its first two lines (command, date, machine) are kept."""
    numbers = table.with_suffix(".json")
    if not table.exists() or not numbers.exists():
        raise SystemExit(f"--rebuild {table}: needs the table and its numbers ({numbers}), as --out wrote them.")
    head = table.read_text().splitlines()[:2]
    prefix = "Command: `python -m benchmarks.headroom "
    if not head or not head[0].startswith(prefix):
        raise SystemExit(f"--rebuild {table}: its first line is not a headroom command ({prefix}...`).")
    args = ap.parse_args(shlex.split(head[0][len(prefix):].rstrip().rstrip("`")))
    text = report(args, json.loads(numbers.read_text()), head)
    table.write_text(text + "\n")
    return text


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arenas", nargs="+", default=None, help="arena names or MJCF paths (default: the gallery)")
    ap.add_argument("--variants", nargs=2, default=["maddpg", "pwd"], metavar=("FIRST", "SECOND"))
    ap.add_argument("--preset", default="paper_force_critic")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=20_000, help="where every run stops and is scored")
    ap.add_argument("--eval-episodes", type=int, default=2_500)
    ap.add_argument("--parallel", type=int, default=1, help="programs running at once, one process each")
    ap.add_argument("--budget-seconds", type=float, default=None,
                    help="stop each program (checkpointed) after this long; the same command resumes it")
    ap.add_argument("--runs", type=Path, default=Path("runs/headroom"))
    ap.add_argument("--out", type=Path, help="also write the table here (Markdown, and its numbers as .json)")
    ap.add_argument("--floor", type=float, default=0.01,
                    help="a difference separates only where a method's mean success reaches this (default 0.01)")
    ap.add_argument("--rebuild", type=Path, metavar="TABLE.md",
                    help="make a table written by --out again from its .json (no training), e.g. after a change to "
                         "how it reads; its command, date and machine are kept")
    ap.add_argument("extra", nargs="*", help="after --: more flags for every new program (e.g. --protocol.episodes 48)")
    args = ap.parse_args(argv)
    if args.rebuild is not None:
        print(rebuild(ap, args.rebuild))
        return []
    if args.seeds < 2:
        ap.error("--seeds must be at least 2: an interval over seeds needs two")
    if args.episodes < 1 or args.eval_episodes < 1 or args.parallel < 1:
        ap.error("--episodes, --eval-episodes and --parallel must be at least 1")
    import mjflock

    arenas = args.arenas or gallery()
    envs = {arena: mjflock.resolve_arena(arena) for arena in arenas}  # a wrong name fails here, before any training
    folders = {arena: args.runs / Path(arena).stem for arena in arenas}
    todo = [(a, d) for a, d in folders.items() if not finished(d, args.variants, args.seeds, args.episodes)]
    train_all(args, todo)
    got = {a: scores(d, args.episodes) if (d / "config.json").exists() else {} for a, d in folders.items()}
    left = [a for a in folders if not complete(got[a], args.variants, args.seeds)]
    if left:
        raise SystemExit(f"{', '.join(left)}: not at {args.episodes:,} episodes yet (see the .log beside each "
                         f"folder under {args.runs}); run the same command again to resume.")
    rows = []
    for arena, run_dir in folders.items():
        rows.append({"arena": Path(arena).stem, "agents": envs[arena].num_agents,
                     "seconds": run_seconds(run_dir), "scores": got[arena]})
    table = report(args, rows, header(args, argv))
    print(table)
    if args.out is not None:
        args.out.write_text(table + "\n")
        args.out.with_suffix(".json").write_text(json.dumps(rows, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
