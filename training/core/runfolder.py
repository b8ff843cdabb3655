"""The run folder: where a program keeps its settings, its rows, its summaries and its checkpoints.

    config.json      the resolved configuration (``training.core.config``), written when the run starts
    metrics.jsonl    one JSON object per line: "kind" train|eval, "algo", "seed", "episodes", ...; train rows
                     also "wall_s", the seconds since the command started, and "run_s", the seconds of every
                     command of the run so far (each resumed one counted from its checkpoint)
    eval.json        every evaluation, per run, and the table's numbers (mean, 95% bootstrap CI)
    results.md       the results table that is printed at the end
    curves.png       success rate and return of the exploring training episodes against episodes, per method
    checkpoints/     state.npz, the latest checkpoint (replaced atomically)
    episodes.rrd     the first evaluation episodes of the first run, for the rerun viewer

Training writes it; ``--resume``, ``load_policy`` (and ``viz.replay --source run``), ``viz.plots`` and
``training.export`` read it, through this module alone. A file that is missing, not JSON or not a JSON object
gets one sentence naming the file and what to do; nothing in the folder is changed. Its rows are
``metrics.jsonl`` in a run folder and ``metrics.jsonl.gz`` in a raw folder of ``results/``: every reader
takes either (``metrics_file``, ``read_rows``).
"""

from __future__ import annotations

import gzip
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from training.core.stats import summary_cell, summary_stats

EVAL_METRICS = ("success_rate", "return", "flock_distance", "length", "force")
"""Evaluation metrics, named as in the paper's tables (means over episodes): ``eval/<metric>`` in the rows."""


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


def read_rows(run_dir: str | os.PathLike) -> list[tuple[int, dict[str, Any]]]:
    """``(line number, row)`` for every non-blank line of the folder's rows (``metrics.jsonl``, or the
    ``metrics.jsonl.gz`` of a raw folder); :class:`RunFolderError` for a missing file or a line that is not a JSON
    object. The one reader of rows: plots, exports and results read them through it."""
    path = metrics_file(run_dir)
    if path is None:
        raise RunFolderError(f"{run_dir} has no {METRICS}: pass a run folder that training wrote "
                             "(it holds config.json and metrics.jsonl).")
    rows = []
    for lineno, line in enumerate(read_metrics_text(path).splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise RunFolderError(f"{path}, line {lineno}: not valid JSON ({e.msg}); repair or delete that line.") from None
        if not isinstance(row, dict):
            raise RunFolderError(f"{path}, line {lineno}: expected a JSON object, got {type(row).__name__}.")
        rows.append((lineno, row))
    return rows


def run_seconds(run_dir: str | os.PathLike) -> float:
    """The seconds of every command of the folder's run so far: its rows' largest ``run_s`` (compiles and
    evaluations included; 0 before its first train row)."""
    return max((row.get("run_s", 0.0) for _, row in read_rows(run_dir)), default=0.0)


def append_rows(run_dir: str | os.PathLike, rows: list[dict]) -> None:
    """Append rows to ``run_dir/metrics.jsonl``, one JSON object per line (the one writer of rows)."""
    with open(Path(run_dir) / METRICS, "a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")


def number(value) -> float | None:
    """A metric as metrics.jsonl keeps it: a float, or None (JSON's null) where it is not finite."""
    value = float(value)
    return value if np.isfinite(value) else None


def portable_config(text: str) -> str:
    """A config.json's text without the paths of the machine it ran on, for keeping with results: ``run_dir`` as
    ``runs/<its name>`` and no ``arena_path`` (the arena is named by ``arena`` and its ``arena_sha256``)."""
    record = json.loads(text)
    if isinstance(record, dict):
        if record.get("run_dir"):
            record["run_dir"] = f"runs/{Path(record['run_dir']).name}"
        if record.get("arena_path"):
            record["arena_path"] = None
    return json.dumps(record, indent=2) + "\n"


# ------------------------------------------------------------------------------------------------- the folder
def default_run_dir(variants, preset: str) -> Path:
    """``runs/<variants>-<preset>-<time>``: where a run goes without ``--run-dir``."""
    return Path("runs") / f"{'+'.join(variants)}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_folder(run_dir: Path, resume: bool) -> Path:
    """The run folder, checked but not made: a new run needs an empty or absent one, ``--resume`` one with a
    config.json (and, past its first checkpoint, its rows)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise FileExistsError(f"--run-dir {run_dir} is a file, not a folder; choose another --run-dir.")
    config, checkpoints = run_dir / "config.json", run_dir / "checkpoints" / "state.npz"
    if checkpoints.exists() and not config.exists():
        raise FileNotFoundError(f"{run_dir} holds a checkpoint but no config.json (the run's settings): restore "
                                "config.json to continue the run with --resume, or start a new run in another --run-dir.")
    if resume:
        if not config.exists():
            raise FileNotFoundError(f"--resume: {run_dir} holds no config.json; start it without --resume.")
        if checkpoints.exists() and not (run_dir / METRICS).exists():
            raise FileNotFoundError(f"--resume: {run_dir} has a checkpoint but no {METRICS} (the rows the run wrote "
                                    f"up to it): restore {METRICS} to continue, or start the run again in another "
                                    "--run-dir.")
    elif run_dir.exists() and any(run_dir.iterdir()):
        raise FileExistsError(f"run folder {run_dir} already exists; pass --resume to continue it or choose another "
                              "--run-dir.")
    return run_dir


def check_writable(folder: Path) -> None:
    """Refuse, before any training, a folder the run could not write its checkpoints or rows into."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise PermissionError(f"{folder} cannot be written ({e.strerror}): the run keeps its checkpoints and rows "
                              "there; make it writable, or choose another --run-dir.") from None


