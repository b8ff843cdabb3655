"""Success rate of pretraining alone on the demonstrations, against pretraining updates.

    python -m benchmarks.pretraining_quality --variants pwd svl --updates 300000 --every 30000

Runs ``Learner.pretrain_chunk`` for the variants (one seed each, vmapped in one program) and
evaluates every ``--every`` updates on the same fresh noise-free episodes. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

import mjflock
from training.core import buffer as rb
from training.core.learner import Learner, LearnerConfig
from training.demos import ensure_demos
from training.variants import VARIANTS


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=["pwd", "svl"])
    ap.add_argument("--updates", type=int, default=300_000)
    ap.add_argument("--every", type=int, default=30_000)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--demo-path", default=None)
    args = ap.parse_args()
    env = mjflock.make("flocking")
    d = ensure_demos(env, setting="standard", episodes=3000, seed=0, path=args.demo_path)
    demos = rb.from_arrays(rb.Transition(*(jnp.asarray(getattr(d, f)) for f in
                                           ("obs", "action", "reward", "next_obs", "terminated", "truncated"))))
    learner = Learner(env, LearnerConfig(tau=args.tau))
    sw = jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *[VARIANTS[v] for v in args.variants])
    ts = jax.jit(jax.vmap(learner.init))(jax.vmap(jax.random.PRNGKey)(jnp.arange(len(args.variants))), sw)
    pre = jax.jit(jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None)), static_argnums=2)
    ev = jax.jit(jax.vmap(learner.evaluate, in_axes=(0, None, None)), static_argnums=2)
    dev = jax.devices()[0]
    print(f"device {dev.platform} {dev.device_kind}; {time.strftime('%Y-%m-%d')}; demonstrations success "
          f"{d.metadata['success_rate']:.3f}\n")
    print("| updates | " + " | ".join(f"{v} success | {v} BC loss" for v in args.variants) + " | seconds |")
    print("| ---: |" + " ---: | ---: |" * len(args.variants) + " ---: |")
    t0 = time.time()
    for done in range(args.every, args.updates + 1, args.every):
        ts, met = pre(ts, demos, args.every)
        res = ev(ts, jax.random.PRNGKey(99), args.eval_episodes)
        cells = [f"{float(res['success_rate'][i]):.3f} | {float(met['loss/bc'][i]):.4f}" for i in range(len(args.variants))]
        print(f"| {done:,} | " + " | ".join(cells) + f" | {time.time() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
