"""The command line every algorithm shares: ``python -m training.<algo> [--preset cpu|paper|smoke] ...``."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import tyro

from training.core.runner import PRESETS, Program, RunConfig, config_from_json


def _preset_from_argv(argv: list[str]) -> str:
    for i, a in enumerate(argv):
        if a == "--preset" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--preset="):
            return a.split("=", 1)[1]
    return "cpu"


def parse(variants: tuple[str, ...], argv: list[str] | None = None, description: str = "") -> RunConfig:
    """A RunConfig from the command line; the preset fills the defaults, flags override them."""
    argv = sys.argv[1:] if argv is None else argv
    preset = _preset_from_argv(argv)
    if preset not in PRESETS:
        raise SystemExit(f"error: unknown --preset {preset!r}: choose from {', '.join(PRESETS)}.")
    protocol, learner = PRESETS[preset]
    default = RunConfig(preset=preset, variants=variants, protocol=protocol, learner=learner)
    cfg = tyro.cli(RunConfig, default=default, args=argv, description=description)
    if cfg.resume:
        if cfg.run_dir is None:
            raise SystemExit("error: --resume needs --run-dir (the run folder to continue).")
        path = Path(cfg.run_dir) / "config.json"
        if not path.exists():
            raise SystemExit(f"error: --resume: {path} does not exist; start the run without --resume.")
        saved = config_from_json(json.loads(path.read_text()))
        cfg = dataclasses.replace(saved, resume=True, run_dir=cfg.run_dir, stop_after_seconds=cfg.stop_after_seconds)
    try:
        return cfg.validate()
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None


def main(variants: tuple[str, ...], description: str) -> dict:
    cfg = parse(variants, description=description)
    try:
        return Program(cfg).run()
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
