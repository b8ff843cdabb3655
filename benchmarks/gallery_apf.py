"""How well the APF demonstrator does on every arena of the gallery (and the default one).

    python -m benchmarks.gallery_apf [--episodes 500] [--setting standard]

Each arena gets ``--episodes`` fresh episodes (key ``--key``) of ``training.apf`` with the named
setting; prints a markdown table of the means over episodes (``training.apf.summarize``) and the
shape of each arena.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time

import jax
import tyro

import mjflock
from training import apf

GALLERY = ("flocking", "dense", "corridor", "swarm6", "wide_rays")


@dataclasses.dataclass(frozen=True)
class Args:
    arenas: tuple[str, ...] = GALLERY
    """Arena names (or MJCF paths) to evaluate."""
    episodes: int = 500
    """Fresh episodes per arena."""
    setting: str = "standard"
    """APF setting (a key of training.apf.PRESETS)."""
    key: int = 0
    """Seed of the episodes' layouts."""


def main(args: Args) -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}; "
          f"jax {jax.__version__} on {jax.default_backend()}; APF setting {args.setting}, {args.episodes} episodes each")
    print()
    print("| arena | agents | rays | obstacles | success | length | flock distance | force | return | seconds |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in args.arenas:
        t0 = time.perf_counter()
        env = mjflock.make(name)
        m = apf.evaluate_apf(env, apf.preset(args.setting), jax.random.PRNGKey(args.key), args.episodes)
        a = env.arena
        print(f"| {a.name} | {a.num_agents} | {a.num_rays} | {a.num_obstacles} | {m['success_rate']:.3f} | "
              f"{m['length']:.1f} | {m['flock_distance']:.2f} | {m['force']:.1f} | {m['return']:.3f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
