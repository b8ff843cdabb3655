"""Env steps per second against batch size, beside the MuJoCo C loop a user would otherwise write.

    python -m benchmarks.env_throughput                         # CPU: 1 .. 4,096 envs
    python -m benchmarks.env_throughput --out benchmarks/env_throughput_gpu.md   # GPU: 1 .. 131,072 envs

Each point jits a ``lax.scan`` of ``--steps`` calls of ``env.step_autoreset_batch`` with random actions
(keys split inside the scan): physics, rays, observations, rewards and the per-episode layout draw all
run. Compilation is timed apart, then the scan is timed ``--reps`` times (fewer when one run takes
longer than ``--seconds``); the best and the median are reported. The baseline, timed in the same run:
``mjflock.reference.CFlockEnv``, one env on MuJoCo C in a Python loop (``mj_step``, 21 ``mj_ray`` casts,
observations and rewards in numpy), whose episodes start from layouts drawn by the MJX env.

Each batch size is also timed with ``env.step_pooled`` (``--no-pooled`` skips it): the auto-reset that takes
first states made ahead, ``num_envs`` at a time, instead of drawing them in the step. ``--peer vmas`` times
VMAS's flocking scenario (same agents and obstacles, random actions, no resets) at the same batch sizes in
the same process, for a ratio from one run on one machine (``benchmarks/peers.py``).

``--profile-batch B`` times the parts of a step at B envs (the step without auto-reset, a reset, the
MuJoCo step alone, the rays alone) to show where the time goes. ``--out PATH`` writes PATH.md and
PATH.json. Only stdlib, numpy, jax, mujoco and mjflock are imported (torch and vmas with ``--peer``): it
runs where rerun is absent.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import statistics
import sys
import time
from importlib import metadata
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import mjflock
from benchmarks.reset_cost import cpu_name
from mjflock import sensors
from mjflock.reference import CFlockEnv

CPU_BATCHES = (1, 8, 64, 512, 1024, 4096)
ACCELERATOR_BATCHES = (1, 8, 64, 512, 1024, 4096, 32768, 131072)
LATENCY_ENVS = 1024


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--batches", type=str, default=None,
                   help=f"comma-separated env counts; default {','.join(map(str, CPU_BATCHES))} on a CPU, "
                        f"{','.join(map(str, ACCELERATOR_BATCHES))} on a GPU")
    p.add_argument("--steps", type=int, default=32, help="env steps per timed scan (default 32)")
    p.add_argument("--reps", type=int, default=5, help="timed scans per point at most (default 5)")
    p.add_argument("--seconds", type=float, default=4.0,
                   help="a point stops repeating (after 2 scans) once this much time is spent (default 4)")
    p.add_argument("--c-steps", type=int, default=2000, help="steps of the MuJoCo C loop per repetition")
    p.add_argument("--c-reps", type=int, default=3, help="repetitions of the MuJoCo C loop")
    p.add_argument("--profile-batch", type=int, default=512, help="envs for the breakdown of a step; 0 skips it")
    p.add_argument("--no-pooled", dest="pooled", action="store_false",
                   help="time only step_autoreset_batch, not step_pooled as well")
    p.add_argument("--peer", choices=("vmas",), default=None,
                   help="also time another simulator's flocking task at the same batch sizes (needs it importable)")
    p.add_argument("--arena", default="flocking", help="arena name or MJCF path (default flocking)")
    p.add_argument("--note", default="", help="a line for the header, e.g. 'busy machine'")
    p.add_argument("--out", type=Path, default=None, help="write PATH.md and PATH.json")
    args = p.parse_args(argv)
    for name in ("steps", "reps", "c_steps", "c_reps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1.")
    if args.profile_batch < 0:
        p.error("--profile-batch must be 0 (skip) or a number of envs.")
    if args.batches is not None:
        try:
            args.batches = tuple(int(b) for b in args.batches.split(","))
        except ValueError:
            p.error(f"--batches must be comma-separated integers such as 1,64,4096, not '{args.batches}'.")
        if not args.batches or min(args.batches) < 1:
            p.error("--batches needs at least one env count, each at least 1.")
    return args


def version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed as a distribution"


def block(tree):
    return jax.tree.map(lambda x: x.block_until_ready(), tree)


def compile_timed(fn, *args, split: dict | None = None):
    """(compiled fn, seconds to trace, lower and compile it); ``split``, if given, gets the two parts: ``lower_s``
    (tracing the Python and lowering it to StableHLO: JAX's share) and ``xla_s`` (XLA's optimisation and code
    generation)."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn, donate_argnums=0).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    if split is not None:
        split.update(lower_s=t1 - t0, xla_s=t2 - t1)
    return compiled, t2 - t0


