"""Env speed and the APF demonstrator's success against the number of agents, on arenas made by one function.

    python -m benchmarks.agent_scaling                                   # 2-core CPU: 512 envs
    python -m benchmarks.agent_scaling --envs 32768 --out FILE.md        # one GPU at a large batch

Each flock size gets ``benchmarks.reset_cost.generated(n)``: the paper's arena (walls, 5 round and 5 square
obstacles) with a start disk twice the radius of the tightest packing of the agents' start disks, and the obstacles
and map grown with it. Per size: env steps/s of ``env.step_autoreset_batch`` with random actions (a ``lax.scan`` of
16 steps, median of ``--reps`` after a warm-up; ``reset_cost.measure``), agent-steps/s (the same times the agents),
the bytes of one env's state, and the success, length and flock distance of ``training.apf`` (standard setting) on
``--apf-episodes`` fresh episodes.

``--learning``: trained success per flock size (``--learn-agents``, default 3, 6 and 12): MADDPG and PwD-MARL
(``--variants``), ``--seeds`` seeds each, in one program per size (``training.compare``, preset cpu, with
``--learn-episodes`` episodes and ``--learn-pretrain`` pretraining updates; demonstrations of the APF, made for
each arena); its run folders under ``--runs`` are resumed, or only read if finished. Per method and size: the
final evaluation's success (mean over seeds, 95% bootstrap interval), the program's seconds, the replay
buffers' and the whole training state's bytes (every run's), and the critic's input.

``--training``: a second table, one run of the paper's sizes (1 env, one minibatch-32 update per agent per
iteration, MADDPG; ``benchmarks/train_throughput.py``'s measure) per flock size: the centralised critic's input,
the replay buffer's bytes at ``--train-buffer`` transitions, the latency of a pretraining update and of an online
iteration, and the compile. A flock whose buffer would exceed ``--max-buffer-gib`` is reported, not allocated.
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
import numpy as np

import mjflock
from benchmarks.reset_cost import cpu_name, generated, measure
from training import apf


def tree_bytes(shapes) -> int:
    """Bytes of every leaf of a pytree of arrays or shapes (``jax.eval_shape``'s result)."""
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def state_bytes(env: mjflock.FlockEnv) -> int:
    """Bytes of one env's state (every leaf of ``env.reset``'s result)."""
    return tree_bytes(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, nargs="+", default=[3, 8, 16, 32, 64])
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--apf-episodes", type=int, default=200)
    ap.add_argument("--training", action="store_true", help="also time training at each flock size")
    ap.add_argument("--training-only", action="store_true", help="the training table alone")
    ap.add_argument("--train-buffer", type=int, default=300_000, help="replay capacity of the timed runs (the paper's)")
    ap.add_argument("--max-buffer-gib", type=float, default=4.0)
    ap.add_argument("--learning", action="store_true", help="also train at --learn-agents and report success")
    ap.add_argument("--learning-only", action="store_true", help="the learning table alone")
    ap.add_argument("--learn-agents", type=int, nargs="+", default=[3, 6, 12])
    ap.add_argument("--variants", nargs="+", default=["maddpg", "pwd"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--learn-episodes", type=int, default=3_000)
    ap.add_argument("--learn-pretrain", type=int, default=5_000)
    ap.add_argument("--runs", type=Path, default=Path("runs/agent_scaling"))
    ap.add_argument("--out", type=Path, help="also write the table here (Markdown)")
    args = ap.parse_args(argv)
    if min(args.agents) < 2 or args.envs < 1 or args.reps < 1 or args.apf_episodes < 1:
        ap.error("--agents must be at least 2 each, and --envs, --reps and --apf-episodes at least 1")
    device = jax.devices()[0]
    only = args.training_only or args.learning_only
    header = [
        f"Command: `python -m benchmarks.agent_scaling {shlex.join(sys.argv[1:] if argv is None else argv)}`  ",
        f"Date: {datetime.date.today()}; device: {device.device_kind} ({device.platform}), "
        f"{cpu_name()}; jax {jax.__version__}" + ("" if only else f"; {args.envs} envs, random actions "
                                                 "in [-1, 1], auto-reset on"),
    ]
    print("\n".join(header), flush=True)
    rows, lines = ([], []) if only else env_table(args)
    if args.training or args.training_only:
        lines += ["", *training_table(args)]
    if args.learning or args.learning_only:
        lines += ["", *learning_table(args)]
    if args.out:
        title = "Training against the number of agents" if only else "Env speed and APF success against the number of agents"
        args.out.write_text(f"# {title}\n\n" + "\n".join(header + lines) + "\n")
    return rows


def env_table(args) -> tuple[list[dict], list[str]]:
    """Per flock size: env speed with auto-reset, the state's bytes and the APF's success (rows, table lines)."""
    lines = [
        "",
        "| agents | rays per agent | env steps/s | agent-steps/s | vs 3 agents (agent-steps) | state bytes/env | "
        "APF success | APF length | APF flock distance | seconds |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    print("\n".join(lines), flush=True)
    rows = []
    for n in args.agents:
        t0 = time.perf_counter()
        source = generated(n)
        r = measure(source, args.envs, args.reps)
        env = mjflock.make(source)
        m = apf.evaluate_apf(env, apf.preset("standard"), jax.random.PRNGKey(n), args.apf_episodes)
        row = dict(agents=n, rays=env.num_rays, env_steps=r["auto"], agent_steps=r["auto"] * n,
                   state_bytes=state_bytes(env), apf=m, seconds=time.perf_counter() - t0)
        rows.append(row)
        base = rows[0]["agent_steps"]
        line = (f"| {n} | {env.num_rays} | {row['env_steps']:.3g} | {row['agent_steps']:.3g} | "
                f"{row['agent_steps'] / base:.2f} | {row['state_bytes']:,} | {m['success_rate']:.3f} | "
                f"{m['length']:.1f} | {m['flock_distance']:.2f} | {row['seconds']:.0f} |")
        print(line, flush=True)
        lines.append(line)
    return rows, lines


def training_table(args) -> list[str]:
    """One MADDPG run of the paper's sizes per flock size: what grows with n, and where it stops fitting."""
    from benchmarks.train_throughput import measure as train_measure
    from training.core import buffer as rb
    from training.core.learner import Learner, LearnerConfig

    lines = [f"Training, one run of the paper's sizes (MADDPG, 1 env, a minibatch of 32 per agent per iteration), "
             f"{args.train_buffer:,}-transition replay buffer:", "",
             "| agents | critic input | replay buffer | pretraining update µs | online iteration µs | compile s |",
             "| ---: | ---: | ---: | ---: | ---: | ---: |"]
    print("\n".join(lines), flush=True)
    for n in args.agents:
        env = mjflock.make(generated(n))
        cfg = LearnerConfig(learning_starts=32, buffer_size=args.train_buffer)
        learner = Learner(env, cfg)
        gib = rb.transition_bytes(learner.example) * cfg.buffer_size / 2**30
        critic_in = n * (env.obs_size + 2)
        if gib > args.max_buffer_gib:
            line = (f"| {n} | {critic_in:,} | {gib:.1f} GiB: over --max-buffer-gib {args.max_buffer_gib:g}, not run | "
                    "- | - | - |")
        else:
            r = train_measure(env, 1, ["maddpg"], 200, 500, 3, cfg)
            line = (f"| {n} | {critic_in:,} | {gib:.2f} GiB | {r['pretrain_update_us']:.0f} | {r['iteration_us']:.0f} | "
                    f"{r['compile_s']:.0f} |")
        print(line, flush=True)
        lines.append(line)
    return lines


def learning_table(args) -> list[str]:
    """Per flock size one training program (every variant and seed): trained success, time and memory."""
    from training.cli import parse, program, train
    from training.core import buffer as rb
    from training.core.runfolder import run_seconds
    from training.core.stats import summary_cell

    lines = [f"Learning: {', '.join(args.variants)}, {args.seeds} seeds each in one program per flock size (preset cpu, "
             f"{args.learn_episodes:,} episodes, {args.learn_pretrain:,} pretraining updates); success of the final "
             "evaluation, mean over seeds [95% bootstrap interval]; seconds of the program's commands (compiles and "
             "evaluations included, the demonstrations made before it not); bytes of every run's replay buffer and "
             "of the whole training state.",
             "", "| agents | critic input | " + " | ".join(f"{v} success" for v in args.variants)
             + " | seconds | replay buffers | training state |", "| ---: | ---: |" + " ---: |" * (len(args.variants) + 3)]
    print("\n".join(lines), flush=True)
    args.runs.mkdir(parents=True, exist_ok=True)
    for n in args.learn_agents:
        arena = args.runs / f"agents{n}.xml"
        if not arena.exists():
            arena.write_text(generated(n))
        run_dir = args.runs / f"agents{n}"
        flags = (["--resume"] if (run_dir / "config.json").exists() else
                 ["--preset", "cpu", "--variants", *args.variants, "--num-seeds", str(args.seeds), "--arena", str(arena),
                  "--protocol.episodes", str(args.learn_episodes), "--protocol.eval-points", str(args.learn_episodes),
                  "--protocol.pretrain-steps", str(args.learn_pretrain), "--protocol.record-episodes", "0",
                  "--protocol.demo-path", str(args.runs / f"demos-agents{n}.npz")])
        prog = program(parse(tuple(args.variants), flags + ["--run-dir", str(run_dir)]))
        if not (run_dir / "results.md").exists():
            train(prog)
        seconds = run_seconds(run_dir)  # the demonstrations made before the run are not in it
        table = json.loads((run_dir / "eval.json").read_text())["table"]
        final = {t["algo"]: t for t in table if t["point"] == "final"}
        training_bytes = tree_bytes(jax.eval_shape(prog.initial_state))
        buffers = rb.transition_bytes(prog.learner.example) * prog.cfg.learner.buffer_size * len(prog.runs)
        line = (f"| {n} | {n * (prog.env.obs_size + 2):,} | "
                + " | ".join(summary_cell(final[v]["success_rate"]) for v in args.variants)
                + f" | {seconds:.0f} | {buffers / 2**30:.2f} GiB | {training_bytes / 2**30:.2f} GiB |")
        print(line, flush=True)
        lines.append(line)
    return lines


if __name__ == "__main__":
    main()
