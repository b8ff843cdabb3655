"""Success rate of pretraining alone on the demonstrations, against pretraining updates.

    python -m benchmarks.pretraining_quality --variants pwd svl --updates 300000 --every 30000

Runs ``Learner.pretrain_chunk`` for the variants (one seed each, vmapped in one program) and
evaluates every ``--every`` updates on the same fresh noise-free episodes. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import jax
import jax.numpy as jnp

import mjflock
from training.core.interact import evaluate
from training.core.learner import Learner, LearnerConfig
from training.demos import ensure_demos
from training.variants import stacked


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=["pwd", "svl"])
    ap.add_argument("--updates", type=int, default=300_000)
    ap.add_argument("--every", type=int, default=30_000)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--batch", type=int, default=32, help="pretraining minibatch per agent (the paper: 32)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per variant")
    ap.add_argument("--demo-path", default=None)
    args = ap.parse_args()
    env = mjflock.make("flocking")
    d = ensure_demos(env, setting="standard", episodes=3000, seed=0, path=args.demo_path)
    demos = d.buffer()
    learner = Learner(env, LearnerConfig(tau=args.tau, pretrain_batch_size=args.batch))
    runs = [v for v in args.variants for _ in range(args.seeds)]
    sw = stacked(runs)
    ts = jax.jit(jax.vmap(learner.init))(jax.vmap(jax.random.PRNGKey)(jnp.arange(len(runs))), sw)
    pre = jax.jit(jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None)), static_argnums=2)
    ev = jax.jit(jax.vmap(partial(evaluate, learner), in_axes=(0, None, None)), static_argnums=2)
    dev = jax.devices()[0]
    print(f"device {dev.platform} {dev.device_kind}; {time.strftime('%Y-%m-%d')}; demonstrations success "
          f"{d.metadata['success_rate']:.3f}; minibatch {args.batch}, tau {args.tau}, {args.seeds} seed(s) per "
          f"variant (their mean), {args.eval_episodes} evaluation episodes\n")
    print("| updates | " + " | ".join(f"{v} success | {v} BC loss" for v in args.variants) + " | seconds |")
    print("| ---: |" + " ---: | ---: |" * len(args.variants) + " ---: |")
    t0 = time.time()
    for done in range(args.every, args.updates + 1, args.every):
        ts, met = pre(ts, demos, args.every)
        res = ev(ts, jax.random.PRNGKey(99), args.eval_episodes)
        k = args.seeds
        success = [float(res["success_rate"][i * k:(i + 1) * k].mean()) for i in range(len(args.variants))]
        bc = [float(met["loss/bc"][i * k:(i + 1) * k].mean()) for i in range(len(args.variants))]
        cells = [f"{s:.3f} | {b:.4f}" for s, b in zip(success, bc, strict=True)]
        print(f"| {done:,} | " + " | ".join(cells) + f" | {time.time() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