def run_timed(run, reps: int, seconds: float) -> list[float]:
    """Call ``run()`` once to warm up, then up to ``reps`` timed calls (fewer once ``seconds`` are spent, after 2);
    returns their times (s). ``run`` waits for its work before it returns."""
    run()
    times = []
    spent = time.perf_counter()
    while len(times) < reps and (len(times) < 2 or time.perf_counter() - spent < seconds):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return times


def scans(compiled, carry):
    """A ``run`` for :func:`run_timed`: ``carry = compiled(carry)``, waited for (the carry is donated each call)."""
    state = [carry]

    def run():
        state[0] = block(compiled(state[0]))

    return run


def numbers(num_envs: int, steps: int, times: list[float], **extra) -> dict:
    """One batch size's numbers from the times of its runs of ``steps`` batched steps: best, median, rates."""
    best, median = min(times), statistics.median(times)
    return dict(envs=num_envs, steps=steps, reps=len(times), **extra, best_s=best, median_s=median,
                steps_per_s=num_envs * steps / best, steps_per_s_median=num_envs * steps / median,
                us_per_batched_step=best / steps * 1e6)


def timer(steps: int, reps: int, seconds: float):
    """``timer(run, num_envs, **extra)``: :func:`run_timed` of ``run`` (``steps`` batched steps a call), then
    :func:`numbers` of its times: how a peer's env is timed the same way as ours."""
    return lambda run, num_envs, **extra: numbers(num_envs, steps, run_timed(run, reps, seconds), **extra)


def repeat(body, steps: int):
    """carry -> carry: ``body`` applied ``steps`` times inside one ``lax.scan``."""
    return lambda carry: jax.lax.scan(lambda c, _: (body(c), None), carry, None, length=steps)[0]


def rollout(env, num_envs: int, steps: int, pooled: bool = False):
    """A scan of ``steps`` auto-resetting batched steps with random actions: carry -> carry. The carry's first
    part is a batch of states (``step_autoreset_batch``) or, with ``pooled``, a :class:`mjflock.env.Pool`
    (``step_pooled``)."""

    def body(carry):
        state, key, total = carry
        key, k_action, k_reset = jax.random.split(key, 3)
        action = jax.random.uniform(k_action, (num_envs, env.num_agents, 2), minval=-1.0, maxval=1.0)
        if pooled:
            state, out = env.step_pooled(state, action)
        else:
            state, out = env.step_autoreset_batch(k_reset, state, action)
        return state, key, total + out.reward.sum()

    return repeat(body, steps)


def time_rollout(env, first, num_envs: int, args, pooled: bool) -> dict:
    """Compile and time one batch size's scan; its numbers as a dict."""
    carry = (first(jax.random.PRNGKey(num_envs), num_envs), jax.random.PRNGKey(num_envs + 1), jnp.float32(0))
    split = {}
    compiled, comp_s = compile_timed(rollout(env, num_envs, args.steps, pooled), carry, split=split)
    times = run_timed(scans(compiled, carry), args.reps, args.seconds)
    return numbers(num_envs, args.steps, times, compile_s=comp_s, **split)


