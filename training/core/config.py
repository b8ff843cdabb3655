"""What a training program is: its protocol, its method's choices, its runs, and the presets that fill them in.

A program trains variants x forms x seeds on one arena (``RunConfig``). The options come in groups, as the command
line shows them: the task's numbers (``--env.*``, :class:`mjflock.Params`), the paper's protocol (``--protocol.*``),
the learner's hyperparameters and choices (``--learner.*``), diagnostics that are not part of any method
(``--probe.*``) and compiler settings that change no number (``--xla.*``). ``config.json`` records all of it
and rebuilds it (:func:`config_from_json`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from mjflock import Params
from training.core.learner import FORM_FIELDS, Form, LearnerConfig, ProbeConfig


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
    """Episodes per evaluation."""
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
    """Evaluation episodes of the first run written to episodes.rrd at the end (0: none)."""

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
class XlaConfig:
    """How and when XLA compiles a program: the same numbers either way (the first two: GPU only)."""

    scheduling: Literal["default", "LHS", "CONCURRENT", "SERIALIZE"] = "CONCURRENT"
    """How XLA orders the kernels of a GPU program's CUDA graphs (``xla_gpu_command_buffer_scheduling_mode``):
    CONCURRENT orders them only by the buffers they share, so independent kernels run side by side; 'default'
    leaves XLA's choice (LHS: one after another). With ``learner.sample_first`` it halved an iteration of the
    paper's protocol on an H100 (``benchmarks/``)."""
    dot_merger: bool = True
    """Let XLA's dot merger join matrix products that share an operand into one (``xla_gpu_dot_merger_threshold_mb``):
    the critic's TD pass and the actor loss's pass through it then run as one product per layer, but each waits
    for the other's input. ``--xla.no-dot-merger`` keeps them apart, so that under CONCURRENT they can overlap
    (``benchmarks/gpu_kernels.md``)."""
    compile_ahead: bool = True
    """Compile the online and evaluation programs in a background thread while pretraining runs (on any device:
    the compile then takes host cores the training leaves idle), rather than at their first call. The same
    programs, so the same numbers; ``--xla.no-compile-ahead`` compiles each where it is first called."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One training program: variants x forms x seeds on one arena."""

    preset: Literal["cpu", "paper", "paper_force_critic", "tuned", "smoke"] = "cpu"
    """Which built-in protocol and choices the other defaults come from (``PRESETS``): 'paper' the paper's
    protocol and method as it reads, 'paper_force_critic' the same with critics that take the force each action
    means (the one change under which the paper's actors learn), 'tuned' the paper's protocol with our choices,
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
    the last chunk's time (for jobs with a wall-clock limit; a compile, at the start of each phase, is not
    foreseen)."""
    stop_after_episodes: int | None = None
    """Checkpoint and exit once every run has trained this many online episodes (and been evaluated at the
    points it crossed): the start of a long schedule, under that schedule's own exploration noise, which
    decays over ``protocol.episodes``; ``--resume`` continues it."""
    shard: bool = False
    """Spread the runs over every device (a 1-D ``jax.sharding`` mesh named 'runs'); runs must divide evenly."""
    tensorboard: bool = False
    """Also write the rows as TensorBoard event files under run_dir/tensorboard/, after every chunk while the run
    goes on (``tensorboard --logdir run_dir/tensorboard``; needs ``pip install 'mjflock[tensorboard]'``; off by
    default: metrics.jsonl is the record)."""
    distributed: bool = False
    """Call ``jax.distributed.initialize()`` first: one process per host (or per GPU), each started with the same
    command; process 0 writes the run folder, which every process must see (``docs/training.md``)."""
    coordinator_address: str | None = None
    """With --distributed: process 0's ``host:port``, where a cluster manager (SLURM, Open MPI, Kubernetes) does
    not set it; give --num-processes and --process-id with it."""
    num_processes: int | None = None
    """With --distributed: how many processes (where no cluster manager says)."""
    process_id: int | None = None
    """With --distributed: this process's index, 0 to num_processes - 1 (where no cluster manager says)."""
    env: Params = Params()
    """The task (``mjflock.Params``: episode limit, arrival distance, speed caps, reward weights and thresholds,
    start clearances); the paper's Table I by default. ``--env.max-steps 150 --env.w-col 40`` changes two."""
    protocol: Protocol = Protocol()
    learner: LearnerConfig = LearnerConfig()
    probe: ProbeConfig = ProbeConfig()
    xla: XlaConfig = XlaConfig()

    def validate(self, known_variants: Collection[str] | None = None) -> RunConfig:
        """Check every setting (``known_variants``: the variant names to accept, where the caller has a table)."""
        unknown = [v for v in self.variants if known_variants is not None and v not in known_variants]
        if unknown or not self.variants:
            choose = f": choose from {', '.join(known_variants)}" if known_variants is not None else ""
            raise ValueError(f"unknown variant(s) {unknown or '(none given)'}{choose}.")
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
        if self.distributed and self.run_dir is None:
            raise ValueError("--distributed needs --run-dir: every process must name the same run folder.")
        given = [x is not None for x in (self.coordinator_address, self.num_processes, self.process_id)]
        if any(given) and not (all(given) and self.distributed):
            raise ValueError("--coordinator-address, --num-processes and --process-id go together, with --distributed.")
        if all(given) and not 0 <= self.process_id < self.num_processes:
            raise ValueError(f"--process-id must lie in 0 to --num-processes - 1 ({self.num_processes - 1}).")
        check_env(self.env)
        self.protocol.validate()
        self.learner.validate()
        self.probe.validate()
        return self


