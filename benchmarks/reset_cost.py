"""What an auto-reset costs against a plain step, per arena: the gallery, and generated arenas of 3 to 64 agents.

    python -m benchmarks.reset_cost                       # 2-core CPU: 512 envs
    python -m benchmarks.reset_cost --envs 32768 --out FILE.md  # one GPU at a large batch

Per arena, over the same random actions in [-1, 1], each a ``lax.scan`` of 16 steps timed after a warm-up (median
of ``--reps``, the three interleaved), from envs whose episodes are of mixed ages (64 steps with auto-reset
first): ``env.step_batch``; ``env.step_pooled`` (first states made ahead, ``num_envs`` at a time); and
``env.step_autoreset_batch`` (the ended envs reset from their own keys at every step). "draws/s": one
``env.draw_batch`` over ``--envs`` keys. "valid draws" is ``mjflock.make``'s check: the share of single layout
draws that start without a collision (a draw that does not is drawn again); "start": the paper's i.i.d. draw or
the lattice (``FlockEnv.start_draw``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import mjflock
from mjflock import arenas

STEPS = 16


def generated(agents: int) -> str:
    """A flock of ``agents`` in an arena like the paper's (walls, 5 round and 5 square obstacles of 3-5 units): the
    start disk twice the radius of the tightest packing of the agents' start disks (the paper's 1.5 for 3), and
    the obstacles and map grown with it."""
    need = 2 * 0.2 + mjflock.Params().start_separation
    radius = max(1.5, float(2 * need / 2 * (agents / 0.9069) ** 0.5))
    area = max(12.0, 2 * radius + 6)
    return arenas.build(agents=agents, start_radius=radius, obstacle_area=area, map_size=max(36.0, 2 * area + 12))


def cpu_name() -> str:
    """The CPU's model name as the kernel reports it (Linux), with its core count and whether it has AVX-512:
    CPUs of one name differ, and a figure must say which one it came from."""
    name, flags = platform.processor() or platform.machine(), ""
    try:
        for line in open("/proc/cpuinfo"):
            key, _, value = line.partition(":")
            if key.strip() == "model name" and name in ("", platform.machine()):
                name = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = value
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores, {'AVX-512' if 'avx512f' in flags.split() else 'no AVX-512'}"


def arena_list(which: list[str]) -> list[tuple[str, str]]:
    rows = []
    for name in which:
        if name.startswith("agents"):
            rows.append((f"generated, {name[6:]} agents", generated(int(name[6:]))))
        elif name == "user":
            rows.append(("a user's arena: the paper's, obstacles over 12.6", arenas.build(obstacle_area=12.6)))
        else:
            rows.append((name, name))
    return rows


def timed(calls: list, reps: int) -> list[float]:
    """Median seconds of each ``(fn, *args)``, their runs interleaved so that a slow spell of a shared machine
    falls on all of them alike."""
    for fn, *args in calls:
        jax.block_until_ready(fn(*args))
    times = [[] for _ in calls]
    for _ in range(reps):
        for t, (fn, *args) in zip(times, calls, strict=True):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            t.append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def measure(source: str, num: int, reps: int) -> dict:
    env = mjflock.make(source)
    n = env.num_agents

    def actions(k):
        return jax.random.uniform(k, (num, n, 2), minval=-1.0, maxval=1.0)

    def scanned(step):
        @jax.jit
        def run(state, key):
            def body(s, k):
                k_act, k_reset = jax.random.split(k)
                s, out = step(s, k_reset, actions(k_act))
                return s, out.terminated | out.truncated
            return jax.lax.scan(body, state, jax.random.split(key, STEPS))
        return run

    plain = scanned(lambda s, k, a: env.step_batch(s, a))
    pooled = scanned(lambda p, k, a: env.step_pooled(p, a))
    autoreset = scanned(lambda s, k, a: env.step_autoreset_batch(k, s, a))
    pool = env.reset_pooled(jax.random.PRNGKey(0), num)
    for i in range(64 // STEPS):  # episodes of mixed ages: a steady state, not a batch that has just started
        pool, _ = pooled(pool, jax.random.PRNGKey(100 + i))
    key = jax.random.PRNGKey(1)
    keys = jax.random.split(key, num)
    t_plain, t_pooled, t_auto, t_draw = timed(
        [(plain, pool.envs, key), (pooled, pool, key), (autoreset, pool.envs, key), (env.draw_batch, keys)], reps)
    _, done = pooled(pool, key)
    return dict(agents=n, valid=env.layout_valid_rate, start=env.start_draw, step=num * STEPS / t_plain,
                pooled=num * STEPS / t_pooled, auto=num * STEPS / t_auto, draws=num / t_draw,
                ended=float(jnp.mean(done)))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--arenas", nargs="+", default=["flocking", "dense", "corridor", "wide_rays", "swarm6", "user",
                                                    "agents3", "agents8", "agents16", "agents32", "agents64"],
                    help="shipped names, 'user', or agentsN (a generated arena of N agents)")
    ap.add_argument("--out", type=Path, help="also write the table here (Markdown)")
    args = ap.parse_args(argv)
    device = jax.devices()[0]
    lines = [
        f"Command: `python -m benchmarks.reset_cost {shlex.join(sys.argv[1:] if argv is None else argv)}`  ",
        f"Date: {datetime.date.today()}; device: {device.device_kind} ({device.platform}), "
        f"{cpu_name()}; jax {jax.__version__}; {args.envs} envs, scans of {STEPS} "
        "steps, random actions in [-1, 1]",
        "",
        "| arena | agents | valid draws | start | step/s | `step_pooled`/s | ratio | `step_autoreset_batch`/s | ratio "
        "| ended per env-step | draws/s |",
        "| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    print("\n".join(lines), flush=True)
    for label, source in arena_list(args.arenas):
        r = measure(source, args.envs, args.reps)
        line = (f"| {label} | {r['agents']} | {r['valid']:.1%} | {r['start']} | {r['step']:.3g} | {r['pooled']:.3g} | "
                f"{r['pooled'] / r['step']:.2f} | {r['auto']:.3g} | {r['auto'] / r['step']:.2f} | {r['ended']:.3f} | "
                f"{r['draws']:.3g} |")
        print(line, flush=True)
        lines.append(line)
    if args.out:
        args.out.write_text("# Auto-reset against a plain step\n\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
