"""How fast demonstration datasets are made, and how good each APF setting is.

    python -m benchmarks.demos_throughput [--episodes 3000] [--eval-episodes 5000] [--out benchmarks/demos_throughput.md]

Throughput: ``training.demos.generate_demos`` for ``--episodes`` episodes of each setting in this
fresh process, so the first (``standard``) includes compiling the batched rollout; ``save`` is writing
the ``.npz`` (to a temporary folder). A second ``standard`` run shows the time without compiling.
Quality: ``training.apf.rollout_episodes`` on ``--eval-episodes`` fresh episodes per setting (keys from
``--eval-seed``, not the datasets' seeds): success rate and the means of the episode length (time
steps), ``info["episode/flock_distance"]``, ``info["episode/force"]`` and ``info["episode/return"]``
at each episode's end, with the share of episodes ending in a collision or at the step limit.
Prints markdown; ``--out`` also writes it to a file.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
import tyro

import mjflock
from training import apf, demos


@dataclasses.dataclass(frozen=True)
class Args:
    """Time dataset generation and measure the APF settings."""

    arena: str = "flocking"
    """Arena to measure on."""
    episodes: int = 3000
    """Episodes per generated dataset (the paper's dataset size)."""
    eval_episodes: int = 5000
    """Fresh episodes per setting for the quality table."""
    eval_seed: int = 2027
    """Seed of the quality table's episodes (the settings were tuned on seeds 123 and 12345, not this one)."""
    chunk_size: int = 500
    """Episodes run in parallel at a time."""
    out: str | None = None
    """Also write the markdown here."""


def main(args: Args) -> str:
    t0 = time.perf_counter()
    env = mjflock.make(args.arena)
    t_make = time.perf_counter() - t0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for setting, note in (("standard", "first call: compile included"), ("worse", "compiled"),
                              ("standard", "compiled")):
            t0 = time.perf_counter()
            d = demos.generate_demos(env, setting, args.episodes, seed=0, chunk_size=args.chunk_size, verbose=False)
            t_gen = time.perf_counter() - t0
            t0 = time.perf_counter()
            path = demos.save_demos(d, Path(tmp) / f"{setting}.npz", overwrite=True)
            t_save = time.perf_counter() - t0
            rows.append((setting, note, d.num_episodes, d.num_transitions, d.success_rate, t_gen, t_save,
                         os.path.getsize(path) / 2**20))
    quality = []
    for setting in apf.PRESETS:
        policy_fn, policy_params = apf.apf_policy(env, apf.preset(setting))
        t0 = time.perf_counter()
        ep = apf.rollout_episodes(env, policy_fn, jax.random.PRNGKey(args.eval_seed), args.eval_episodes,
                                  policy_params=policy_params, chunk_size=args.chunk_size)
        quality.append((setting, apf.summarize(ep), float(np.mean(ep["collision"])),
                        float(np.mean(~ep["success"] & ~ep["collision"])), time.perf_counter() - t0))

    cmd = "python -m benchmarks.demos_throughput " + " ".join(sys.argv[1:])
    lines = [
        "# Demonstration datasets: generation time and APF quality", "",
        f"Command: `{cmd.strip()}`  ",
        f"Date: {datetime.date.today().isoformat()}; machine: {platform.machine()} CPU, {os.cpu_count()} cores "
        f"(shared with other jobs), jax {jax.__version__} on {jax.default_backend()}, mjflock {mjflock.__version__}; "
        f"arena `{env.arena.name}` (sha256 {env.arena.sha256[:12]}); `mjflock.make` took {t_make:.1f} s.", "",
        "## Generating datasets (`training.demos.generate_demos`, seed 0)", "",
        "| setting | run | episodes | transitions | success rate | seconds | episodes/s | save s | file MiB |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for setting, note, n_ep, n_t, rate, t_gen, t_save, mib in rows:
        lines.append(f"| {setting} | {note} | {n_ep} | {n_t} | {rate:.3f} | {t_gen:.1f} | {n_ep / t_gen:.0f} | "
                     f"{t_save:.2f} | {mib:.1f} |")
    lines += [
        "", f"## APF settings on {args.eval_episodes} fresh episodes each (seed {args.eval_seed})", "",
        "| setting | success rate | collision | step limit | time steps | flock distance | force | reward | seconds |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for setting, s, col, limit, secs in quality:
        lines.append(f"| {setting} | {s['success_rate']:.3f} | {col:.3f} | {limit:.3f} | {s['length']:.1f} | "
                     f"{s['flock_distance']:.2f} | {s['force']:.1f} | {s['return']:.2f} | {secs:.1f} |")
    lines += ["", "Paper (Qiu et al. 2022): demonstrations with success rate 0.803 (standard) and 0.724 (worse)."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return text


if __name__ == "__main__":
    main(tyro.cli(Args))