def env_option(name: str) -> str:
    """The command-line option of the :class:`mjflock.Params` field ``name``: ``--env.max-steps``."""
    return "--env." + name.replace("_", "-")


def env_changes(params: Params) -> dict:
    """The fields of ``params`` that differ from the paper's (``Params()``), with their values."""
    default = Params()
    return {f.name: getattr(params, f.name) for f in dataclasses.fields(Params)
            if getattr(params, f.name) != getattr(default, f.name)}


def check_env(params: Params) -> Params:
    """``params.validate()``, its refusal naming the ``--env.*`` option(s) whose value it refuses."""
    try:
        return params.validate()
    except ValueError as e:
        why = str(e).removeprefix("invalid env Params: ")
        bad = []
        for name, value in env_changes(params).items():  # the values refused on their own
            try:
                Params(**{name: value}).validate()
            except ValueError:
                bad.append(f"{env_option(name)} {value}")
        named = f"{', '.join(bad)}: " if bad else ""
        raise ValueError(f"invalid task (the --env.* options): {named}{why}") from None


# ------------------------------------------------------------------------------------------------- runs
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


# ------------------------------------------------------------------------------------------------- config.json
def to_jsonable(x):
    """A config (nested frozen dataclasses) as JSON-able values: what config.json holds."""
    if dataclasses.is_dataclass(x):
        return {f.name: to_jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, tuple | list):
        return [to_jsonable(v) for v in x]
    return x


RECORD_EXTRAS = {"algo", "arena_sha256", "arena_path", "mjflock", "jax", "device"}
"""What config.json holds beside the :class:`RunConfig` fields (``runfolder.make_folder``)."""

RETIRED = {"gpu_sample_first"}
"""Settings older config.json files hold that no longer exist: their effect is recorded elsewhere (a GPU run's
update order as ``learner.sample_first``), so they are read past."""

MOVED = {("gpu_scheduling",): ("xla", "scheduling"), ("gpu_dot_merger",): ("xla", "dot_merger"),
         ("learner", "critic_warmup"): ("probe", "critic_warmup"),
         ("learner", "online_fresh_optimizer"): ("probe", "online_fresh_optimizer")}
"""Settings older config.json files hold under another name: read where they are now."""


def _moved(d: dict) -> dict:
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in d.items()}
    for old, (group, name) in MOVED.items():
        holder = d if len(old) == 1 else d.get(old[0])
        if isinstance(holder, dict) and old[-1] in holder:
            value = holder.pop(old[-1])
            if isinstance(d.setdefault(group, {}), dict):
                d[group].setdefault(name, value)
    return d


