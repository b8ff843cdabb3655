"""The command line every algorithm shares: ``python -m training.<algo> [--preset cpu|paper|smoke] ...``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import tyro

from mjflock import compile_cache
from training.core.runfolder import read_config
from training.core.runner import PRESETS, Program, RunConfig, config_from_json, main_module, run_arena


def _preset_from_argv(argv: list[str]) -> str:
    for i, a in enumerate(argv):
        if a == "--preset" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--preset="):
            return a.split("=", 1)[1]
    return "cpu"


_RESUME_FLAGS = {"--resume", "--run-dir", "--run_dir", "--stop-after-seconds", "--stop_after_seconds",
                 "--stop-after-episodes", "--stop_after_episodes"}
"""The flags a resumed run takes from the command line; every other setting comes from its config.json."""


def parse(variants: tuple[str, ...], argv: list[str] | None = None, description: str = "",
          family: tuple[str, ...] | None = None) -> RunConfig:
    """A RunConfig from the command line; the preset fills the defaults, flags override them.

    ``family``: the variants this entry point trains (``training.maddpg`` trains MADDPG, ``training.pwd``
    PwD-MARL and its ablations); a new run asking ``--variants`` outside it is refused and pointed at
    ``training.compare``, which trains any of them side by side. None: every variant.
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
        from training.variants import VARIANTS  # a name no entry point knows is validate()'s to refuse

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
            raise SystemExit(f"error: --resume: {path} does not exist; start the run without --resume.")
        try:
            record = read_config(cfg.run_dir)
            saved = config_from_json(record, str(path))
            arena = run_arena(Path(cfg.run_dir), record)
        except (FileNotFoundError, ValueError) as e:
            raise SystemExit(f"error: --resume: {e}") from None
        cfg = dataclasses.replace(saved, arena=arena, resume=True, run_dir=cfg.run_dir,
                                  stop_after_seconds=cfg.stop_after_seconds, stop_after_episodes=cfg.stop_after_episodes)
        ignored = sorted({a.split("=", 1)[0] for a in argv if a.startswith("--")} - _RESUME_FLAGS)
        if ignored:
            print(f"--resume: {path} sets this run; ignoring {', '.join(ignored)} (only --run-dir, "
                  "--stop-after-seconds and --stop-after-episodes apply to a resumed run).", file=sys.stderr)
    try:
        return cfg.validate()
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None


def main(variants: tuple[str, ...], description: str, family: tuple[str, ...] | None = None) -> dict:
    cfg = parse(variants, description=description, family=family)
    compile_cache.enable()  # a command run again, or resumed, loads its programs instead of compiling them
    try:
        out = Program(cfg).run()
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    except KeyboardInterrupt:  # before the training loop, or a second Ctrl-C inside it
        raise SystemExit("interrupted: nothing written since the run's last checkpoint (if any).") from None
    if out.get("signal") is not None:
        raise SystemExit(128 + out["signal"])  # the shell's code for a command a signal ended
    return out
