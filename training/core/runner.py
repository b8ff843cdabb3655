"""The host side of a training program: run folder, chunks, evaluations, checkpoints, results.

Every method is a :class:`~training.core.learner.Switches` value; ``run`` trains a list of named
variants × seeds in ONE program (vmapped over runs), so a whole comparison costs about as much
GPU time as a single run (SPEC 3: the latency of an iteration, not the number of runs, sets it).

Run folder (never overwritten; ``--resume`` continues it)::

    config.json      the resolved configuration
    metrics.jsonl    one JSON object per line: "kind" train|eval, "algo", "seed", "episodes", ...; train rows
                     also "wall_s", the seconds since the command started, and "run_s", the
                     seconds of every command of the run so far (each resumed one counted from its
                     checkpoint: time a killed command spent after its last checkpoint is not in it)
    eval.json        every evaluation, per run, and the table's numbers (mean, 95% bootstrap CI)
    results.md       the results table that is printed at the end
    curves.png       success rate and return of the exploring training episodes against episodes, per method
    checkpoints/     state.npz, the latest checkpoint (replaced atomically)
    episodes.rrd     a few noise-free final episodes for the rerun viewer (CPU runs)
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tqdm

import mjflock
from training.core import buffer as rb
from training.core import checkpoint
from training.core.evaluate import METRICS
from training.core.learner import FORM_FIELDS, Form, Learner, LearnerConfig
from training.core.runfolder import read_config
from training.core.stats import summary_cell, summary_stats


@dataclasses.dataclass(frozen=True)
class Protocol:
    """How long to train and when to evaluate (the paper: Section V.A and Tables II-III)."""

    pretrain_steps: int = 300_000
    """S_pretrain: updates per agent on the demonstrations before any interaction."""
    episodes: int = 200_000
    """E: online training episodes per run."""
    eval_points: tuple[int, ...] = (100_000, 200_000)
    """Training episodes after which to evaluate (the last should equal ``episodes``)."""
    eval_episodes: int = 2_500
    """Noise-free episodes per evaluation."""
    eval_seed: int = 12_345
    """Seed of the evaluation layouts: every evaluation of every run plays the same episodes."""
    demo_setting: str = "standard"
    """APF setting of the demonstrations: standard (0.80) or worse (0.72)."""
    demo_episodes: int = 3_000
    """Demonstration episodes (the paper: 3,000; 'fewer': 1,500)."""
    demo_seed: int = 0
    demo_path: str | None = None
    """Demonstration file; default data/demos/<arena>-<setting>-<episodes>-s<seed>-<sha>.npz (``<sha>``: 8 hex digits
    of the arena file's sha256), made if missing."""
    chunk_pretrain: int = 5_000
    """Pretraining updates per compiled call (the host logs and checkpoints between calls)."""
    chunk_online: int = 2_000
    """Online iterations per compiled call."""
    checkpoint_seconds: float = 120.0
    """Write a checkpoint when this long has passed since the last one (and at every phase end)."""
    record_episodes: int = 3
    """Final noise-free episodes written to episodes.rrd (0: none)."""

    def validate(self) -> Protocol:
        checks = [
            (self.pretrain_steps >= 0, "pretrain_steps must be >= 0"),
            (self.episodes >= 1, "episodes must be at least 1"),
            (all(0 < p <= self.episodes for p in self.eval_points), "every eval point must lie in (0, episodes]"),
            (self.eval_episodes >= 1, "eval_episodes must be at least 1"),
            (self.demo_episodes >= 1, "demo_episodes must be at least 1"),
            (self.chunk_pretrain >= 1 and self.chunk_online >= 1, "chunk sizes must be at least 1"),
            (self.checkpoint_seconds > 0, "checkpoint_seconds must be positive"),
            (self.record_episodes >= 0, "record_episodes must be >= 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"invalid protocol (the --protocol.* options): {msg}.")
        return self


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One training program: variants × seeds on one arena."""

    preset: Literal["cpu", "paper", "tuned", "smoke"] = "cpu"
    """Which built-in protocol and choices the other defaults come from (``PRESETS`` at the end of this module):
    'paper' the paper's protocol and method as it describes them, 'tuned' the same protocol with our choices,
    'cpu' our choices on a schedule for a 2-core CPU, 'smoke' seconds for tests."""
    arena: str = "flocking"
    """Arena name (``mjflock.registered()``) or path to an MJCF file."""
    variants: tuple[str, ...] = ("pwd",)
    """Methods to train side by side in one program (names from ``training.variants.VARIANTS``)."""
    sweep: tuple[str, ...] = ()
    """Other values of the runs' traced choices (``training.core.learner.FORM_FIELDS``: input_scaling,
    action_head, noise, noise_start, noise_end, ou_theta, ou_sigma, eval_noise, learning_starts) to train beside
    the config's own in the same program: each entry ``field=value[,field=value...]`` trains every variant once
    more, as ``variant[entry]`` (``--sweep input_scaling=none action_head=polar`` triples the runs)."""
    num_seeds: int = 1
    """Seeds per variant (and per sweep entry)."""
    seed: int = 0
    """First seed; runs use seed, seed + 1, ..."""
    run_dir: str | None = None
    """Run folder; default runs/<variants>-<preset>-<time>. An existing one is refused unless --resume."""
    resume: bool = False
    """Continue the run folder from its last checkpoint (its config.json wins over other flags)."""
    stop_after_seconds: float | None = None
    """Checkpoint and exit before the next chunk would end past this much wall time of the command, judged by
    the last chunk's time (for GPU commands with a time limit; a compile, at the start of each phase, is not
    foreseen)."""
    stop_after_episodes: int | None = None
    """Checkpoint and exit once every run has trained this many online episodes (and been evaluated at the
    points it crossed): the start of a long schedule, under that schedule's own exploration noise, which
    decays over ``protocol.episodes``; ``--resume`` continues it."""
    shard: bool = False
    """Spread the runs over every device (a 1-D ``jax.sharding`` mesh named 'runs'); runs must divide evenly."""
    tensorboard: bool = False
    """Also write metrics.jsonl as TensorBoard event files under run_dir/tensorboard/ at the end (needs
    ``pip install 'mjflock[tensorboard]'``; off by default: metrics.jsonl is the record)."""
    distributed: bool = False
    """Call ``jax.distributed.initialize()`` first: one process per host, each started with the same command
    (the README's "Run the paper (GPU)")."""
    gpu_scheduling: Literal["default", "LHS", "CONCURRENT", "SERIALIZE"] = "CONCURRENT"
    """How XLA orders the kernels of a GPU program's CUDA graphs (``xla_gpu_command_buffer_scheduling_mode``):
    CONCURRENT (the default) orders them only by the buffers they share, so independent kernels run side by
    side; 'default' leaves XLA's choice (LHS: one after another). Same numbers either way; with
    ``learner.sample_first`` it halved an iteration of the paper's protocol on an H100 (``benchmarks/``).
    No effect on a CPU."""
    gpu_dot_merger: bool = True
    """Let XLA's dot merger join matrix products that share an operand into one (``xla_gpu_dot_merger_threshold_mb``):
    the critic's TD pass and the actor loss's pass through it then run as one product per layer (1-2
    kernels fewer in all, compiled for an H100), but each waits for the other's input.
    ``--no-gpu-dot-merger`` keeps them apart, so that under CONCURRENT they can overlap
    (``benchmarks/gpu_kernels.md``). No effect on a CPU."""
    protocol: Protocol = Protocol()
    learner: LearnerConfig = LearnerConfig()

    def validate(self) -> RunConfig:
        from training.variants import VARIANTS

        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown or not self.variants:
            raise ValueError(f"unknown variant(s) {unknown or '(none given)'}: choose from {', '.join(VARIANTS)}.")
        if len(set(self.variants)) != len(self.variants):
            raise ValueError("each variant may be listed once.")
        if self.num_seeds < 1:
            raise ValueError("num_seeds (--num-seeds) must be at least 1.")
        sweep_configs(self.learner, self.sweep)  # one clear error for an entry it cannot read
        if self.stop_after_seconds is not None and self.stop_after_seconds <= 0:
            raise ValueError("stop_after_seconds (--stop-after-seconds) must be positive.")
        if self.stop_after_episodes is not None and not 0 < self.stop_after_episodes < self.protocol.episodes:
            raise ValueError(f"stop_after_episodes (--stop-after-episodes) must lie between 1 and protocol.episodes - 1 "
                             f"({self.protocol.episodes - 1}): a run ends at protocol.episodes anyway.")
        if self.distributed and not self.shard:
            raise ValueError("--distributed needs --shard (the runs are spread over the processes' devices).")
        self.protocol.validate()
        self.learner.validate()
        return self


def parse_sweep_entry(entry: str) -> dict:
    """``"field=value,field=value"`` as ``{field: value}`` over :data:`FORM_FIELDS`, each value of its field's type."""
    types = {f.name: f.type for f in dataclasses.fields(LearnerConfig)}
    out = {}
    for part in entry.split(","):
        name, eq, value = part.partition("=")
        name = name.strip().replace("-", "_")
        if not eq or name not in FORM_FIELDS:
            raise ValueError(f"--sweep entry {entry!r}: each part must be field=value with a field among "
                             f"{', '.join(FORM_FIELDS)} (choices a run carries as traced numbers).")
        if name in out:
            raise ValueError(f"--sweep entry {entry!r} sets {name} twice.")
        kind = types[name]
        try:
            out[name] = int(value) if kind in (int, "int") else float(value) if kind in (float, "float") else value
        except ValueError:
            raise ValueError(f"--sweep entry {entry!r}: {name} takes a number, not {value!r}.") from None
    return out


def sweep_configs(learner: LearnerConfig, sweep: tuple[str, ...]) -> list[tuple[str, LearnerConfig]]:
    """The program's learner configs: ``("", learner)`` and, per sweep entry, ``(entry, learner with its values)``.

    Each is validated: a value :class:`LearnerConfig` refuses gives its one-sentence error, naming the entry.
    """
    out = [("", learner)]
    for entry in sweep:
        changed = dataclasses.replace(learner, **parse_sweep_entry(entry))
        try:
            changed.validate()
        except ValueError as e:
            raise ValueError(f"--sweep entry {entry!r}: {e}") from None
        if any(entry == e for e, _ in out):
            raise ValueError(f"--sweep lists {entry!r} twice.")
        out.append((entry, changed))
    return out


class Run(NamedTuple):
    """One run of a program: its label in metrics and tables, its method, its seed and its learner config."""

    label: str
    """``variant``, or ``variant[entry]`` for a sweep entry."""
    variant: str
    seed: int
    learner: LearnerConfig


def program_runs(cfg: RunConfig) -> list[Run]:
    """A program's runs in their order on the run axis: variants, then sweep entries, then seeds."""
    configs = sweep_configs(cfg.learner, cfg.sweep)
    return [Run(v if not entry else f"{v}[{entry}]", v, cfg.seed + s, lc)
            for v in cfg.variants for entry, lc in configs for s in range(cfg.num_seeds)]


def stacked_forms(runs: list[Run]) -> Form:
    """The runs' :class:`Form` values, one row per run: what ``jax.vmap(learner.init)`` takes."""
    return jax.tree.map(lambda *x: jnp.stack(x), *[Form.of(r.learner) for r in runs])


def _to_jsonable(x):
    if dataclasses.is_dataclass(x):
        return {f.name: _to_jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, tuple | list):
        return [_to_jsonable(v) for v in x]
    return x


RECORD_EXTRAS = {"algo", "arena_sha256", "arena_path", "mjflock", "jax", "device"}
"""What config.json holds beside the :class:`RunConfig` fields (``Program._make_folder``)."""
RETIRED = {"gpu_sample_first"}
"""Settings older config.json files hold that no longer exist: their effect is recorded elsewhere (a GPU run's
update order as ``learner.sample_first``), so they are read past."""


def config_from_json(d: dict, where: str = "config.json") -> RunConfig:
    """Rebuild a :class:`RunConfig` from config.json (``where``: the file, for the error).

    Settings this version does not know, or values it refuses, raise one ``ValueError`` naming them.
    """
    def fields(cls, values, prefix=""):
        if not isinstance(values, dict):
            raise ValueError(f"{where}: '{prefix.rstrip('.') or 'the file'}' must be a JSON object of settings.")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{where} holds settings this mjflock does not know: "
                             f"{', '.join(prefix + k for k in unknown)}. It was written by mjflock "
                             f"{d.get('mjflock', '(unknown version)')}; use that version for this run folder.")
        return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}

    names = {f.name for f in dataclasses.fields(RunConfig)} - {"protocol", "learner"}
    top = fields(RunConfig, {k: v for k, v in d.items() if k not in RECORD_EXTRAS | RETIRED | {"protocol", "learner"}})
    rest = {k: v for k, v in top.items() if k in names}
    try:
        p = Protocol(**fields(Protocol, d.get("protocol", {}), "protocol."))
        lc = LearnerConfig(**fields(LearnerConfig, d.get("learner", {}), "learner."))
        return RunConfig(**rest, protocol=p, learner=lc)
    except TypeError as e:  # a value of the wrong shape (a number where a list belongs, say)
        raise ValueError(f"{where}: a setting has a value of the wrong kind ({e}); restore the file.") from None


