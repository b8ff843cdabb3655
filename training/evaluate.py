"""Score a run folder's trained policies on any arena with the same flock and rays.

    python -m training.evaluate RUN_DIR                          # the arena it was trained on
    python -m training.evaluate RUN_DIR --arena dense --episodes 2500 --out dense.json

Every run of the folder (each method and seed, and each ``--sweep`` entry) plays the same ``--episodes`` fresh
episodes of the arena (layouts from ``--key``, as training's evaluations use ``protocol.eval_seed``), with its
noise-free actors of the latest checkpoint. Printed: the paper's metrics per method, the mean over seeds and its
95% bootstrap interval. An arena whose agents or observations differ from the training arena's is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax

import mjflock
from training.core.evaluate import rollout_episodes, summarize
from training.core.runfolder import EVAL_METRICS
from training.core.stats import summary_cell, summary_stats
from training.policy import load_policies


def evaluate_folder(run_dir, arena: str | None = None, episodes: int = 1000, key: int = 12345,
                    progress: bool = True) -> dict:
    """Per run ``{label, seed, metrics}`` and per method the summary over seeds, on ``arena`` (default: the run's)."""
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1 (it is {episodes}).")
    policies = load_policies(run_dir)
    # Another arena plays the task the policies trained on (the run's --env.* numbers).
    env = policies.env if arena is None else mjflock.make(arena, policies.env.default_params)
    trained = policies.env
    if (env.num_agents, env.obs_size) != (trained.num_agents, trained.obs_size):
        raise ValueError(
            f"arena {env.arena.path} has {env.num_agents} agents with {env.obs_size} observations each, but the "
            f"policies of {run_dir} were trained for {trained.num_agents} agents with {trained.obs_size} "
            f"({trained.num_rays} rays): pick an arena with as many agents and rays (mjflock.arenas.build makes one).")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes * len(policies.labels), desc="evaluate", unit="ep", file=sys.stderr)
    runs = []
    for i, (label, seed) in enumerate(policies.labels):
        out = rollout_episodes(env, policies.act, jax.random.PRNGKey(key), episodes, policy_params=policies.params(i),
                               progress=bar.update if bar is not None else None)
        runs.append({"algo": label, "seed": seed, **summarize(out)})
    if bar is not None:
        bar.close()
    table = {}
    for r in runs:
        table.setdefault(r["algo"], []).append(r)
    methods = [{"algo": algo, "seeds": [r["seed"] for r in rows],
                **{m: summary_stats([r[m] for r in rows]) for m in EVAL_METRICS}} for algo, rows in table.items()]
    return {"run_dir": str(run_dir), "arena": env.arena.path, "arena_sha256": env.arena.sha256,
            "trained_on": trained.arena.path, "episodes": episodes, "key": key, "runs": runs, "methods": methods}


def table(result: dict) -> str:
    lines = [f"{result['run_dir']} on {result['arena']} ({result['episodes']} episodes each; trained on "
             f"{result['trained_on']})", "",
             f"| method | seeds | {' | '.join(EVAL_METRICS)} |", "|" + " --- |" * (2 + len(EVAL_METRICS))]
    for m in result["methods"]:
        lines.append(f"| {m['algo']} | {len(m['seeds'])} | {' | '.join(summary_cell(m[k]) for k in EVAL_METRICS)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a run folder written by training (config.json and checkpoints/)")
    ap.add_argument("--arena", help="arena name or MJCF path to play on (default: the one the run was trained on)")
    ap.add_argument("--episodes", type=int, default=1000, help="episodes per run (the paper's tables: 2,500)")
    ap.add_argument("--key", type=int, default=12345, help="seed of the episodes' layouts, the same for every run")
    ap.add_argument("--out", type=Path, help="also write every run's and method's numbers here as JSON")
    args = ap.parse_args(argv)
    if args.out is not None and args.out.exists():
        print(f"error: {args.out} exists; give another --out or remove it first.", file=sys.stderr)
        return 2
    try:
        result = evaluate_folder(args.run_dir, args.arena, args.episodes, args.key)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table(result))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