def profile_parts(env, reset_batch, num_envs: int, steps: int):
    """Scans of ``steps`` copies of each part of a step, as (name, fn, make_carry). Each body reads its carry,
    so XLA cannot hoist the work out of the loop. The MuJoCo-only part uses the env's MJX model and data."""
    n, a = env.num_agents, env.arena
    first = lambda: reset_batch(jax.random.PRNGKey(1), num_envs)  # noqa: E731

    def actions(k):
        return jax.random.uniform(k, (num_envs, n, 2), minval=-1.0, maxval=1.0)

    def step_only(c):
        s, k, total = c
        k, k_a = jax.random.split(k)
        s, out = env.step_batch(s, actions(k_a))
        return s, k, total + out.reward.sum()

    def reset_only(c):
        k, total = c
        k, k_r = jax.random.split(k)
        return k, total + env.reset_batch(k_r, num_envs).obs.sum()

    from mujoco import mjx  # after mjflock, which imports it without MJX's warp lines

    model, data0 = env._mjx_model, env._data0

    def mjx_step(qpos, qvel, ctrl):
        d = mjx.step(model, data0.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
        return d.qpos, d.qvel

    def mjx_only(c):
        # Only qpos and qvel are carried, as in env.step: XLA drops the parts of mjx.step nothing reads.
        qpos, qvel, k = c
        k, k_c = jax.random.split(k)
        ctrl = jax.random.uniform(k_c, (num_envs, model.nu), minval=-1.0, maxval=1.0)
        return *jax.vmap(mjx_step)(qpos, qvel, ctrl), k

    angle, offset = jnp.asarray(a.ray_angle, jnp.float32), jnp.asarray(a.ray_offset, jnp.float32)
    cast = jax.vmap(lambda p, h, s: sensors.rangefinders(p, h, s, angle, offset, a.ray_range))

    def rays_only(c):
        pos, heading, scene, total = c
        return pos, heading + 0.01, scene, total + cast(pos, heading, scene).sum()

    def rays_carry():
        s = first()
        return jax.vmap(env.positions)(s), s.heading, jax.vmap(env.scene)(s.layout), jnp.float32(0)

    fresh = lambda: (first(), jax.random.PRNGKey(2), jnp.float32(0))  # noqa: E731
    return [
        ("step + auto-reset (the table's)", rollout(env, num_envs, steps), fresh),
        ("step, no auto-reset", repeat(step_only, steps), fresh),
        ("reset alone (layout draw, first rays)", repeat(reset_only, steps),
         lambda: (jax.random.PRNGKey(3), jnp.float32(0))),
        ("mjx.step alone", repeat(mjx_only, steps),
         lambda: (lambda s: (s.qpos, s.qvel, jax.random.PRNGKey(4)))(first())),
        (f"rays alone ({n} x {a.num_rays} rays)", repeat(rays_only, steps), rays_carry),
    ]


def c_loop(env, reset_batch, steps: int, reps: int, seed: int = 0):
    """Env steps per second of CFlockEnv, one env in a Python loop, for each repetition."""
    pool_size = 64
    pool = jax.tree.map(np.asarray, reset_batch(jax.random.PRNGKey(seed), pool_size))
    starts = [jax.tree.map(lambda x, i=i: x[i], pool) for i in range(pool_size)]
    ref = CFlockEnv(env.arena, env.default_params)
    rng = np.random.default_rng(seed)
    rates, episodes = [], 0
    for _ in range(reps):
        t0 = time.perf_counter()
        ref.reset_from(starts[episodes % pool_size])
        for _ in range(steps):
            _, _, terminated, truncated, _ = ref.step(rng.uniform(-1.0, 1.0, (env.num_agents, 2)))
            if terminated or truncated:
                episodes += 1
                ref.reset_from(starts[episodes % pool_size])
        rates.append(steps / (time.perf_counter() - t0))
    return rates, episodes


def latency(env, reset_batch, num_envs: int, calls: int = 30):
    """Seconds per call of a jitted ``step_autoreset_batch`` dispatched from Python (not inside a scan)."""
    key = jax.random.PRNGKey(2)
    state = reset_batch(key, num_envs)
    step = jax.jit(env.step_autoreset_batch, donate_argnums=1)
    action = jax.random.uniform(key, (num_envs, env.num_agents, 2), minval=-1.0, maxval=1.0)
    keys = jax.random.split(key, calls + 1)
    state = block(step(keys[0], state, action)[0])
    times = []
    for k in keys[1:]:
        t0 = time.perf_counter()
        state, out = step(k, state, action)
        block(out.reward)
        times.append(time.perf_counter() - t0)
    return times


def main(argv=None) -> dict:
    args = parse_args(argv)
    device = jax.devices()[0]
    batches = args.batches or (CPU_BATCHES if device.platform == "cpu" else ACCELERATOR_BATCHES)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    load_before = os.getloadavg()[0]

    t0 = time.perf_counter()
    env = mjflock.make(args.arena)
    make_s = time.perf_counter() - t0
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    jax.jit(env.reset).lower(key).compile()
    jax.jit(env.step).lower(jax.eval_shape(env.reset, key), jnp.zeros((env.num_agents, 2))).compile()
    compile_s = time.perf_counter() - t0
    log(f"make {make_s:.1f} s, compile reset + step {compile_s:.1f} s")

    reset_batch = jax.jit(env.reset_batch, static_argnums=1)
    c_rates, c_episodes = c_loop(env, reset_batch, args.c_steps, args.c_reps)
    c_best, c_median = max(c_rates), statistics.median(c_rates)
    log(f"MuJoCo C loop: {c_best:,.0f} env steps/s (best of {args.c_reps})")

    reset_pooled = jax.jit(env.reset_pooled, static_argnums=1)
    points = []
    for num_envs in batches:
        point = time_rollout(env, reset_batch, num_envs, args, pooled=False)
        point["ratio_c"] = point["steps_per_s"] / c_best
        if args.pooled:
            point["pooled"] = time_rollout(env, reset_pooled, num_envs, args, pooled=True)
        points.append(point)
        log(f"{num_envs:>7} envs: {point['steps_per_s']:,.0f} env steps/s, compile {point['compile_s']:.1f} s"
            + (f"; step_pooled {point['pooled']['steps_per_s']:,.0f}" if args.pooled else ""))

    peer = None
    if args.peer:
        from benchmarks import peers  # torch and vmas only when asked for

        peer = peers.run(args.peer, batches, env.num_agents, env.arena.num_obstacles,
                         timer(args.steps, args.reps, args.seconds), args.steps, log)

    lat = latency(env, reset_batch, LATENCY_ENVS)
    log(f"latency at {LATENCY_ENVS} envs: {statistics.median(lat) * 1e6:,.0f} us")

    profile = []
    if args.profile_batch:
        measured = {p["envs"]: p for p in points}
        for i, (name, fn, make_carry) in enumerate(profile_parts(env, reset_batch, args.profile_batch, args.steps)):
            if i == 0 and args.profile_batch in measured:
                p = measured[args.profile_batch]
                profile.append(dict(part=name, us_per_batched_step=p["us_per_batched_step"], compile_s=p["compile_s"],
                                    **{k: p[k] for k in ("lower_s", "xla_s") if k in p}))
                continue
            split = {}
            compiled, comp_s = compile_timed(fn, make_carry(), split=split)
            best = min(run_timed(scans(compiled, make_carry()), args.reps, args.seconds))
            profile.append(dict(part=name, us_per_batched_step=best / args.steps * 1e6, compile_s=comp_s, **split))
            log(f"profile {name}: {profile[-1]['us_per_batched_step']:,.0f} us")

    result = dict(
        command="python -m benchmarks.env_throughput " + shlex.join(sys.argv[1:] if argv is None else argv),
        date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        device=device.device_kind, platform=device.platform, cpu_cores=os.cpu_count(), machine=platform.machine(),
        cpu=cpu_name(),
        load_average=(load_before, os.getloadavg()[0]), note=args.note,
        versions={d: version(d) for d in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "mjflock")} | dict(
            python=platform.python_version()),
        arena=dict(name=env.arena.name, agents=env.num_agents, rays=env.num_rays, obstacles=env.arena.num_obstacles),
        make_s=make_s, compile_reset_step_s=compile_s,
        c_loop=dict(steps=args.c_steps, reps=args.c_reps, steps_per_s=c_best, steps_per_s_median=c_median,
                    episodes=c_episodes),
        points=points,
        latency=dict(envs=LATENCY_ENVS, calls=len(lat), median_us=statistics.median(lat) * 1e6,
                     best_us=min(lat) * 1e6),
        profile=dict(envs=args.profile_batch, parts=profile),
        peer=peer,
    )
    text = markdown(result)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".md").write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def markdown(r: dict) -> str:
    v, a, c = r["versions"], r["arena"], r["c_loop"]
    lines = [
        f"# Env throughput: {a['name']} on {r['device']}",
        "",
        f"- device: {r['device']} ({r['platform']}); host {r['machine']} with {r['cpu_cores']} CPU cores"
        + (f" ({r['cpu']})" if r.get("cpu") else "") + ", "
        f"load average {r['load_average'][0]:.1f} before and {r['load_average'][1]:.1f} after"
        + (f"; {r['note']}" if r["note"] else ""),
        f"- jax {v['jax']} (jaxlib {v['jaxlib']}), mujoco {v['mujoco']}, mujoco-mjx {v['mujoco-mjx']}, "
        f"mjflock {v['mjflock']}, Python {v['python']}",
        f"- date: {r['date']}",
        f"- command: `{r['command']}`",
        f"- arena: {a['agents']} agents, {a['rays']} rays each, {a['obstacles']} obstacles; every step casts the "
        "rays and computes observations, rewards and a fresh layout for auto-reset",
        f"- `mjflock.make`: {r['make_s']:.1f} s; JIT compile of reset + step (one env): {r['compile_reset_step_s']:.1f} s",
        "",
    ]
    pooled = all("pooled" in p for p in r["points"])
    head = "| envs | env steps/s (best) | env steps/s (median) | µs per batched step | vs C loop | compile (s) |"
    rule = "| ---: | ---: | ---: | ---: | ---: | ---: |"
    if pooled:
        head += " `step_pooled` env steps/s (best) | µs per batched step | compile (s) |"
        rule += " ---: | ---: | ---: |"
    lines += [head, rule, f"| 1, MuJoCo C loop | {c['steps_per_s']:,.0f} | {c['steps_per_s_median']:,.0f} | "
              f"{1e6 / c['steps_per_s']:,.0f} | 1.0 | - |" + (" - | - | - |" if pooled else "")]
    for p in r["points"]:
        line = (f"| {p['envs']:,} | {p['steps_per_s']:,.0f} | {p['steps_per_s_median']:,.0f} | "
                f"{p['us_per_batched_step']:,.0f} | {p['ratio_c']:,.1f} | {compile_cell(p)} |")
        if pooled:
            q = p["pooled"]
            line += f" {q['steps_per_s']:,.0f} | {q['us_per_batched_step']:,.0f} | {compile_cell(q)} |"
        lines.append(line)
    p0 = r["points"][0]
    lines += [
        "",
        f"MJX rows: a `lax.scan` of {p0['steps']} `step_autoreset_batch` calls with random actions, timed up to "
        f"{max(p['reps'] for p in r['points'])} times after one warm-up run; µs per batched step is the best run / "
        f"{p0['steps']}"
        + (". `step_pooled` rows: the same scan of `step_pooled`, whose ended envs take first states made ahead, "
           "`num_envs` at a time (`mjflock.env.Pool`)" if pooled else "")
        + (". Compile: seconds in all (JAX's tracing and lowering + XLA's compile)"
           if any("lower_s" in p for p in r["points"]) else "")
        + f". C loop: `mjflock.reference.CFlockEnv`, {c['steps']:,} steps x {c['reps']} (random "
        f"actions, {c['episodes']} episodes started from layouts drawn by the MJX env).",
        "",
        f"Latency of one `jax.jit(env.step_autoreset_batch)` call from Python at {r['latency']['envs']:,} envs "
        f"(dispatch included): median {r['latency']['median_us']:,.0f} µs, best {r['latency']['best_us']:,.0f} µs "
        f"over {r['latency']['calls']} calls.",
    ]
    if r.get("peer"):
        lines += ["", *peer_markdown(r)]
    prof = r["profile"]
    if prof["parts"]:
        split = all("lower_s" in part for part in prof["parts"])
        lines += ["", f"Where a step's time goes at {prof['envs']:,} envs (each part alone, scanned the same way)"
                  + (", and its compile (JAX's tracing and lowering + XLA's compile)" if split else "") + ":", "",
                  "| part | µs per batched step | share of the full step |" + (" compile (s) |" if split else ""),
                  "| --- | ---: | ---: |" + (" ---: |" if split else "")]
        full = prof["parts"][0]["us_per_batched_step"]
        for part in prof["parts"]:
            lines.append(f"| {part['part']} | {part['us_per_batched_step']:,.0f} | "
                         f"{part['us_per_batched_step'] / full:.0%} |" + (f" {compile_cell(part)} |" if split else ""))
    return "\n".join(lines) + "\n"


