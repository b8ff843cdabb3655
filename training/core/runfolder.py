"""A run folder's ``config.json``, read once for every command that takes a run folder.

Training writes it when a run starts; ``--resume``, ``load_policy`` (and ``viz.replay --source run``),
``viz.plots`` and ``training.export`` read it. A file that is missing, not JSON or not a JSON object
gets one sentence naming the file and what to do; nothing in the folder is changed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


class RunFolderError(ValueError):
    """A run folder whose config.json cannot be read, with one sentence saying why."""


def read_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``run_dir/config.json`` as a dict; :class:`RunFolderError` if it is missing, not JSON or not an object."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise RunFolderError(f"{run_dir} has no config.json: pass a run folder that training wrote.")
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f" ({e.msg} at line {e.lineno})" if isinstance(e, json.JSONDecodeError) else ""
        raise RunFolderError(f"{path} is not valid JSON{where}: it is the run's settings, written when the run "
                             "started; restore it (it is small: a copy or a version control history has it).") from None
    if not isinstance(config, dict):
        raise RunFolderError(f"{path}: expected a JSON object of the run's settings, got {type(config).__name__}.")
    return config
