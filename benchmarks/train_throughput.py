"""Training throughput: updates/s, env steps/s and the latency of one iteration, for R runs in one program.

An *iteration* of the ``paper`` preset is one env step per run (num_envs = 1) and one minibatch-32
update per agent. The paper's protocol is ~10-20M sequential iterations, so the iteration latency
sets the GPU time of any study; runs batched with ``vmap`` share it.

    python benchmarks/train_throughput.py                      # CPU: 1 and 10 runs
    python benchmarks/train_throughput.py --runs 1 10 60 --out $OUT/train.json   # GPU

Prints a markdown table; ``--out`` also writes JSON and the table next to it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco

import mjflock
from training.core import buffer as rb
from training.core.learner import Learner, LearnerConfig
from training.core.xla import chunk_programs
from training.variants import VARIANTS, stacked

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script or with -m
import report  # noqa: E402
from hlo import copies_with_dim  # noqa: E402


def buffer_bytes(learner: Learner) -> int:
    """Replay buffer bytes per run."""
    return rb.transition_bytes(learner.example) * learner.cfg.buffer_size

def measure(env, runs: int, variants: list[str], pretrain_steps: int, iterations: int, reps: int, cfg: LearnerConfig,
            scheduling: str | None = None, dot_merger: bool = True):
    learner = Learner(env, cfg)
    names = [variants[i % len(variants)] for i in range(runs)]
    switches = stacked(names)
    any_demo = any(VARIANTS[v].online_demo > 0 for v in names)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(runs))
    programs = chunk_programs(learner, scheduling, dot_merger=dot_merger)
    ts = programs.init(keys, switches)
    # Random "demonstrations" of the right shape: throughput does not depend on their values.
    k = jax.random.PRNGKey(1)
    demos = rb.from_arrays(jax.tree.map(
        lambda x: jax.random.uniform(k, (20_000,) + x.shape).astype(x.dtype), learner.example))
    pre, onl = programs.pretrain, programs.online
    online_demos = demos if any_demo else None
    # Compiled once, ahead of time: the timed calls run these executables ("compile s" is this step).
    t0 = time.perf_counter()
    pre = pre.lower(ts, demos, pretrain_steps).compile()
    onl = onl.lower(ts, online_demos, iterations, 10**9).compile()
    compile_s = time.perf_counter() - t0
    # A regression check of the compiled program: XLA must write the replay buffer in place, not copy
    # it every iteration (learner.online_chunk says how that was once the case).
    buffer_copies = len(copies_with_dim(onl.as_text(), cfg.buffer_size))
    # Fill the buffer past learning_starts so that every timed iteration makes its updates.
    ts, _ = pre(ts, demos)
    for _ in range(2):
        ts, _ = onl(ts, online_demos, 10**9)
    jax.block_until_ready(ts)
    state = {"ts": ts}

    def run_pre():
        state["ts"], m = pre(state["ts"], demos)
        return m

    def run_onl():
        state["ts"], m = onl(state["ts"], online_demos, 10**9)
        return m

    pre_best, pre_med = report.timed(run_pre, reps)
    on_best, on_med = report.timed(run_onl, reps)
    return {
        "runs": runs, "variants": sorted(set(names)), "compile_s": compile_s, "buffer_copies": buffer_copies,
        "pretrain_update_us": 1e6 * pre_best / pretrain_steps, "pretrain_update_us_median": 1e6 * pre_med / pretrain_steps,
        "updates_per_s": runs * pretrain_steps / pre_best,
        "iteration_us": 1e6 * on_best / iterations, "iteration_us_median": 1e6 * on_med / iterations,
        "env_steps_per_s": runs * cfg.num_envs * iterations / on_best,
        "online_updates_per_s": runs * cfg.updates_per_iteration * iterations / on_best,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--variants", nargs="+", default=["pwd"], help="cycled over the runs")
    ap.add_argument("--pretrain-steps", type=int, default=2_000)
    ap.add_argument("--iterations", type=int, default=2_000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--buffer-size", type=int, default=300_000, help="replay capacity per run (the paper: 300,000)")
    ap.add_argument("--sample-first", action="store_true", help="LearnerConfig.sample_first (minibatches before the store)")
    ap.add_argument("--gpu-scheduling", type=str, default=None, choices=["LHS", "CONCURRENT", "SERIALIZE"],
                    help="RunConfig.gpu_scheduling (default: XLA's own)")
    ap.add_argument("--no-dot-merger", action="store_true", help="RunConfig.gpu_dot_merger off")
    ap.add_argument("--out", type=str, default=None)
    args = ap.parse_args()
    env = mjflock.make("flocking")
    # The paper preset's sizes: 1 env, 1 update per transition.
    cfg = LearnerConfig(learning_starts=32, buffer_size=args.buffer_size, sample_first=args.sample_first)
    rows = []
    for r in args.runs:  # each row printed as it is measured, so that a command cut off keeps the ones done
        rows.append(measure(env, r, args.variants, args.pretrain_steps, args.iterations, args.reps, cfg,
                            args.gpu_scheduling, not args.no_dot_merger))
        print(f"{r} runs: pretrain update {rows[-1]['pretrain_update_us']:.0f} µs, online iteration "
              f"{rows[-1]['iteration_us']:.0f} µs, compile {rows[-1]['compile_s']:.0f} s", flush=True)
    dev = jax.devices()[0]
    header = (f"device: {dev.platform} {dev.device_kind}; jax {jax.__version__}, mujoco {mujoco.__version__}; "
              f"{time.strftime('%Y-%m-%d')}; replay buffer {buffer_bytes(Learner(env, cfg)) / 2**20:.1f} MiB "
              f"per run ({args.buffer_size:,} transitions)\n"
              f"command: python benchmarks/train_throughput.py --runs {' '.join(map(str, args.runs))} "
              f"--variants {' '.join(args.variants)} --pretrain-steps {args.pretrain_steps} --iterations {args.iterations} "
              f"--buffer-size {args.buffer_size}"
              + (" --sample-first" if args.sample_first else "")
              + (f" --gpu-scheduling {args.gpu_scheduling}" if args.gpu_scheduling else "")
              + (" --no-dot-merger" if args.no_dot_merger else ""))
    lines = [header, "", "| runs | variants | pretrain update µs | updates/s (all runs) | online iteration µs | "
             "env steps/s (all runs) | compile s | buffer copies in the compiled chunk |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['runs']} | {' '.join(r['variants'])} | {r['pretrain_update_us']:.0f} "
                     f"| {r['updates_per_s']:.3g} | {r['iteration_us']:.0f} | {r['env_steps_per_s']:.3g} "
                     f"| {r['compile_s']:.0f} | {r['buffer_copies']} |")
    lines += ["", "Projection of the paper preset (300,000 pretraining updates + 200,000 episodes x L steps, one "
              "iteration per step), from the measured latencies above:", "",
              "| runs | L = 47 (trained policies, paper) | L = 100 (every episode to the limit) |", "| --- | --- | --- |"]
    for r in rows:
        t = [(300_000 * r["pretrain_update_us"] + 200_000 * steps * r["iteration_us"]) / 60e6 for steps in (47, 100)]
        lines.append(f"| {r['runs']} | {t[0]:.0f} min | {t[1]:.0f} min |")
    report.write("\n".join(lines), header, rows, args.out)


if __name__ == "__main__":
    main()