def main_module() -> str | None:
    """The module run as ``python -m MODULE`` (None from a script or an interactive session): usage lines name it."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return spec.name if spec is not None else None


def run_arena(run_dir: Path, record: dict) -> str:
    """The arena to rebuild a run folder's env from (``record``: its config.json).

    The arena as the run was given it, if that is a name ``mjflock.make`` knows or a file found from the
    folder the command runs in; else, for a relative path given in another folder, the file's absolute
    path recorded when the run started (``arena_path``). :func:`check_arena` then checks its sha256.
    """
    given = str(record.get("arena", "flocking"))
    if given in mjflock.registered() or Path(given).is_file():
        return given
    recorded = record.get("arena_path")
    if recorded and Path(recorded).is_file():
        print(f"{run_dir}: its arena '{given}' is not found from {Path.cwd()}; using {recorded}, the file it "
              "named when the run started.", file=sys.stderr)
        return recorded
    where = f" nor at {recorded}, where it was when the run started" if recorded else ""
    raise FileNotFoundError(f"{run_dir} was trained on arena '{given}', which is neither an arena name nor a file "
                            f"found from {Path.cwd()}{where}: run the command from the folder the run started in, "
                            "restore the file, or register the name again (mjflock.register) in this process.")


def check_arena(run_dir: Path, env) -> None:
    """Refuse ``env`` for the run folder ``run_dir`` if its arena is not the one the run was trained on.

    The folder's config.json names the arena as it was given (a path, or a name) and records its sha256
    (folders before that record pass unchecked).
    """
    record = read_config(run_dir)
    saved = record.get("arena_sha256")
    if saved is not None and saved != env.arena.sha256:
        raise ValueError(f"{run_dir} was trained on arena '{record.get('arena')}' with sha256 {saved[:12]}..., but that "
                         f"file now has {env.arena.sha256[:12]}...: it has changed since; restore it, or train a new "
                         "run on the edited arena.")


def _number(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def episode_charts(met: dict) -> dict:
    """An online chunk's episode statistics per run: the means over the episodes it ended.

    A run that ended no episode in the chunk has none: NaN, written as null in metrics.jsonl, not 0.
    """
    count = np.asarray(jax.device_get(met["episodes_done"]), dtype=np.float64)
    done = np.where(count > 0, count, np.nan)
    return {"charts/success_rate": np.asarray(met["success"]) / done,
            "charts/episode_return": np.asarray(met["return"]) / done,
            "charts/episode_length": np.asarray(met["length"]) / done}


class _Deadline:
    """``--stop-after-seconds``: whether the loop should stop before its next chunk, with a checkpoint.

    It stops once the next chunk would end past the limit, judged by how long the last one took (with the
    evaluations and checkpoint that followed it), rather than once the limit has passed: a command under a
    hard wall-time cap (a GPU call) then ends within it even when each chunk takes seconds. The first chunk
    of a phase (``phase()``) gives no estimate: it holds its program's compile, which the next does not.
    What it cannot foresee is that compile. ``clock`` is ``time.time`` but for tests.
    """

    def __init__(self, seconds: float | None, start: float, clock: Callable[[], float] = time.time):
        self.seconds, self.start, self.clock = seconds, start, clock
        self.phase()

    def phase(self) -> None:
        """A phase's loop begins: its first chunk compiles, so the estimate starts from its second."""
        self.lap_start: float | None = None
        self.last_lap = 0.0

    def lap(self) -> None:
        """A chunk (and what followed it) has ended: its time is the estimate of the next one's."""
        now = self.clock()
        if self.lap_start is not None:
            self.last_lap = now - self.lap_start
        self.lap_start = now

    def passed(self) -> bool:
        if self.seconds is None:
            return False
        return self.clock() - self.start + self.last_lap > self.seconds


