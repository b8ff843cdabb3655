"""How long a whole run would take, projected from the ``metrics.jsonl`` of a part of it.

A paper-preset command stopped early (``--stop-after-seconds``) leaves train rows with ``run_s``, the run's
seconds over all its commands. The projection takes the rates between the first and the last row of each
phase, so that compilation (before the first row) and the stop's checkpoint (after the last) are left out:

* pretraining: seconds per update, times the protocol's pretraining updates;
* online: seconds per env step of a run (one iteration where, as in the paper preset, a run has one env), times the
  protocol's episodes times an episode length L: the mean length of the episodes ended so far (the
  policies are early in training: their episodes run longer), the paper's 47 and the limit of 100.

Evaluations (noise-free, batched) and checkpoints are not in the projection. The totals come from the
``config.json`` beside the metrics, else the paper's (300,000 updates, 200,000 episodes).

    python benchmarks/paper_projection.py runs/pwd-paper/metrics.jsonl
    python benchmarks/paper_projection.py results/raw/paper_pwd/metrics.jsonl.gz   # gzip-compressed rows
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from training.core.runfolder import RunFolderError, read_metrics_text

PAPER = {"pretrain_steps": 300_000, "episodes": 200_000}


def totals(metrics: Path) -> dict:
    """The protocol's pretraining updates and episodes, from the config.json beside ``metrics``."""
    cfg = metrics.with_name("config.json")
    if not cfg.exists():
        return dict(PAPER)
    c = json.loads(cfg.read_text())
    return {"pretrain_steps": c["protocol"]["pretrain_steps"], "episodes": c["protocol"]["episodes"]}


def rates(rows: list[dict], seed: int | None = None) -> dict:
    """Seconds per pretraining update and per online env step of one run (the first, or the first of seed
    ``seed``), and the mean episode length so far."""
    train = [r for r in rows if r.get("kind") == "train" and "run_s" in r]
    if not train:
        raise SystemExit("no train rows with run_s: give the metrics.jsonl of a run made since commit c5ee3ae")
    if seed is not None:
        seeds = sorted({r["seed"] for r in train})
        train = [r for r in train if r["seed"] == seed]
        if not train:
            raise SystemExit(f"no train rows of seed {seed} (the file has seeds {', '.join(map(str, seeds))})")
    first = (train[0]["algo"], train[0]["seed"])
    train = [r for r in train if (r["algo"], r["seed"]) == first]  # one run: the program's runs share its clock
    out: dict = {"run": f"{first[0]} seed {first[1]}"}
    pre = [r for r in train if r.get("phase") == "pretrain"]
    if len(pre) >= 2 and pre[-1]["pretrain_steps"] > pre[0]["pretrain_steps"]:
        steps = pre[-1]["pretrain_steps"] - pre[0]["pretrain_steps"]
        out["pretrain_s_per_update"] = (pre[-1]["run_s"] - pre[0]["run_s"]) / steps
        out["pretrain_rows"] = len(pre)
    on = [r for r in train if r.get("phase") == "online"]
    if len(on) >= 2 and on[-1]["env_steps"] > on[0]["env_steps"]:
        out["online_s_per_step"] = (on[-1]["run_s"] - on[0]["run_s"]) / (on[-1]["env_steps"] - on[0]["env_steps"])
        out["online_rows"] = len(on)
        out["episodes_so_far"] = on[-1]["episodes"]
        out["pretrained"] = on[-1].get("pretrain_steps")  # the updates the run's pretraining made: 0 for MADDPG
        if on[-1]["episodes"] > 0:
            out["mean_length"] = on[-1]["env_steps"] / on[-1]["episodes"]
    return out


def project(r: dict, t: dict) -> list[tuple[str, float]]:
    """(label, minutes) of the whole run for each episode length; empty without both phases' rates (the
    online phase's alone for a method that does not pretrain: ``t["pretrain_steps"]`` 0)."""
    if "online_s_per_step" not in r or (t["pretrain_steps"] and "pretrain_s_per_update" not in r):
        return []
    pre = t["pretrain_steps"] * r["pretrain_s_per_update"] if t["pretrain_steps"] else 0.0
    # Per env step of the run, whatever its envs per iteration: the run needs episodes x L env steps.
    lengths = ([("measured", r["mean_length"])] if "mean_length" in r else []) + [("paper", 47.0), ("limit", 100.0)]
    return [(f"L = {length:.0f} ({label})", (pre + t["episodes"] * length * r["online_s_per_step"]) / 60)
            for label, length in lengths]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("metrics", type=Path, help="a run folder's metrics.jsonl (or a raw folder's metrics.jsonl.gz)")
    ap.add_argument("--seed", type=int, default=None,
                    help="the run of this seed, where one file holds several (default: the file's first run)")
    args = ap.parse_args(argv)
    if not args.metrics.is_file():
        raise SystemExit(f"no file {args.metrics}: give a run folder's metrics.jsonl")
    try:
        rows = [json.loads(line) for line in read_metrics_text(args.metrics).splitlines() if line.strip()]
    except RunFolderError as e:
        raise SystemExit(str(e)) from None
    except ValueError as e:
        raise SystemExit(f"{args.metrics} is not JSON lines ({e})") from None
    r, t = rates(rows, args.seed), totals(args.metrics)
    note = ""
    if r.get("pretrained") == 0:  # online with no pretraining done: the method has none (MADDPG, MARLwD)
        t["pretrain_steps"], note = 0, " (this run's method does not pretrain)"
    print(f"{args.metrics} ({r['run']}); totals: {t['pretrain_steps']:,} pretraining updates{note}, "
          f"{t['episodes']:,} episodes")
    print("\n| what | value |\n| --- | --- |")
    if "pretrain_s_per_update" in r:
        print(f"| pretraining update (over {r['pretrain_rows']} rows) | {r['pretrain_s_per_update'] * 1e6:.0f} µs |")
    if "online_s_per_step" in r:
        print(f"| online env step of a run, its updates included (over {r['online_rows']} rows) "
              f"| {r['online_s_per_step'] * 1e6:.0f} µs |")
        print(f"| episodes ended so far | {r['episodes_so_far']:,} |")
    if "mean_length" in r:
        print(f"| their mean length | {r['mean_length']:.1f} steps |")
    rows_out = project(r, t)
    if not rows_out:
        print("\nNo projection: the rows do not yet span both phases (two rows of each are needed; of the online "
              "phase alone for a method that does not pretrain).")
    for label, minutes in rows_out:
        print(f"| whole run, {label} | {minutes:.1f} min |")


if __name__ == "__main__":
    main()
