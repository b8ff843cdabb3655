"""The training loop of one program: pretraining, the online phase and the evaluations, with checkpoints.

A program trains variants x forms x seeds in ONE vmapped program, so a whole comparison costs about as much GPU time
as a single run (the latency of an iteration, not the number of runs, sets it). The loop gets the methods' switches
as a table (``training.variants.VARIANTS``) and a maker of demonstrations (``training.demos``) from the command line
that starts it, and names no method itself; what happens after a run (the ``.rrd``, the curves, TensorBoard) is the
command line's too. The run folder is ``training.core.runfolder``'s.
"""

from __future__ import annotations

import dataclasses
import signal
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Protocol as Protocol_

import jax
import jax.numpy as jnp
import numpy as np
import tqdm

import mjflock
from training.core import buffer as rb
from training.core import checkpoint, processes, runfolder
from training.core.config import Protocol, RunConfig, env_changes, env_option, program_runs, stacked_forms, to_jsonable
from training.core.learner import Learner, Switches
from training.core.runfolder import EVAL_METRICS
from training.core.stopping import Deadline, Signals
from training.core.xla import ahead, chunk_programs

DemoMaker = Callable[[mjflock.FlockEnv, Protocol], rb.BufferState]
"""What makes a program's demonstration buffer from its env and protocol (``training.demos``)."""


class LiveLog(Protocol_):
    """Where a run's rows go besides metrics.jsonl as it appends them (``training.live``: TensorBoard)."""

    def write(self, rows: list[dict]) -> None: ...

    def close(self) -> None: ...


def episode_charts(met: dict) -> dict:
    """An online chunk's episode statistics per run: the means over the episodes it ended.

    A run that ended no episode in the chunk has none: NaN, written as null in metrics.jsonl, not 0.
    """
    count = np.asarray(met["episodes_done"], dtype=np.float64)
    done = np.where(count > 0, count, np.nan)
    return {"charts/success_rate": np.asarray(met["success"]) / done,
            "charts/episode_return": np.asarray(met["return"]) / done,
            "charts/episode_length": np.asarray(met["length"]) / done}


def progress_note(charts: dict, mask) -> str | None:
    """The online bar's note: the last chunk's success rate and return (:func:`episode_charts`), the mean over the
    runs of ``mask`` that ended an episode in it; None where none did."""
    success, ret = (np.asarray(charts[k])[np.asarray(mask)] for k in ("charts/success_rate", "charts/episode_return"))
    ended = np.isfinite(success)
    if not ended.any():
        return None
    return f"success {success[ended].mean():.2f}, return {ret[ended].mean():.2f}"


def task_env(config: RunConfig) -> mjflock.FlockEnv:
    """The env of ``config``: its arena with its task's numbers (``--env.*``); a refusal of the two together
    (motors too weak for ``--env.accel-max``, starts that ``--env.start-*`` leaves no room for) names the options."""
    try:
        return mjflock.make(config.arena, config.env)
    except mjflock.ArenaError as e:
        changes = env_changes(config.env)
        if not changes:
            raise
        given = ", ".join(f"{env_option(k)} {v}" for k, v in changes.items())
        raise mjflock.ArenaError(f"{e} (with {given}: the arena refuses these task numbers)") from None


