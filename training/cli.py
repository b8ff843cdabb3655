"""The command line every method shares: ``python -m training.<method> [--preset paper|tuned|cpu|smoke] ...``.

Parse the options (the preset fills the defaults, flags override them), run the training loop
(``training.core.loop``, which with ``--tensorboard`` writes TensorBoard events after every chunk: ``training.live``),
then what comes after a finished run: its ``episodes.rrd`` (``viz.record``) and its ``curves.png`` (``viz.plots``).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import tyro

from mjflock import compile_cache
from mjflock.arena_set import ArenaSetEnv
from training.core import processes
from training.core.config import PRESETS, RunConfig, config_from_json
from training.core.loop import Program
from training.core.runfolder import RunFolderError, read_config, run_arena
from training.variants import FAMILIES, VARIANTS


def main_module() -> str | None:
    """The module run as ``python -m MODULE`` (None from a script or an interactive session): usage lines name it."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return spec.name if spec is not None else None


def _preset_from_argv(argv: list[str]) -> str:
    for i, a in enumerate(argv):
        if a == "--preset" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--preset="):
            return a.split("=", 1)[1]
    return "cpu"


_PROCESS_FIELDS = ("coordinator_address", "num_processes", "process_id")
"""Where this process sits in a multi-process run: its own, so a resumed run takes them from its command line."""

_RESUME_FLAGS = {"--resume", "--run-dir", "--run_dir", "--stop-after-seconds", "--stop_after_seconds",
                 "--stop-after-episodes", "--stop_after_episodes",
                 *(f"--{f}" for f in _PROCESS_FIELDS), *(f"--{f.replace('_', '-')}" for f in _PROCESS_FIELDS)}
"""The flags a resumed run takes from the command line; every other setting comes from its config.json."""


def _check_resumed_task(argv: list[str], given: RunConfig, saved: RunConfig, path: Path) -> set[str]:
    """The ``--env.*`` flags of a resumed run's command line, refused where one asks another value than the run
    was trained with (its config.json): a task changed halfway would make the run's numbers mean nothing."""
    flags = {a.split("=", 1)[0] for a in argv if a.startswith("--env.")}
    for flag in sorted(flags):
        name = flag.removeprefix("--env.").replace("-", "_")
        if getattr(given.env, name) != getattr(saved.env, name):
            raise SystemExit(f"error: --resume: {flag} {getattr(given.env, name)} differs from the env.{name} = "
                             f"{getattr(saved.env, name)} this run was trained with ({path}); a resumed run keeps its "
                             f"task: drop {flag}, or train a new run in another --run-dir.")
    return flags


def parse(variants: tuple[str, ...], argv: list[str] | None = None, description: str = "",
          family: tuple[str, ...] | None = None) -> RunConfig:
    """A RunConfig from the command line; the preset fills the defaults, flags override them.

    ``family``: the variants this entry point trains (``training.maddpg`` trains MADDPG, ``training.pwd``
    PwD-MARL and its ablations: ``training.variants.FAMILIES``); a new run asking ``--variants`` outside it is
    refused and pointed at ``training.compare``, which trains any of them side by side. None: every variant.
    """
    argv = sys.argv[1:] if argv is None else argv
    preset = _preset_from_argv(argv)
    if preset not in PRESETS:
        raise SystemExit(f"error: unknown --preset {preset!r}: choose from {', '.join(PRESETS)}.")
    protocol, learner = PRESETS[preset]
    default = RunConfig(preset=preset, variants=variants, protocol=protocol, learner=learner)
    module = main_module()  # usage lines say `python -m training.pwd`
    cfg = tyro.cli(RunConfig, default=default, args=argv, description=description,
                   prog=f"python -m {module}" if module else None)
    if family is not None and not cfg.resume:
        foreign = [v for v in cfg.variants if v not in family and v in VARIANTS]
        if foreign:
            raise SystemExit(
                f"error: --variants {' '.join(foreign)}: python -m {module or 'this entry point'} trains "
                f"{', '.join(family)}; to train {' '.join(foreign)} (alone or beside these) use "
                f"python -m training.compare --variants {' '.join(cfg.variants)}.")
    if cfg.resume:
        if cfg.run_dir is None:
            raise SystemExit("error: --resume needs --run-dir (the run folder to continue).")
        path = Path(cfg.run_dir) / "config.json"
        if not path.exists():
            checkpointed = (Path(cfg.run_dir) / "checkpoints" / "state.npz").exists()
            raise SystemExit(f"error: --resume: {path} does not exist; " + (
                "the folder holds a checkpoint: restore config.json (the run's settings) to continue it, or start a "
                "new run in another --run-dir." if checkpointed else "start the run without --resume."))
        try:
            record = read_config(cfg.run_dir)
            saved = config_from_json(record, str(path))
            arena = run_arena(Path(cfg.run_dir), record)
        except (FileNotFoundError, ValueError) as e:
            raise SystemExit(f"error: --resume: {e}") from None
        given_env = _check_resumed_task(argv, cfg, saved, path)
        cfg = dataclasses.replace(saved, arena=arena, resume=True, run_dir=cfg.run_dir,
                                  stop_after_seconds=cfg.stop_after_seconds, stop_after_episodes=cfg.stop_after_episodes,
                                  **{f: getattr(cfg, f) for f in _PROCESS_FIELDS})
        ignored = sorted({a.split("=", 1)[0] for a in argv if a.startswith("--")} - _RESUME_FLAGS - given_env)
        if ignored:
            print(f"--resume: {path} sets this run; ignoring {', '.join(ignored)} (only --run-dir, "
                  "--stop-after-seconds, --stop-after-episodes and the process options apply to a resumed run).",
                  file=sys.stderr)
    try:
        return cfg.validate(VARIANTS)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None