def config_from_json(d: dict, where: str = "config.json") -> RunConfig:
    """Rebuild a :class:`RunConfig` from config.json (``where``: the file, for the error).

    Settings this version does not know, or values of the wrong kind, raise one ``ValueError`` naming them.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{where} must hold one JSON object of settings; restore the file.")
    d = _moved(d)
    # A folder from before ``env`` was recorded has none: its runs trained on the defaults.
    groups = {"env": Params, "protocol": Protocol, "learner": LearnerConfig, "probe": ProbeConfig, "xla": XlaConfig}

    def fields(cls, values, prefix=""):
        if not isinstance(values, dict):
            raise ValueError(f"{where}: '{prefix.rstrip('.') or 'the file'}' must be a JSON object of settings.")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{where} holds settings this mjflock does not know: "
                             f"{', '.join(prefix + k for k in unknown)}. It was written by mjflock "
                             f"{d.get('mjflock', '(unknown version)')}; use that version for this run folder.")
        out = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        for f in dataclasses.fields(cls):
            if f.name in out and not _fits(out[f.name], f.default):
                raise ValueError(f"{where}: {prefix}{f.name} is {out[f.name]!r}, not a value of its kind "
                                 f"(like {f.default!r}); restore the file.")
        return out

    top = fields(RunConfig, {k: v for k, v in d.items() if k not in RECORD_EXTRAS | RETIRED | set(groups)})
    try:
        parts = {name: cls(**fields(cls, d.get(name, {}), name + ".")) for name, cls in groups.items()}
        return RunConfig(**top, **parts)
    except TypeError as e:  # a value of the wrong shape (a number where a list belongs, say)
        raise ValueError(f"{where}: a setting has a value of the wrong kind ({e}); restore the file.") from None


def _fits(value, default) -> bool:
    """Whether a config.json value is of the kind its field's default is (None fits any field that may be None)."""
    if value is None or default is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int | float):
        return isinstance(value, int | float) and not isinstance(value, bool)
    if isinstance(default, tuple):
        return isinstance(value, tuple)
    return isinstance(value, type(default))


# ------------------------------------------------------------------------------------------------- presets
PAPER_FORM = dict(input_scaling="none", action_head="polar", noise="ou", eval_noise="none", learning_starts=32,
                  sample_first=False)
"""Where the paper's method differs from our defaults (``LearnerConfig``), as the paper states or reads literally:
raw inputs (it mentions no normalisation); actors that output "the magnitude and angle of the force", through a
tanh as in DDPG, and critics that take them; Algorithm 1's "random process N" restarted every episode, DDPG's
Ornstein-Uhlenbeck process (theta 0.15, sigma 0.2); evaluation of the actors as they are (the noise is "for action
exploration"); updates from the first full minibatch (Algorithm 1 updates at every step and names no warm-up); and
every transition stored before the iteration's minibatches are drawn, as Algorithm 1 orders it."""

PAPER_FORCE_CRITIC_FORM = PAPER_FORM | dict(critic_action="force")
"""The paper's method with one change: each critic takes the force an agent's (magnitude, angle) action means
instead of the action's two numbers. Read literally the paper's method learns nothing (its actors settle on no
force); with critics on forces its actors learn (``docs/results.md``, "Why the paper's head does not learn")."""

TUNED_FORM = dict(sample_first=True)
"""The 'tuned' preset's one change to ``LearnerConfig``'s defaults: an iteration's minibatches are drawn before its
transitions are stored (a transition joins the minibatches one iteration later), so that a GPU can run the update
beside the env step: about 78 against 100 µs per iteration of the paper's protocol on an H100 (``benchmarks/``)."""

PRESETS: dict[str, tuple[Protocol, LearnerConfig]] = {
    # The paper's protocol and method (Section V.A, Table I, Algorithm 1); PAPER_FORM lists what that changes.
    "paper": (Protocol(), LearnerConfig(**PAPER_FORM)),
    # The same with critics on forces (PAPER_FORCE_CRITIC_FORM): the paper's actors, a critic that lets them learn.
    "paper_force_critic": (Protocol(), LearnerConfig(**PAPER_FORCE_CRITIC_FORM)),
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
"""Each preset's protocol and learner (``probe`` and ``xla`` keep their defaults in every preset)."""
