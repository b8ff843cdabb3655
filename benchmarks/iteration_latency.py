"""Where the latency of one ``paper``-preset iteration goes, and what cuts it, side by side in one process.

The paper's protocol is ~10-20M sequential iterations (one env step and one minibatch-32 update per
agent), so the latency of one iteration, not throughput, sets the GPU time of every study. This
script times, for one run (and optionally 10 and 60 vmapped runs):

* ``iteration``: one online iteration of ``Learner.online_chunk``, as training runs it;
* its parts, each in its own ``lax.scan``: the env step with the next episode's first state made
  beforehand (``step_autoreset_to``, what the training loop runs); with only its layout drawn
  beforehand (``step_autoreset_from``), and the same with MJX's dense mass matrix (a Cholesky and two
  triangular solves per step, what the env used before it asked for the sparse one); drawing its
  layout inside (``step_autoreset``, what the loop ran before e9e8f26); one update of every agent on
  a minibatch of a full buffer;
* the update again, kept or dropped by a traced flag as the loop makes it (``training.core.optim``);
* the iteration without updates: env step, buffer write and minibatch gather;
* ``k envs``: ``num_envs = updates_per_iteration = k``, the paper's one update per transition with
  k transitions per iteration (not the paper's protocol: the acting policy lags up to k updates);
  read its "per transition" column;
* ``sample first``: the iteration with ``LearnerConfig.sample_first`` (its minibatches drawn before its
  transitions are stored, so that the update needs nothing of the env step);
* ``--scheduling MODE`` (repeatable): the iteration (both orders), the env step and the update again,
  compiled with ``xla_gpu_command_buffer_scheduling_mode=MODE`` (XLA's default, LHS, runs a CUDA
  graph's kernels one after another; CONCURRENT orders them by the buffers they read and write only),
  with the largest difference of the actors' parameters after the same warm-up chunk;
* ``--no-dot-merger``: with ``--scheduling``, the iteration (both orders) under each mode once more with
  XLA's dot merger off (``RunConfig.gpu_dot_merger``);
* ``--baseline DIR`` (repeatable): the same iteration from an older checkout of the package (a subprocess running
  that checkout's ``benchmarks/train_throughput.py``), for a ratio measured in the same call;
* ``--xla-flags "FLAGS" ...``: the iteration again in a subprocess per value of ``XLA_FLAGS``.

    python benchmarks/iteration_latency.py --out $OUT/latency.json
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import mjflock
from training.core import buffer as rb
from training.core.learner import Learner, LearnerConfig
from training.core.xla import chunk_programs
from training.core.xla import compiler_options as scheduling
from training.variants import VARIANTS, stacked

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script or with -m
import report  # noqa: E402
import trees  # noqa: E402
from hlo import computations  # noqa: E402


def _ready(fn, divisor: int, snapshot=None):
    """A timer: ``fn`` compiled and warmed up, what one call's seconds are divided by (then x 1e6), and
    ``snapshot`` (the actors' parameters after the warm-up, for iteration timers)."""
    jax.block_until_ready(fn())
    return fn, divisor, snapshot


def best_us(timer, reps: int) -> float:
    fn, divisor, _ = timer
    return 1e6 * report.timed(fn, reps)[0] / divisor


def iteration_timer(env, cfg: LearnerConfig, runs: int, iterations: int, hlo_out: str | None = None,
                    mode: str | None = None, dot_merger: bool = True):
    """Times online iterations of ``runs`` vmapped PwD-MARL runs, every iteration making its updates.

    ``hlo_out``: also write the compiled chunk's optimised HLO there (its kernels, for counting).
    ``mode``, ``dot_merger``: ``RunConfig.gpu_scheduling`` (XLA's command-buffer scheduling mode) and
    ``RunConfig.gpu_dot_merger``.
    """
    learner = Learner(env, cfg)
    programs = chunk_programs(learner, mode, dot_merger=dot_merger)
    ts = programs.init(jax.vmap(jax.random.PRNGKey)(jnp.arange(runs)), stacked(["pwd"] * runs))
    onl = programs.online
    if hlo_out:
        hlo = onl.lower(ts, None, iterations, 10**9).compile().as_text()
        Path(hlo_out).parent.mkdir(parents=True, exist_ok=True)
        Path(hlo_out).write_text(hlo)
        comps = computations(hlo)
        ops = report.loop_body_ops(comps, cfg.buffer_size)
        chain = report.loop_body_chain(comps, cfg.buffer_size)
        parts = report.loop_body_parts(hlo, cfg.buffer_size)
        Path(hlo_out).with_suffix(".ops.json").write_text(json.dumps(
            dict(ops.most_common()) | {"longest chain": chain, "by part": dict(parts.most_common())}, indent=1))
        print(f"loop body: {sum(ops.values())} instructions, the longest chain of dependent ones {chain}: "
              f"{dict(ops.most_common(12))}; by part: {dict(parts.most_common())}", flush=True)
    ts, _ = onl(ts, None, max(iterations, cfg.learning_starts // cfg.num_envs + 1), 10**9)  # past learning_starts
    snapshot = np.concatenate([np.ravel(x) for x in jax.tree.leaves(ts.nets.actor)])
    state = {"ts": ts}

    def run():
        state["ts"], m = onl(state["ts"], None, iterations, 10**9)
        return m

    return _ready(run, iterations, snapshot)


def dense_env():
    """The default arena with MJX's dense mass matrix (what ``FlockEnv`` used before asking for the sparse one)."""
    xml = (mjflock.ASSETS / "flocking.xml").read_text()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flocking_dense.xml"
        path.write_text(xml.replace('integrator="Euler"', 'integrator="Euler" jacobian="dense"'))
        return mjflock.make(path)


def env_part_timers(env, steps: int, mode: str | None = None) -> dict:
    """µs per env step at one env inside a scan: first state or layout made beforehand vs inside the step; dense M.

    ``mode`` given: only the loop's env step, compiled with that command-buffer scheduling mode.
    """
    params = env.default_params
    key = jax.random.PRNGKey(0)
    state0 = env.reset_batch(key, 1)
    keys = jax.random.split(key, steps)
    act = jax.random.uniform(key, (steps, 1, env.num_agents, 2), minval=-1, maxval=1)
    layouts = jax.vmap(lambda k: jax.vmap(env.draw, in_axes=(0, None))(k[None], params))(keys)

    fresh = jax.vmap(jax.vmap(env.reset_from, in_axes=(0, None)), in_axes=(0, None))(layouts, params)

    def scanned(autoreset, xs):
        """A jitted scan of ``autoreset(x, state, action, params)`` over ``(xs, act)``."""
        body = lambda s, x: (autoreset(x[0], s, x[1], params)[0], None)  # noqa: E731
        return jax.jit(lambda s: jax.lax.scan(body, s, (xs, act))[0], compiler_options=scheduling(mode))

    def per_env(autoreset):
        return jax.vmap(autoreset, in_axes=(0, 0, 0, None))

    loop = scanned(per_env(env.step_autoreset_to), fresh)
    if mode is not None:
        return {f"env step (what the loop runs), scheduling {mode}": _ready(lambda: loop(state0), steps)}
    scans = {
        "env step, first state made beforehand (what the loop runs)": loop,
        "env step, layout drawn beforehand (before 2026-12-15)":
            scanned(per_env(env.step_autoreset_from), layouts),
        "env step, layout drawn beforehand, dense mass matrix (MJX's default below 60 dofs)":
            scanned(per_env(dense_env().step_autoreset_from), layouts),
        "env step, layout drawn inside (before e9e8f26)": scanned(env.step_autoreset_batch, keys),
    }
    return {what: _ready(lambda f=f: f(state0), steps) for what, f in scans.items()}


def update_timer(env, cfg: LearnerConfig, steps: int, flagged: bool = False, mode: str | None = None):
    """Times updates of every agent (sample a minibatch of a full buffer, actor and critic steps, targets).

    ``flagged``: each update kept or dropped by a traced flag, as the online loop makes them
    (``training.core.optim`` says how that once cost two copies per parameter).
    ``mode``: XLA's command-buffer scheduling mode (``RunConfig.gpu_scheduling``).
    """
    learner = Learner(env, cfg)
    ts = learner.init(jax.random.PRNGKey(0), VARIANTS["pwd"])
    k = jax.random.PRNGKey(1)
    buffer = rb.from_arrays(jax.tree.map(lambda x: jax.random.uniform(k, (cfg.buffer_size,) + x.shape).astype(x.dtype),
                                         learner.example))
    w = learner.weights(ts.switches, "online")

    @functools.partial(jax.jit, compiler_options=scheduling(mode))
    def run(nets, keep):
        def body(nets, i):
            batch = learner.gather(buffer, None, *learner.minibatch_bits(jax.random.fold_in(k, i), False), learner.form)
            return learner.update(nets, *batch, w, learner.form, keep if flagged else True)[0], None
        return jax.lax.scan(body, nets, jnp.arange(steps))[0]

    return _ready(lambda: run(ts.nets, jnp.bool_(True)), steps)


def baseline_us(directory: Path, iterations: int, reps: int) -> float:
    """The iteration latency of an older checkout (resolved by trees.checkout), from its own train_throughput.py
    (one run)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "base.json"
        trees.run(directory, ["benchmarks/train_throughput.py", "--runs", "1", "--pretrain-steps", "10",
                  "--iterations", str(iterations), "--reps", str(reps), "--out", str(out)],
                  f"timing the baseline checkout {directory}")
        return json.loads(out.read_text())["rows"][0]["iteration_us"]


def flagged_us(flags: str, iterations: int, reps: int) -> float:
    """The one-run iteration latency in a fresh process with ``XLA_FLAGS=flags``."""
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + flags).strip())
    done = subprocess.run([sys.executable, __file__, "--only-iteration", "--iterations", str(iterations),
                           "--reps", str(reps)], env=env, capture_output=True, text=True)
    if done.returncode:  # an unknown flag, say: the row says so instead of ending the benchmark
        print(done.stderr[-2000:], file=sys.stderr)
        return float("nan")
    return float(done.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=1_000, help="iterations per timed chunk")
    ap.add_argument("--reps", type=int, default=3, help="timed chunks per row (the best is kept)")
    ap.add_argument("--runs", type=int, nargs="*", default=[], help="also time this many vmapped runs (e.g. 10 60)")
    ap.add_argument("--k-envs", type=int, nargs="*", default=[4, 16])
    ap.add_argument("--baseline", type=str, action="append", default=[],
                    help="repeat: an older checkout (a folder with mjflock/ and training/), timed in a subprocess")
    ap.add_argument("--xla-flags", type=str, action="append", default=[], help="repeat: one subprocess per value")
    ap.add_argument("--scheduling", type=str, action="append", default=[],
                    help="repeat: a command-buffer scheduling mode (e.g. CONCURRENT) to time the iteration, env step "
                         "and update under, in this process")
    ap.add_argument("--no-dot-merger", action="store_true",
                    help="with --scheduling: also time the iteration (both orders) under each mode with XLA's dot "
                         "merger off (RunConfig.gpu_dot_merger)")
    ap.add_argument("--only-iteration", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--only-flags", action="store_true",
                    help="time the iteration (both orders, and under --scheduling), --baseline and --xla-flags rows "
                         "only, not its parts")
    ap.add_argument("--hlo-out", type=str, default=None,
                    help="write the 1-run chunk's compiled HLO to this file (the sample-first one beside it), its loop "
                         "body's instructions by kind and longest dependency chain beside each")
    ap.add_argument("--out", type=str, default=None)
    args = ap.parse_args()
    bases = {base: trees.checkout(base) for base in args.baseline}  # refused before anything is timed, not minutes in
    env = mjflock.make("flocking")
    paper = LearnerConfig(learning_starts=32)  # the paper preset's sizes: 1 env, 1 update per transition
    if args.only_iteration:
        print(best_us(iteration_timer(env, paper, 1, args.iterations), args.reps))
        return
    rows = []

    dev = jax.devices()[0]
    header = (f"device: {dev.platform} {dev.device_kind}; jax {jax.__version__}; {time.strftime('%Y-%m-%d')}\n"
              f"command: python benchmarks/iteration_latency.py {' '.join(sys.argv[1:])}")

    def table():
        lines = [header, "", "| what | runs | µs per iteration | µs per transition | vs the iteration row |",
                 "| --- | --- | --- | --- | --- |"]
        for r in rows:
            if "agreement" in r:
                continue
            per = r["us_per_transition"]
            lines.append(f"| {r['what']} | {r['runs']} | {r['us']:.0f} | {per:.0f} | {per / rows[0]['us']:.2f} |")
        for r in (r for r in rows if "agreement" in r):
            lines += ["", r["what"] + ":"] + [f"- {w}: {d:.3g}" for w, d in r["agreement"].items()]
        return "\n".join(lines)

    def row(what, us, transitions=1, runs=1):
        for r in rows:
            if r["what"] == what:  # a later round of the same row: keep the best
                if us < r["us"]:
                    r.update(us=us, us_per_transition=us / transitions)
                break
        else:
            rows.append({"what": what, "runs": runs, "us": us, "us_per_transition": us / transitions})
        print(f"{what}: {us:.0f} µs", flush=True)
        report.write(table(), header, rows, args.out, quiet=True)  # each row kept at once: a GPU call may be cut off

    # In-process rows are compiled first, then timed round-robin (one chunk of each per round, the best
    # kept), so that a slow spell of a shared machine falls on every row alike rather than on a few.
    first = dataclasses.replace(paper, sample_first=True)
    hlo_first = args.hlo_out and str(Path(args.hlo_out).with_suffix(".sample_first.txt"))
    timers = [("iteration (1 env, 1 update per agent)", iteration_timer(env, paper, 1, args.iterations, args.hlo_out), 1, 1),
              (SAMPLE_FIRST, iteration_timer(env, first, 1, args.iterations, hlo_first), 1, 1)]
    agreement = {}  # a scheduling mode's iteration against the default's, same config and warm-up
    merger = [True, False] if args.no_dot_merger else [True]
    for mode in args.scheduling:
        orders = [("iteration", paper, timers[0]), (SAMPLE_FIRST, first, timers[1])]
        for label, cfg, base, dm in [(*order, dm) for dm in merger for order in orders]:
            try:
                t = iteration_timer(env, cfg, 1, args.iterations, mode=mode, dot_merger=dm)
            except Exception as e:  # e.g. a mode this XLA does not know: say so, time the rest
                print(f"scheduling {mode}: {type(e).__name__}: {str(e)[:300]}", file=sys.stderr)
                break
            what = f"{label}, scheduling {mode}" + ("" if dm else f", {NO_DOT_MERGER}")
            agreement[what] = float(np.max(np.abs(t[2] - base[1][2])))
            print(f"{what}: actors after the warm-up differ from the default's by at most {agreement[what]:.3g}")
            timers.append((what, t, 1, 1))
        else:
            timers += [(what, t, 1, 1) for what, t in env_part_timers(env, args.iterations, mode).items()]
            upd = update_timer(env, paper, args.iterations, mode=mode)
            timers.append((f"update (sample included), scheduling {mode}", upd, 1, 1))
    if not args.only_flags:
        for r in args.runs:
            timers.append((f"iteration, {r} runs vmapped", iteration_timer(env, paper, r, args.iterations), 1, r))
        timers += [(what, t, 1, 1) for what, t in env_part_timers(env, args.iterations).items()]
        timers.append(("iteration, no updates (env step, buffer write, minibatch gather)",
                       iteration_timer(env, dataclasses.replace(paper, updates_per_iteration=0), 1, args.iterations), 1, 1))
        timers.append(("update of 3 actors and 3 critics (sample included)",
                       update_timer(env, paper, args.iterations), 1, 1))
        timers.append(("update, kept or dropped by a traced flag (as in the loop)",
                       update_timer(env, paper, args.iterations, flagged=True), 1, 1))
        for k in args.k_envs:
            cfg = LearnerConfig(learning_starts=32, num_envs=k, updates_per_iteration=k)
            timers.append((f"iteration, {k} envs and {k} updates per agent",
                           iteration_timer(env, cfg, 1, max(args.iterations // k, 50)), k, 1))
    for _ in range(args.reps):
        for what, timer, transitions, runs in timers:
            row(what, best_us(timer, 1), transitions, runs)
    for base, tree in bases.items():
        row(f"iteration, baseline checkout {base}", baseline_us(tree, args.iterations, args.reps))
    for flags in args.xla_flags:
        row(f"iteration, XLA_FLAGS={flags}", flagged_us(flags, args.iterations, args.reps))
    if args.baseline or args.xla_flags:  # the iteration once more, after the subprocesses: the machine's drift
        row("iteration again, after the subprocess rows", best_us(timers[0][1], args.reps))
    if agreement:
        rows.append({"what": "agreement (max |actor parameter difference| after the warm-up chunk, vs XLA's default)",
                     "agreement": agreement})
    report.write(table(), header, rows, args.out)


SAMPLE_FIRST = "iteration, minibatch sampled before the store (LearnerConfig.sample_first)"
NO_DOT_MERGER = "no dot merger (RunConfig.gpu_dot_merger)"


if __name__ == "__main__":
    main()