def make_folder(run_dir: Path, record: dict) -> None:
    """A new run folder with its config.json (``record``), checked writable, its checkpoints/ folder too."""
    check_writable(run_dir)
    (run_dir / "config.json").write_text(json.dumps(record, indent=2))
    check_writable(run_dir / "checkpoints")


def run_arena(run_dir: Path, record: dict) -> str:
    """The arena to rebuild a run folder's env from (``record``: its config.json).

    The arena as the run was given it, if that is a name ``mjflock.make`` knows or a file found from the
    folder the command runs in; else, for a relative path given in another folder, the file's absolute
    path recorded when the run started (``arena_path``). :func:`check_arena` then checks its sha256.
    """
    import mjflock  # here: the readers of rows and summaries need no simulator

    given = str(record.get("arena", "flocking"))
    known = lambda a: a in mjflock.registered() or Path(a).is_file()  # noqa: E731
    if all(known(a) for a in (mjflock.arena_members(given) or [given])):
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


# ------------------------------------------------------------------------------------------------- summaries
def summarize(run_dir: Path, evals: list[dict], write: bool = True) -> dict:
    """Mean and 95% bootstrap CI over seeds per (variant, evaluation point); writes eval.json and results.md
    (unless not ``write``: a process of a multi-process run other than the one that writes)."""
    table = {}
    for row in evals:
        table.setdefault((row["algo"], row["point"]), []).append(row)
    out = []
    for (algo, point), rows in table.items():
        entry = {"algo": algo, "point": point, "seeds": [r["seed"] for r in rows],
                 "episodes": [r["episodes"] for r in rows]}
        for m in EVAL_METRICS:
            entry[m] = summary_stats([r[f"eval/{m}"] for r in rows])
            if entry[m]["mean"] is None:  # not finite (written as null): a run that diverged
                broken = [r["seed"] for r in rows if r[f"eval/{m}"] is None]
                print(f"warning: {algo} at {point}: eval/{m} is not finite for seed(s) {broken} (diverged?); "
                      "its mean and interval are left empty", file=sys.stderr)
        out.append(entry)
    lines = [f"| algorithm | point | seeds | {' | '.join(EVAL_METRICS)} |", "|" + " --- |" * (3 + len(EVAL_METRICS))]
    for e in out:
        cells = [summary_cell(e[m]) for m in EVAL_METRICS]
        lines.append(f"| {e['algo']} | {e['point']} | {len(e['seeds'])} | {' | '.join(cells)} |")
    lines.append("\nEach cell: the mean over seeds [its 95% percentile bootstrap interval]; one seed, its number "
                 "alone. With few seeds the interval is narrower than 95% coverage (two seeds: their range).")
    text = "\n".join(lines)
    if not write:
        return {"table": text, "entries": out, "run_dir": str(run_dir)}
    (run_dir / "eval.json").write_text(json.dumps({"evaluations": evals, "table": out}, indent=2))
    (run_dir / "results.md").write_text(text + "\n")
    return {"table": text, "entries": out, "run_dir": str(run_dir)}
