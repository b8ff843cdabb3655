"""How long writing episodes to a rerun .rrd takes, and how large the file is.

    python -m benchmarks.rerun_logging [--episodes 1 10 100]

Episodes last the full 100 steps (the agents stand still, so none ends early): the worst case for
size and time. Columns: ``record_policy`` end to end on its first call (compiling the batched
rollout, simulating, writing) and on a later call (the compiled program is kept); ``write``:
``viz.record.record_rollout`` alone (building every column, sending it, writing the file and its
footer), best of ``--repeats``. Prints a markdown table.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time

import jax
import jax.numpy as jnp
import tyro

import mjflock
from viz import record


@dataclasses.dataclass(frozen=True)
class Args:
    episodes: tuple[int, ...] = (1, 10, 100)
    """Numbers of episodes to write, one row each."""
    arena: str = "flocking"
    """Arena name or MJCF path."""
    repeats: int = 3
    """Each write is timed this many times; the best is reported."""


def stand_still(obs):
    """Zero force: every episode runs to the step limit."""
    return jnp.concatenate([-jnp.ones(obs.shape[:-1] + (1,)), jnp.zeros(obs.shape[:-1] + (1,))], axis=-1)


def main(args: Args) -> None:
    env = mjflock.make(args.arena)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}; "
          f"jax {jax.__version__} on {jax.default_backend()}; arena {env.arena.name}")
    print()
    print("| episodes | steps | states logged | record_policy, first call (s) | record_policy, again (s) "
          "| write (s) | file (MB) |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        for num in args.episodes:
            path = os.path.join(tmp, f"{num}.rrd")
            calls = []
            for _ in range(2):
                t0 = time.perf_counter()
                record.record_policy(env, stand_still, jax.random.PRNGKey(0), num, path)
                calls.append(time.perf_counter() - t0)
            traj = record.rollout(env, stand_still, jax.random.PRNGKey(0), num)
            best = float("inf")
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                record.record_rollout(env, traj, path)
                best = min(best, time.perf_counter() - t0)
            size = os.path.getsize(path) / 1e6
            print(f"| {num} | {int(traj.length.sum())} | {int((traj.length + 1).sum())} | {calls[0]:.1f} | "
                  f"{calls[1]:.2f} | {best:.2f} | {size:.2f} |")


if __name__ == "__main__":
    main(tyro.cli(Args))