class _Signals:
    """While open, SIGINT (Ctrl-C) and SIGTERM ask the training loop to stop at its next chunk boundary.

    The loop then writes a checkpoint and prints the command that continues the run, as
    ``stop_after_seconds`` does. A chunk's state cannot be saved halfway (its inputs are donated to it),
    so the first signal waits for the chunk to end; a second one acts at once, with the handlers that
    were there before (Ctrl-C raises ``KeyboardInterrupt``). Outside the main thread nothing is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: int | None = None
        self._before: dict = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            self._before = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._before.items():
            signal.signal(s, handler)
        self._before = {}

    def _handle(self, signum, frame):
        if self.received is not None:  # the second one: what it would have done without us
            self.__exit__()
            signal.raise_signal(signum)
            return
        self.received = signum
        print(f"\n{signal.Signals(signum).name}: stopping at the end of this chunk with a checkpoint "
              "(send it again to quit at once, without one)", file=sys.stderr, flush=True)


class Program:
    """Train ``config.variants`` × ``config.num_seeds`` runs in one vmapped program."""

    def __init__(self, config: RunConfig):
        from training.variants import VARIANTS, stacked

        self.cfg = config = config.validate()
        self.env = mjflock.make(config.arena)
        self.learner = Learner(self.env, config.learner, traced_form=bool(config.sweep))
        self.runs = program_runs(config)
        sw = [VARIANTS[r.variant] for r in self.runs]
        self.switches = stacked([r.variant for r in self.runs])
        self.forms = stacked_forms(self.runs)
        self.any_pretrain = any(s.pretrain > 0 for s in sw) and config.protocol.pretrain_steps > 0
        self.any_online_demo = any(s.online_demo > 0 for s in sw)
        self.needs_demos = self.any_pretrain or self.any_online_demo
        self.sharding = self._run_sharding() if config.shard else None
        self.programs = chunk_programs(self.learner, config.gpu_scheduling, self.sharding, config.gpu_dot_merger)

    def initial_state(self):
        """Every run's state before training: its networks and first episodes from its seed's key, its variant's
        switches. What a new run starts from, and the template ``--resume`` reads a checkpoint into."""
        keys = jax.vmap(jax.random.PRNGKey)(jnp.array([r.seed for r in self.runs]))
        return self.programs.init(keys, self.switches, self.forms)

    def _stopped(self, signum: int | None, episodes: bool = False) -> dict:
        """What a run stopped early returns, after saying how to continue it.

        ``signum``: the signal that stopped it (SIGINT, SIGTERM), or None for ``stop_after_seconds``, or for
        ``stop_after_episodes`` where ``episodes``.
        """
        module = main_module()
        module = module if module is not None and module.startswith("training.") else "training.compare"
        if signum is not None:
            why = f"stopped by {signal.Signals(signum).name}"
        elif episodes:
            why = f"stopped after --stop-after-episodes {self.cfg.stop_after_episodes} (every run has trained as many)"
        else:
            limit = self.cfg.stop_after_seconds
            why = f"stopped at --stop-after-seconds {limit:g} (the next chunk would have ended past it)"
        print(f"{why}, checkpoint saved; continue with: python -m {module} --run-dir {self.run_dir} --resume",
              file=sys.stderr, flush=True)
        return {"stopped": True, "run_dir": str(self.run_dir), "signal": signum}

    def _run_sharding(self):
        """Shard every TrainState leaf along its leading (run) axis over all devices."""
        from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

        if self.cfg.distributed:
            jax.distributed.initialize()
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
        other.cfg = dataclasses.replace(self.cfg, **changes).validate()
        return other

    # ------------------------------------------------------------------ folder
    def _folder(self) -> Path:
        """The run folder, checked (an existing one only with --resume) but not yet made."""
        cfg = self.cfg
        if cfg.run_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = Path("runs") / f"{'+'.join(cfg.variants)}-{cfg.preset}-{stamp}"
        else:
            run_dir = Path(cfg.run_dir)
        if run_dir.exists() and not run_dir.is_dir():
            raise FileExistsError(f"--run-dir {run_dir} is a file, not a folder; choose another --run-dir.")
        if cfg.resume:
            if not (run_dir / "config.json").exists():
                raise FileNotFoundError(f"--resume: {run_dir} holds no config.json; start it without --resume.")
            check_arena(run_dir, self.env)
        elif run_dir.exists() and any(run_dir.iterdir()):
            raise FileExistsError(
                f"run folder {run_dir} already exists; pass --resume to continue it or choose another --run-dir."
            )
        return run_dir

    def _make_folder(self, run_dir: Path) -> None:
        """A new run folder with its config.json."""
        run_dir.mkdir(parents=True, exist_ok=True)
        arena_file = Path(self.env.arena.path)
        record = _to_jsonable(self.cfg) | {"algo": "+".join(self.cfg.variants), "arena_sha256": self.env.arena.sha256,
                                           "arena_path": str(arena_file.resolve()) if arena_file.is_file() else None,
                                           "mjflock": mjflock.__version__, "jax": jax.__version__,
                                           "device": jax.devices()[0].device_kind}
        (run_dir / "config.json").write_text(json.dumps(record, indent=2))

    def _demos(self):
        if not self.needs_demos:
            return None
        from training.demos import ensure_demos

        p = self.cfg.protocol
        return ensure_demos(self.env, setting=p.demo_setting, episodes=p.demo_episodes, seed=p.demo_seed,
                            path=p.demo_path).buffer()

    # ------------------------------------------------------------------ logging
    def _rows(self, kind: str, ts, values: dict, extra: dict | None = None, mask=None) -> list[dict]:
        """One metrics row per run, or per run where ``mask`` holds (NaN values become null: JSON has no NaN)."""
        rows = []
        host = jax.device_get({"episodes": ts.episodes, "env_steps": ts.env_steps, "updates": ts.nets.updates,
                               "pretrain_steps": ts.pretrain_steps})
        vals = jax.device_get(values)
        for r, run in enumerate(self.runs):
            if mask is not None and not mask[r]:
                continue
            row = {"kind": kind, "algo": run.label, "seed": run.seed} | {k: int(v[r]) for k, v in host.items()}
            row |= {k: _number(np.asarray(v)[r]) for k, v in vals.items()}
            rows.append(row | (extra or {}))
        return rows

    def _write_rows(self, rows):
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")

    # ------------------------------------------------------------------ main loop
    def run(self) -> dict:
        from training.variants import VARIANTS

        cfg, p = self.cfg, self.cfg.protocol
        t_start = time.time()
        if cfg.tensorboard:  # refused now rather than after the whole run
            from training.export import summary_writer

            summary_writer()
        self.run_dir = self._folder()
        demos = self._demos()  # before the folder is made: a run refused here leaves no folder behind
        if not cfg.resume:
            self._make_folder(self.run_dir)
        ckpt_path = self.run_dir / "checkpoints" / "state.npz"
        ts = self.initial_state()
        host = {"phase": "pretrain", "done_points": [], "metrics_lines": 0, "evals": []}
        if cfg.resume and not ckpt_path.exists():
            # Stopped before its first checkpoint: nothing to continue from, and nothing lost by starting over
            # (the rows it wrote are the ones it writes again).
            print(f"--resume: {self.run_dir} has no checkpoint yet; starting the run from its beginning with its "
                  "config.json", file=sys.stderr)
            (self.run_dir / "metrics.jsonl").write_text("")
        elif cfg.resume:
            ts, host = checkpoint.load(ckpt_path, ts)
            if self.sharding is not None:
                ts = jax.device_put(ts, self.sharding)
            lines = (self.run_dir / "metrics.jsonl").read_text().splitlines(True)[: host["metrics_lines"]]
            (self.run_dir / "metrics.jsonl").write_text("".join(lines))
            print(f"resumed {self.run_dir} at phase {host['phase']}", file=sys.stderr)
        else:
            (self.run_dir / "metrics.jsonl").write_text("")
        last_ckpt = time.time()
        run_s_before = float(host.get("run_s", 0.0))  # the earlier commands' seconds, up to their last checkpoint

        def save():
            nonlocal last_ckpt
            host["metrics_lines"] = len((self.run_dir / "metrics.jsonl").read_text().splitlines())
            host["run_s"] = run_s_before + time.time() - t_start
            checkpoint.save(ckpt_path, ts, host)
            last_ckpt = time.time()

        def wall():  # the train rows' times: this command's seconds, and the run's over all its commands
            now = time.time() - t_start
            return {"wall_s": round(now, 2), "run_s": round(run_s_before + now, 2)}

        deadline = _Deadline(cfg.stop_after_seconds, t_start)

        def stop_now():  # a signal came, or the next chunk would end past --stop-after-seconds
            deadline.lap()
            return signals.received is not None or deadline.passed()

        # Every evaluation of every run plays the same episodes (common layouts: what differs between two
        # numbers is the policy). fold_in 0: the key the first evaluation always had, so a run's numbers
        # after pretraining are those of earlier versions; later points used to fold in how many rows came
        # before, which gave runs of one program other episodes at the same point.
        eval_key = jax.random.fold_in(jax.random.PRNGKey(p.eval_seed), 0)

        def evaluate(point_name, mask=None):
            res = self.programs.evaluate(ts, eval_key, p.eval_episodes, p.episodes)
            rows = self._rows("eval", ts, {f"eval/{m}": res[m] for m in METRICS}, {"point": point_name}, mask)
            self._write_rows(rows)
            host["evals"].extend(rows)

        with _Signals() as signals:  # Ctrl-C or SIGTERM: stop at the next chunk boundary, with a checkpoint
            if host["phase"] == "pretrain":
                pretrains = [VARIANTS[r.variant].pretrain > 0 for r in self.runs]  # the others get no pretraining rows
                if self.any_pretrain:
                    done = int(jax.device_get(ts.pretrain_steps).max())
                    # ``initial``: a resumed run's bar starts where it stopped, and its rate counts this command only.
                    bar = tqdm.tqdm(total=p.pretrain_steps, initial=done, desc="pretrain", unit="upd", file=sys.stderr)
                    deadline.phase()
                    while done < p.pretrain_steps:
                        n = min(p.chunk_pretrain, p.pretrain_steps - done)
                        ts, met = self.programs.pretrain(ts, demos, n)
                        done += n
                        bar.update(n)
                        self._write_rows(self._rows("train", ts, met, {"phase": "pretrain"} | wall(), pretrains))
                        if time.time() - last_ckpt > p.checkpoint_seconds:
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
                online_demos = demos if self.any_online_demo else None
                episodes = np.asarray(jax.device_get(ts.episodes))
                bar = tqdm.tqdm(total=p.episodes * len(self.runs), initial=int(np.minimum(episodes, p.episodes).sum()),
                                desc="online", unit="ep", file=sys.stderr)
                deadline.phase()
                while episodes.min() < p.episodes:
                    ts, met = self.programs.online(ts, online_demos, p.chunk_online, p.episodes)
                    new = np.asarray(jax.device_get(ts.episodes))
                    bar.update(int(np.minimum(new, p.episodes).sum() - np.minimum(episodes, p.episodes).sum()))
                    # Runs that had already finished idle through the others' last chunks: they get no row.
                    losses = {k: v for k, v in met.items() if k.startswith("loss/")}
                    self._write_rows(self._rows("train", ts, episode_charts(met) | losses, {"phase": "online"} | wall(),
                                                episodes < p.episodes))
                    episodes = new
                    for point in p.eval_points:
                        if point == p.episodes:
                            continue
                        crossed = [bool(e >= point) and f"{point}:{i}" not in host["done_points"]
                                   for i, e in enumerate(episodes)]
                        if any(crossed):
                            evaluate(f"episodes_{point}", crossed)
                            host["done_points"] += [f"{point}:{i}" for i, c in enumerate(crossed) if c]
                    if time.time() - last_ckpt > p.checkpoint_seconds:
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

        results = self.summarize(host["evals"])
        self._record(ts)
        self._plot()
        if cfg.tensorboard:
            from training.export import write_tensorboard

            write_tensorboard(self.run_dir)
        print(results["table"])
        print(f"run folder: {self.run_dir} ({time.time() - t_start:.0f} s this call)")
        return results

    def _record(self, ts):
        n = self.cfg.protocol.record_episodes
        if n == 0:
            return
        try:
            from viz.record import record_policy
        except ImportError as e:  # rerun-sdk is not installed on the GPU machines
            print(f"episodes.rrd not written ({e}); make it later with python -m viz.replay --source run "
                  f"--path {self.run_dir}", file=sys.stderr)
            return
        actor0, form0 = jax.tree.map(lambda x: x[0], (ts.nets.actor, ts.form))
        record_policy(self.env, self.learner.policy_fn(actor0, form0), jax.random.PRNGKey(self.cfg.protocol.eval_seed), n,
                      self.run_dir / "episodes.rrd", self.learner.params)

    def _plot(self):
        """curves.png: success rate and return of the exploring training episodes, per method (viz.plots)."""
        import matplotlib.pyplot as plt  # here, not at start-up: only a finished run draws

        from viz.plots import RunError, load_runs, plot

        try:
            fig = plot(load_runs([self.run_dir], "train"), ("charts/success_rate", "charts/episode_return"),
                       f"{self.run_dir.name}: exploring training episodes", bins=40)
        except RunError as e:  # e.g. no online episode ended: nothing to draw
            print(f"curves.png not written: {e}", file=sys.stderr)
            return
        fig.savefig(self.run_dir / "curves.png", dpi=100)
        plt.close(fig)

    def summarize(self, evals: list[dict]) -> dict:
        """Mean and 95% bootstrap CI over seeds per (variant, evaluation point); writes eval.json, results.md."""
        table = {}
        for row in evals:
            table.setdefault((row["algo"], row["point"]), []).append(row)
        out = []
        for (algo, point), rows in table.items():
            entry = {"algo": algo, "point": point, "seeds": [r["seed"] for r in rows],
                     "episodes": [r["episodes"] for r in rows]}
            for m in METRICS:
                entry[m] = summary_stats([r[f"eval/{m}"] for r in rows])
                if entry[m]["mean"] is None:  # not finite (written as null): a run that diverged
                    broken = [r["seed"] for r in rows if r[f"eval/{m}"] is None]
                    print(f"warning: {algo} at {point}: eval/{m} is not finite for seed(s) {broken} (diverged?); "
                          "its mean and interval are left empty", file=sys.stderr)
            out.append(entry)
        lines = [f"| algorithm | point | seeds | {' | '.join(METRICS)} |", "|" + " --- |" * (3 + len(METRICS))]
        for e in out:
            cells = [summary_cell(e[m]) for m in METRICS]
            lines.append(f"| {e['algo']} | {e['point']} | {len(e['seeds'])} | {' | '.join(cells)} |")
        lines.append("\nEach cell: the mean over seeds [its 95% percentile bootstrap interval]; one seed, its number "
                     "alone. With few seeds the interval is narrower than 95% coverage (two seeds: their range).")
        text = "\n".join(lines)
        (self.run_dir / "eval.json").write_text(json.dumps({"evaluations": evals, "table": out}, indent=2))
        (self.run_dir / "results.md").write_text(text + "\n")
        return {"table": text, "entries": out, "run_dir": str(self.run_dir)}


class ChunkPrograms(NamedTuple):
    """A program's jitted functions, each vmapped over the runs (the leading axis of every TrainState leaf).

    The chunks donate their TrainState (the replay buffers are updated in place); ``steps``,
    ``iterations`` and ``num_episodes`` are static (one compile per value).
    """

    init: Callable  # (keys, switches, forms) -> TrainState
    pretrain: Callable  # (ts, demos, steps) -> (ts, metrics)
    online: Callable  # (ts, demos or None, iterations, total_episodes) -> (ts, metrics)
    evaluate: Callable  # (ts, key, num_episodes, total_episodes) -> results


def chunk_programs(learner: Learner, gpu_scheduling: str | None = None, sharding=None,
                   dot_merger: bool = True) -> ChunkPrograms:
    """What training runs, jitted once for the runner and the benchmarks alike.

    ``gpu_scheduling``, ``dot_merger``: :attr:`RunConfig.gpu_scheduling`, :attr:`RunConfig.gpu_dot_merger`;
    ``sharding``: where ``init`` puts the runs.
    """
    opts = compiler_options(gpu_scheduling, dot_merger)
    return ChunkPrograms(
        init=jax.jit(jax.vmap(learner.init), out_shardings=sharding),
        pretrain=jax.jit(jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None)), static_argnums=2,
                         donate_argnums=0, compiler_options=opts),
        online=jax.jit(jax.vmap(learner.online_chunk, in_axes=(0, None, None, None)), static_argnums=2,
                       donate_argnums=0, compiler_options=opts),
        evaluate=jax.jit(jax.vmap(learner.evaluate, in_axes=(0, None, None, None)), static_argnums=2,
                         compiler_options=opts),
    )


def compiler_options(gpu_scheduling: str | None, dot_merger: bool = True) -> dict | None:
    """``jax.jit``'s compiler options for :attr:`RunConfig.gpu_scheduling` (None or 'default': XLA's own) and
    :attr:`RunConfig.gpu_dot_merger` (None: XLA's defaults for both)."""
    opts = {} if gpu_scheduling in (None, "default") else {"xla_gpu_command_buffer_scheduling_mode": gpu_scheduling}
    if not dot_merger:
        opts["xla_gpu_dot_merger_threshold_mb"] = 0  # XLA merges dots up to this many MB: none
    return opts or None


def estimate_buffer_bytes(learner: Learner) -> int:
    """Replay buffer bytes per run."""
    return rb.transition_bytes(learner.example) * learner.cfg.buffer_size


PAPER_FORM = dict(input_scaling="none", action_head="polar", noise="ou", eval_noise="none", learning_starts=32,
                  sample_first=False)
"""Where the paper's method differs from our defaults (``LearnerConfig``), as the paper states or reads literally:
raw inputs (it mentions no normalisation); actors that output "the magnitude and angle of the force", through a
tanh as in DDPG, and critics that take them; Algorithm 1's "random process N" restarted every episode, DDPG's
Ornstein-Uhlenbeck process (theta 0.15, sigma 0.2); evaluation of the actors as they are (the noise is "for action
exploration"); updates from the first full minibatch (Algorithm 1 updates at every step and names no warm-up); and
every transition stored before the iteration's minibatches are drawn, as Algorithm 1 orders it."""

TUNED_FORM = dict(sample_first=True)
"""The 'tuned' preset's one change to ``LearnerConfig``'s defaults: an iteration's minibatches are drawn before its
transitions are stored (a transition joins the minibatches one iteration later), so that a GPU can run the update
beside the env step: about 78 against 100 µs per iteration of the paper's protocol on an H100 (``benchmarks/``)."""

PRESETS: dict[str, tuple[Protocol, LearnerConfig]] = {
    # The paper's protocol and method (Section V.A, Table I, Algorithm 1); PAPER_FORM lists what that changes.
    "paper": (Protocol(), LearnerConfig(**PAPER_FORM)),
    # The paper's protocol with our choices: fixed input scaling, Cartesian force head, decaying Gaussian noise,
    # noise-free evaluation, updates after 1,000 transitions, minibatches drawn before the store.
    "tuned": (Protocol(), LearnerConfig(**TUNED_FORM)),
    # The CPU default, with our choices: the paper's networks, losses and hyperparameters, a scaled-down schedule.
    # 20,000 pretraining updates on minibatches of 256 per agent instead of 300,000 on 32; 16 envs per
    # run with 4 updates per agent per iteration (one update per 4 transitions instead of one per
    # transition); 12,000 episodes instead of 200,000 (evaluated at 6,000 and 12,000); tau 0.005
    # instead of 0.0004 (the targets must follow within 80,000 updates, not 20M); 1,000 evaluation
    # episodes instead of 2,500; a 100,000-transition buffer.
    "cpu": (
        Protocol(pretrain_steps=20_000, episodes=12_000, eval_points=(6_000, 12_000), eval_episodes=1_000,
                 chunk_pretrain=5_000, chunk_online=500),
        LearnerConfig(num_envs=16, updates_per_iteration=4, buffer_size=100_000, tau=0.005, pretrain_batch_size=256),
    ),
    # Seconds, for tests and CI: proves the pipeline, learns nothing.
    "smoke": (
        Protocol(pretrain_steps=40, episodes=24, eval_points=(12, 24), eval_episodes=16, demo_episodes=20,
                 chunk_pretrain=20, chunk_online=20, record_episodes=0),
        LearnerConfig(num_envs=4, buffer_size=2_000, learning_starts=64, hidden=(16, 16)),
    ),
}