def compile_cell(p: dict) -> str:
    """A point's compile seconds, with JAX's and XLA's shares where they were measured: ``15.2 (3.1 + 12.1)``."""
    if "lower_s" in p:
        return f"{p['compile_s']:.1f} ({p['lower_s']:.1f} + {p['xla_s']:.1f})"
    return f"{p['compile_s']:.1f}"


def best_rate(points, pooled: bool) -> float:
    return max((p["pooled"] if pooled else p)["steps_per_s"] for p in points)


def peer_markdown(r: dict) -> list[str]:
    """The peer's rows beside mjflock's at the same batch sizes, and the best-against-best ratio."""
    peer, ours = r["peer"], {p["envs"]: p for p in r["points"]}
    pooled = all("pooled" in p for p in r["points"])
    v = peer["versions"]
    lines = [f"Beside VMAS {v['vmas']} (torch {v['torch']}, on {peer['torch_device']}), its `{peer['scenario']}` "
             f"scenario with {peer['agents']} agents and {peer['obstacles']} obstacles, random actions, no resets "
             "(VMAS has no batched auto-reset), the same process and machine:", "",
             "| envs | VMAS env steps/s (best) | µs per batched step | mjflock `step_autoreset_batch` / VMAS |"
             + (" mjflock `step_pooled` / VMAS |" if pooled else ""),
             "| ---: | ---: | ---: | ---: |" + (" ---: |" if pooled else "")]
    for q in peer["points"]:
        p = ours[q["envs"]]
        line = (f"| {q['envs']:,} | {q['steps_per_s']:,.0f} | {q['us_per_batched_step']:,.0f} | "
                f"{p['steps_per_s'] / q['steps_per_s']:,.1f}x |")
        if pooled:
            line += f" {p['pooled']['steps_per_s'] / q['steps_per_s']:,.1f}x |"
        lines.append(line)
    theirs = max(q["steps_per_s"] for q in peer["points"])
    best = max(best_rate(r["points"], False), best_rate(r["points"], True) if pooled else 0.0)
    lines += ["", f"Best against best (each at its own best batch size above): mjflock {best:,.0f} env steps/s with "
              f"auto-reset, VMAS {theirs:,.0f} without: **{best / theirs:,.1f}x**."]
    return lines


if __name__ == "__main__":
    main()