def program(cfg: RunConfig) -> Program:
    """The training program of ``cfg``, with every method's switches and the demonstrations' maker."""
    from training.demos import demo_buffer
    from training.live import LiveTensorBoard

    module = main_module()
    module = module if module is not None and module.startswith("training.") else "training.compare"
    return Program(cfg, VARIANTS, demos=demo_buffer, command=f"python -m {module}", live_log=LiveTensorBoard)


def train(prog: Program) -> dict:
    """Run ``prog``; a finished run then writes what comes after (:func:`after_run`). Returns the loop's results."""
    out = prog.run()
    if not out.get("stopped") and processes.writes():
        after_run(prog, out)
    return out


def after_run(prog: Program, results: dict) -> None:
    """What a finished run writes beside its numbers: episodes.rrd and curves.png (its TensorBoard events, if asked,
    the loop wrote as it went)."""
    record_episodes(prog, results["state"])
    plot_curves(prog.run_dir)


def record_episodes(prog: Program, ts) -> None:
    """episodes.rrd: the first ``protocol.record_episodes`` evaluation episodes of the program's first run, played
    by its final actors (the same layouts as the evaluation's: ``Program.eval_key``)."""
    n = prog.cfg.protocol.record_episodes
    if n == 0:
        return
    try:
        from viz.record import record_policy
    except ImportError as e:  # rerun-sdk is not installed on every machine (GPU machines)
        print(f"episodes.rrd not written ({e}); make it later with python -m viz.replay --source run "
              f"--path {prog.run_dir}", file=sys.stderr)
        return
    actor0, form0 = jax.tree.map(lambda x: x[0], (ts.nets.actor, ts.form))
    policy = prog.learner.policy_fn(actor0, form0 if prog.learner.traced_form else prog.learner.form)
    env = prog.env
    if isinstance(env, ArenaSetEnv):  # an arena set: its shapes differ per episode; the file shows its first arena's
        env = env.members[0]
        print(f"episodes.rrd: {n} episodes on {env.arena.name}, the set's first arena", file=sys.stderr)
    record_policy(env, policy, prog.eval_key(), n, prog.run_dir / "episodes.rrd", prog.learner.params)


def plot_curves(run_dir: Path) -> None:
    """curves.png: success rate and return of the exploring training episodes, per method (viz.plots)."""
    import matplotlib.pyplot as plt  # here, not at start-up: only a finished run draws

    from viz.plots import RunError, load_runs, plot

    try:
        fig = plot(load_runs([run_dir], "train"), ("charts/success_rate", "charts/episode_return"),
                   f"{run_dir.name}: exploring training episodes", bins=40, early=True)
    except RunError as e:  # e.g. no online episode ended: nothing to draw
        print(f"curves.png not written: {e}", file=sys.stderr)
        return
    fig.savefig(run_dir / "curves.png", dpi=100)
    plt.close(fig)


def main(variants: tuple[str, ...], description: str) -> dict:
    """Parse, train, and write what a finished run writes; a stopped run says how to continue it."""
    cfg = parse(variants, description=description, family=FAMILIES.get(main_module() or ""))
    compile_cache.enable()  # a command run again, or resumed, loads its programs instead of compiling them
    try:
        if cfg.tensorboard:  # refused now rather than after the first chunk
            from training.export import summary_writer

            summary_writer()
        prog = program(cfg)
        out = train(prog)
        if not out.get("stopped") and processes.writes():
            print(out["table"])
            print(f"run folder: {prog.run_dir} ({out['seconds']:.0f} s this call)")
    except (FileExistsError, FileNotFoundError, PermissionError, RunFolderError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    except KeyboardInterrupt:  # before the training loop, or a second Ctrl-C inside it
        raise SystemExit("interrupted: nothing written since the run's last checkpoint (if any).") from None
    if out.get("signal") is not None:
        raise SystemExit(128 + out["signal"])  # the shell's code for a command a signal ended
    return out