class Program:
    """Train ``config``'s runs (variants x sweep entries x seeds) in one vmapped program.

    ``variants``: every method's switches by name; ``demos``: makes the demonstrations where a run needs them;
    ``command``: the command line that continues a stopped run (``python -m training.compare`` if not given);
    ``live_log``: makes, from the run folder, where ``--tensorboard`` sends each chunk's rows as the run goes on.
    """

    def __init__(self, config: RunConfig, variants: Mapping[str, Switches], demos: DemoMaker | None = None,
                 command: str = "python -m training.compare", live_log: Callable[[Path], LiveLog] | None = None):
        self.cfg = config = config.validate(variants)
        if config.distributed:  # before anything computes: JAX's backends start with the processes
            processes.initialize(config.coordinator_address, config.num_processes, config.process_id)
        if config.tensorboard and live_log is None:
            raise ValueError("--tensorboard: give the program where to write (training.live.LiveTensorBoard).")
        self.variants, self.make_demos, self.command, self.live_log = variants, demos, command, live_log
        self.env = task_env(config)
        self.learner = Learner(self.env, config.learner, traced_form=bool(config.sweep), probe=config.probe)
        self.runs = program_runs(config)
        sw = [variants[r.variant] for r in self.runs]
        self.switches = jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *sw)
        self.forms = stacked_forms(self.runs)
        self.any_pretrain = any(s.pretrain > 0 for s in sw) and config.protocol.pretrain_steps > 0
        self.any_online_demo = any(s.online_demo > 0 for s in sw)
        self.needs_demos = self.any_pretrain or self.any_online_demo
        if self.needs_demos and demos is None:
            raise ValueError("these runs learn from demonstrations: give the program a maker of them (training.demos).")
        self.sharding = self._run_sharding() if config.shard else None
        self.programs = chunk_programs(self.learner, config.xla.scheduling, self.sharding, config.xla.dot_merger)
        self.run_dir: Path | None = None

    def initial_state(self):
        """Every run's state before training: its networks and first episodes from its seed's key, its variant's
        switches and its form. What a new run starts from, and the template ``--resume`` reads a checkpoint into."""
        keys = jax.vmap(jax.random.PRNGKey)(jnp.array([r.seed for r in self.runs]))
        return self.programs.init(keys, self.switches, self.forms)

    def eval_key(self) -> jax.Array:
        """The key of every evaluation: every run, at every point, plays the same episodes (the first of
        ``split(eval_key, eval_episodes)`` are what ``episodes.rrd`` shows).

        fold_in 0: the key the first evaluation always had, so a run's numbers after pretraining are those of
        earlier versions; later points used to fold in how many rows came before, which gave runs of one program
        other episodes at the same point.
        """
        return jax.random.fold_in(jax.random.PRNGKey(self.cfg.protocol.eval_seed), 0)

    def _stopped(self, signum: int | None, episodes: bool = False) -> dict:
        """What a run stopped early returns, after saying how to continue it.

        ``signum``: the signal that stopped it (SIGINT, SIGTERM), or None for ``stop_after_seconds``, or for
        ``stop_after_episodes`` where ``episodes``.
        """
        if signum is not None:
            why = f"stopped by {signal.Signals(signum).name}"
        elif episodes:
            why = f"stopped after --stop-after-episodes {self.cfg.stop_after_episodes} (every run has trained as many)"
        else:
            limit = self.cfg.stop_after_seconds
            why = f"stopped at --stop-after-seconds {limit:g} (the next chunk would have ended past it)"
        if processes.writes():
            print(f"{why}, checkpoint saved; continue with: {self.command} --run-dir {self.run_dir} --resume",
                  file=sys.stderr, flush=True)
        return {"stopped": True, "run_dir": str(self.run_dir), "signal": signum}

    def _run_sharding(self):
        """Shard every TrainState leaf along its leading (run) axis over all devices."""
        from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

        devices = jax.devices()
        if len(self.runs) % len(devices):
            raise ValueError(
                f"--shard: {len(self.runs)} runs do not divide evenly over {len(devices)} devices; choose "
                "num_seeds so that variants x seeds is a multiple of the device count."
            )
        # Auto axes: the compiler partitions the vmapped run axis (each run is independent).
        mesh = Mesh(np.array(devices), ("runs",), axis_types=(AxisType.Auto,))
        return NamedSharding(mesh, PartitionSpec("runs"))

    def with_changes(self, **changes) -> Program:
        """The same compiled program with other run-folder settings (run_dir, resume, stop_after_seconds, ...)."""
        import copy

        other = copy.copy(self)
        other.cfg = dataclasses.replace(self.cfg, **changes).validate(self.variants)
        return other

    def _record(self) -> dict:
        """config.json: the resolved configuration, and what it ran on."""
        arena_file = Path(self.env.arena.path)
        return to_jsonable(self.cfg) | {"algo": "+".join(self.cfg.variants), "arena_sha256": self.env.arena.sha256,
                                        "arena_path": str(arena_file.resolve()) if arena_file.is_file() else None,
                                        "mjflock": mjflock.__version__, "jax": jax.__version__,
                                        "device": jax.devices()[0].device_kind}

    def _rows(self, kind: str, ts, values: dict, extra: dict | None = None, mask=None) -> list[dict]:
        """One metrics row per run, or per run where ``mask`` holds (NaN values become null: JSON has no NaN)."""
        rows = []
        host = processes.host({"episodes": ts.episodes, "env_steps": ts.env_steps, "updates": ts.nets.updates,
                               "pretrain_steps": ts.pretrain_steps, "values": values})
        vals = host.pop("values")
        for r, run in enumerate(self.runs):
            if mask is not None and not mask[r]:
                continue
            row = {"kind": kind, "algo": run.label, "seed": run.seed} | {k: int(v[r]) for k, v in host.items()}
            row |= {k: runfolder.number(np.asarray(v)[r]) for k, v in vals.items()}
            rows.append(row | (extra or {}))
        return rows

    # ------------------------------------------------------------------ main loop
    def run(self) -> dict:
        """Train to the protocol's end (or to a stop), evaluating at its points; returns the results table's numbers
        (``runfolder.summarize``) with the final ``"state"``, or ``{"stopped": True, ...}``."""
        cfg, p = self.cfg, self.cfg.protocol
        t_start = time.time()
        writer = processes.writes()  # the others compute beside it and write nothing
        run_dir = cfg.run_dir and Path(cfg.run_dir) or runfolder.default_run_dir(cfg.variants, cfg.preset)
        self.run_dir = run_dir = runfolder.check_folder(run_dir, cfg.resume)  # every process, before one writes
        if cfg.resume:
            runfolder.check_arena(run_dir, self.env)
            if writer:
                runfolder.check_writable(run_dir / "checkpoints")
        make_demos = lambda: self.make_demos(self.env, p) if self.needs_demos else None  # noqa: E731
        demos = make_demos() if writer else None  # a run refused here leaves no folder
        processes.barrier("run folder checked, demonstrations made")
        if not writer:
            demos = make_demos()  # the file the writer made
        if writer and not cfg.resume:
            runfolder.make_folder(run_dir, self._record())
        metrics = run_dir / runfolder.METRICS
        ckpt_path = run_dir / "checkpoints" / "state.npz"
        ts = self.initial_state()
        host = {"phase": "pretrain", "done_points": [], "metrics_lines": 0, "evals": []}
        if cfg.resume and not ckpt_path.exists():
            # Stopped before its first checkpoint: nothing to continue from, and nothing lost by starting over
            # (the rows it wrote are the ones it writes again).
            if writer:
                print(f"--resume: {run_dir} has no checkpoint yet; starting the run from its beginning with its "
                      "config.json", file=sys.stderr)
                metrics.write_text("")
        elif cfg.resume:
            ts, host = checkpoint.load(ckpt_path, ts)
            if self.sharding is not None:  # from host arrays: each process places its own runs
                ts = jax.device_put(jax.tree.map(np.asarray, ts), self.sharding)
            if writer:
                metrics.write_text("".join(metrics.read_text().splitlines(True)[: host["metrics_lines"]]))
                print(f"resumed {run_dir} at phase {host['phase']}", file=sys.stderr)
        elif writer:
            metrics.write_text("")
        live = self.live_log(run_dir) if cfg.tensorboard and writer else None
        try:
            return self._loop(run_dir, ts, host, demos, live, t_start)
        finally:
            if live is not None:
                live.close()

    def _loop(self, run_dir: Path, ts, host: dict, demos, live: LiveLog | None, t_start: float) -> dict:
        """:meth:`run` from its state (new, or read from the checkpoint) on."""
        cfg, p = self.cfg, self.cfg.protocol
        writer = processes.writes()
        metrics = run_dir / runfolder.METRICS
        ckpt_path = run_dir / "checkpoints" / "state.npz"
        last_ckpt = time.time()
        run_s_before = float(host.get("run_s", 0.0))  # the earlier commands' seconds, up to their last checkpoint

        def append(rows):  # metrics.jsonl, and TensorBoard as the run goes on
            if writer:
                runfolder.append_rows(run_dir, rows)
            if live is not None:
                live.write(rows)

        def save():  # every process, at the same points: the state is gathered from all of them
            nonlocal last_ckpt
            state = processes.host(ts)
            if writer:
                host["metrics_lines"] = len(metrics.read_text().splitlines())
                host["run_s"] = run_s_before + time.time() - t_start
                checkpoint.save(ckpt_path, state, host)
            last_ckpt = time.time()

        def checkpoint_due():  # by any process's clock: they agree
            return processes.agree(time.time() - last_ckpt > p.checkpoint_seconds)

        def wall():  # the train rows' times: this command's seconds, and the run's over all its commands
            now = time.time() - t_start
            return {"wall_s": round(now, 2), "run_s": round(run_s_before + now, 2)}

        deadline = Deadline(cfg.stop_after_seconds, t_start)

        def stop_now():  # a signal came, or the next chunk would end past --stop-after-seconds
            deadline.lap()
            return processes.agree(signals.received is not None or deadline.passed())

        eval_key = self.eval_key()
        online_demos = demos if self.any_online_demo else None
        online_program, evaluate_program = self.programs.online, self.programs.evaluate
        if cfg.xla.compile_ahead and jax.process_count() == 1:  # several processes compile in step, as they run
            # The evaluation comes first after pretraining, or after the first episodes; the online chunks come
            # first after pretraining. Both read ``ts`` for its shapes only, before pretraining donates it.
            evaluate_program = ahead(self.programs, "evaluate", (ts, eval_key, p.eval_episodes, p.episodes), (2,))
            if host["phase"] == "pretrain" and self.any_pretrain:
                online_program = ahead(self.programs, "online", (ts, online_demos, p.chunk_online, p.episodes), (2,))

        def evaluate(point_name, mask=None):
            res = evaluate_program(ts, eval_key, p.eval_episodes, p.episodes)
            rows = self._rows("eval", ts, {f"eval/{m}": res[m] for m in EVAL_METRICS}, {"point": point_name}, mask)
            append(rows)
            host["evals"].extend(rows)

        with Signals() as signals:  # Ctrl-C or SIGTERM: stop at the next chunk boundary, with a checkpoint
            if host["phase"] == "pretrain":
                pretrains = [self.variants[r.variant].pretrain > 0 for r in self.runs]  # the others: no pretrain rows
                if self.any_pretrain:
                    done = int(processes.host(ts.pretrain_steps).max())
                    # ``initial``: a resumed run's bar starts where it stopped, and its rate counts this command only.
                    bar = tqdm.tqdm(total=p.pretrain_steps, initial=done, desc="pretrain", unit="upd", file=sys.stderr,
                                    disable=not writer)
                    # Only the runs that pretrain compute its updates (all of them: the program of every run).
                    subset = None if all(pretrains) else tuple(int(i) for i in np.flatnonzero(pretrains))
                    deadline.phase()
                    while done < p.pretrain_steps:
                        n = min(p.chunk_pretrain, p.pretrain_steps - done)
                        ts, met = self.programs.pretrain(ts, demos, n, subset)
                        done += n
                        bar.update(n)
                        append(self._rows("train", ts, met, {"phase": "pretrain"} | wall(), pretrains))
                        if checkpoint_due():
                            save()
                        if stop_now():
                            save()
                            bar.close()
                            return self._stopped(signals.received)
                    bar.close()
                    evaluate("pretrain", pretrains)
                ts = self.learner.start_online(ts)  # the same for every run: no vmap; zeros_like keeps the sharding
                host["phase"] = "online"
                save()

            if host["phase"] == "online":
                episodes = np.asarray(processes.host(ts.episodes))
                bar = tqdm.tqdm(total=p.episodes * len(self.runs), initial=int(np.minimum(episodes, p.episodes).sum()),
                                desc="online", unit="ep", file=sys.stderr, disable=not writer)
                deadline.phase()
                while episodes.min() < p.episodes:
                    ts, met = online_program(ts, online_demos, p.chunk_online, p.episodes)
                    met, new = processes.host((met, ts.episodes))
                    charts = episode_charts(met)
                    if (note := progress_note(charts, episodes < p.episodes)) is not None:
                        bar.set_postfix_str(note, refresh=False)  # shown by the update below
                    bar.update(int(np.minimum(new, p.episodes).sum() - np.minimum(episodes, p.episodes).sum()))
                    # Runs that had already finished idle through the others' last chunks: they get no row.
                    losses = {k: v for k, v in met.items() if k.startswith("loss/")}
                    append(self._rows("train", ts, charts | losses, {"phase": "online"} | wall(), episodes < p.episodes))
                    episodes = new
                    for point in p.eval_points:
                        if point == p.episodes:
                            continue
                        crossed = [bool(e >= point) and f"{point}:{i}" not in host["done_points"]
                                   for i, e in enumerate(episodes)]
                        if any(crossed):
                            evaluate(f"episodes_{point}", crossed)
                            host["done_points"] += [f"{point}:{i}" for i, c in enumerate(crossed) if c]
                    if checkpoint_due():
                        save()
                    timed = stop_now()
                    enough = cfg.stop_after_episodes is not None and episodes.min() >= cfg.stop_after_episodes
                    if (timed or enough) and episodes.min() < p.episodes:
                        save()
                        bar.close()
                        return self._stopped(signals.received, episodes=not timed)
                bar.close()
                evaluate("final")
                host["phase"] = "done"
                save()

        results = runfolder.summarize(run_dir, host["evals"], write=writer)
        if jax.process_count() > 1:  # what comes after a run reads it on one process: its arrays, gathered
            ts = processes.host(ts)
        return results | {"state": ts, "seconds": time.time() - t_start}
