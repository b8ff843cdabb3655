"""A run folder's ``config.json``, read once for every command that takes a run folder.

Training writes it when a run starts; ``--resume``, ``load_policy`` (and ``viz.replay --source run``),
``viz.plots`` and ``training.export`` read it. A file that is missing, not JSON or not a JSON object
gets one sentence naming the file and what to do; nothing in the folder is changed. Its rows are
``metrics.jsonl`` in a run folder and ``metrics.jsonl.gz`` in a raw folder of ``results/``: every reader
takes either (``metrics_file``, ``read_metrics_text``).
"""

from __future__ import annotations

import gzip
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


METRICS = "metrics.jsonl"
"""The rows training appends as it goes: one JSON object per line."""

METRICS_GZ = METRICS + ".gz"
"""The same rows gzip-compressed, as ``results/raw/`` keeps them (a sixth of the bytes; ``zcat`` reads it,
and so do ``pandas.read_json(path, lines=True)`` and every reader here)."""


def metrics_file(run_dir: str | os.PathLike) -> Path | None:
    """``run_dir``'s rows: ``metrics.jsonl``, else ``metrics.jsonl.gz``, else None.

    :class:`RunFolderError` if it holds both: which is the record would be a guess.
    """
    plain, packed = Path(run_dir) / METRICS, Path(run_dir) / METRICS_GZ
    if plain.is_file() and packed.is_file():
        raise RunFolderError(f"{run_dir} holds both {METRICS} and {METRICS_GZ}: keep the one that is the record "
                             f"(training writes {METRICS}; results/raw/ keeps {METRICS_GZ}) and move the other away.")
    return plain if plain.is_file() else packed if packed.is_file() else None


def read_metrics_text(path: str | os.PathLike) -> str:
    """The text of a ``metrics.jsonl`` or a ``metrics.jsonl.gz``; :class:`RunFolderError` for a broken archive."""
    path = Path(path)
    if path.suffix != ".gz":
        return path.read_text()
    try:
        return gzip.decompress(path.read_bytes()).decode()
    except (OSError, EOFError, UnicodeDecodeError) as e:
        raise RunFolderError(f"{path} is not a whole gzip file of text ({e}): restore it from version control, "
                             "or collect its runs again.") from None


def write_metrics_gz(folder: str | os.PathLike, text: str) -> Path:
    """``text`` as ``folder/metrics.jsonl.gz``, written through a temporary file and a rename (a cut-off
    command leaves the old file whole), with no time stamp inside, so the same rows give the same bytes."""
    path = Path(folder) / METRICS_GZ
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(gzip.compress(text.encode(), compresslevel=9, mtime=0))
    os.replace(tmp, path)
    return path
