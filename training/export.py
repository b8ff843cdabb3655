"""Training metrics where people look at them: TensorBoard event files and marl-eval's JSON.

A run folder, as training writes it, holds ``config.json`` (a dict with ``"algo"`` and ``"arena"``)
and ``metrics.jsonl``: one JSON object per line, ``"kind": "train"`` or ``"kind": "eval"``, each with
``"algo"``, ``"seed"``, ``"episodes"``, ``"env_steps"`` and metrics (``"eval/success_rate"``,
``"loss/critic"``, ...). Evaluation rows say when they were taken in ``"point"`` (``"pretrain"``,
``"episodes_<N>"``, ``"final"``). A run is one (algo, seed) pair: a program of several variants holds
several runs of each seed.

    python -m training.export tensorboard RUN_DIR
    python -m training.export marl-eval RUN_DIR [RUN_DIR ...] --out results.json

then ``tensorboard --logdir RUN_DIR/tensorboard`` (one TensorBoard run per algo and seed), or hand
``results.json`` to marl-eval's ``data_process_pipeline`` (and ``results-pretrain.json``, the evaluations after
pretraining of the methods that pretrain: :func:`marl_eval_data` says why they are apart).
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import tyro

from training.core import runfolder
from training.core.outputs import OutputError, output_path

AXES = ("seed", "episodes", "env_steps")
"""Row keys that place a row (its seed and step) rather than measure anything."""


class ExportError(ValueError):
    """A run folder or metrics file that cannot be exported, with one sentence saying why."""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def read_metrics(run_dir: str | os.PathLike) -> list[tuple[int, dict[str, Any]]]:
    """``(line number, row)`` for every non-blank line of ``run_dir/metrics.jsonl`` (or of
    ``metrics.jsonl.gz``, as a raw folder of ``results/`` keeps them).

    Raises :class:`ExportError` for a missing file, a line that is not a JSON object, or a row
    without an integer ``"seed"``, a ``"kind"`` and a numeric ``"env_steps"`` or ``"episodes"``.
    """
    try:
        path, numbered = runfolder.metrics_file(run_dir), runfolder.read_rows(run_dir)
    except runfolder.RunFolderError as e:
        raise ExportError(str(e)) from None
    for lineno, row in numbered:
        if not isinstance(row.get("seed"), int) or isinstance(row.get("seed"), bool) or "kind" not in row:
            raise ExportError(f"{path}, line {lineno}: every row needs an integer \"seed\" and a \"kind\".")
        if not (_is_number(row.get("env_steps")) or _is_number(row.get("episodes"))):
            raise ExportError(f"{path}, line {lineno}: the row has neither \"env_steps\" nor \"episodes\" "
                              "to place it on a step axis.")
    return numbered


def read_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``run_dir/config.json`` as a dict (``runfolder.read_config``), its errors as :class:`ExportError`."""
    try:
        return runfolder.read_config(run_dir)
    except runfolder.RunFolderError as e:
        raise ExportError(str(e)) from None


def _step(row: dict[str, Any]) -> int:
    return int(row["env_steps"] if _is_number(row.get("env_steps")) else row["episodes"])


def _scalars(row: dict[str, Any]) -> Iterable[tuple[str, float]]:
    for key, value in row.items():
        if isinstance(value, list) and value and all(_is_number(v) for v in value):
            value = sum(value) / len(value)
        if key in AXES or not _is_number(value):
            continue
        # Namespaced keys ("eval/...", "loss/...") are tags already; bare ones get their row's kind.
        yield (key if "/" in key else f"{row['kind']}/{key}"), float(value)


def _by_run(rows: list[tuple[int, dict]], config: dict, path) -> dict[tuple[str, int], list[tuple[int, dict]]]:
    """Rows grouped by run: (algo, seed), the algo from each row, else from config.json (older folders)."""
    groups: dict[tuple[str, int], list[tuple[int, dict]]] = {}
    for lineno, row in rows:
        algo = row.get("algo", config.get("algo"))
        if not isinstance(algo, str) or not algo:
            raise ExportError(f"{path}, line {lineno}: the row has no \"algo\", and config.json names none.")
        groups.setdefault((algo, row["seed"]), []).append((lineno, row))
    return groups


def write_tensorboard(run_dir: str | os.PathLike) -> Path:
    """Write ``run_dir/metrics.jsonl`` as TensorBoard event files; returns ``run_dir/tensorboard``.

    One TensorBoard run per run (``tensorboard/<algo>-seed<k>/``), so seeds and variants overlay on one
    chart. Every numeric key of a row except :data:`AXES` becomes a scalar (a list of numbers, e.g. one
    per evaluation episode, its mean): namespaced keys keep their name as tag (``eval/success_rate``),
    bare ones are prefixed with the row's kind (``train/sps``); strings and booleans are left out. The
    step is the row's ``env_steps``, or its ``episodes`` where it has none; pretraining rows (``"phase":
    "pretrain"``, before any env step) are tagged ``pretrain/<tag>`` on their ``pretrain_steps`` instead.
    Event files a previous export left in a run's folder are replaced, so exporting again after more
    training gives no duplicate points.
    """
    SummaryWriter = summary_writer()
    rows = read_metrics(run_dir)
    config = read_config(run_dir) if (Path(run_dir) / "config.json").is_file() else {}
    out = Path(run_dir) / "tensorboard"
    for (algo, seed), run_rows in _by_run(rows, config, runfolder.metrics_file(run_dir)).items():
        logdir = out / f"{algo}-seed{seed}"
        for old in logdir.glob("events.out.tfevents.*"):
            old.unlink()
        with SummaryWriter(str(logdir)) as writer:
            for _, row in run_rows:
                for tag, value, step in tensorboard_scalars(row):
                    writer.add_scalar(tag, value, step)
    return out


def tensorboard_scalars(row: dict[str, Any]) -> Iterable[tuple[str, float, int]]:
    """A metrics row's TensorBoard points, ``(tag, value, step)``, as :func:`write_tensorboard` describes them."""
    pretrain = row.get("phase") == "pretrain" and _is_number(row.get("pretrain_steps"))
    step = int(row["pretrain_steps"]) if pretrain else _step(row)
    for tag, value in _scalars(row):
        yield (f"pretrain/{tag}" if pretrain else tag), value, step


def summary_writer():
    """tensorboardX's SummaryWriter, or an :class:`ExportError` saying how to install it."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise ExportError("TensorBoard files need tensorboardX, which is not installed: "
                          "pip install 'mjflock[tensorboard]' (or pip install tensorboardX).") from None
    def unique(logdir: str, **kwargs):
        # tensorboardX names an event file by the second it was opened and the host: a second writer opened in the
        # same folder within that second (a resumed run's live log right after it rewrote the folder) would write
        # over the first one's file. A per-writer suffix keeps them apart, numbered so that names sort in the order
        # the files were opened.
        return SummaryWriter(logdir, filename_suffix=f".{os.getpid()}.{next(_WRITERS):06d}", **kwargs)

    return unique


_WRITERS = itertools.count()
"""Numbers the event files this process opens (:func:`summary_writer`)."""


def _marl_metrics(row: dict[str, Any], where: str) -> dict[str, list[float]]:
    metrics = {}
    for key, value in row.items():
        if not key.startswith("eval/"):
            continue
        values = value if isinstance(value, list) else [value]
        if not values or not all(_is_number(v) for v in values):
            raise ExportError(f"{where}: \"{key}\" must be a number or a list of numbers, got {value!r}.")
        metrics[key.removeprefix("eval/")] = [float(v) for v in values]
    return metrics


def _task_of(config: dict[str, Any], run_dir) -> str:
    arena = config.get("arena")
    if not isinstance(arena, str) or not arena:
        raise ExportError(f"{run_dir}/config.json names no \"arena\"; pass task_name (--task-name) instead.")
    return Path(arena).stem if arena.endswith(".xml") else arena


PRETRAIN_POINT = "pretrain"
"""The ``point`` of the evaluation taken after pretraining, before any environment step."""


def _points(rows: list[tuple[int, dict]]) -> tuple:
    return tuple(r.get("point") for _, r in rows)


def marl_eval_data(run_dirs: Sequence[str | os.PathLike], env_name: str = "mjflock", task_name: str | None = None
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The evaluation rows of run folders in marl-eval's raw-data layout: ``(online, pretrain)``.

    Layout: ``{env_name: {task: {algo: {"seed_<k>": {"step_<i>": {"step_count": env_steps, metric: [values]}, ...,
    "absolute_metrics": {metric: [values]}}}}}}``. The task is ``task_name``, or the arena in each run's config.json.
    ``online``: the steps are a run's ``"kind": "eval"`` rows in order of ``env_steps``, except the one taken after
    pretraining; ``absolute_metrics`` is its ``"point": "final"`` row, which every run needs. ``pretrain``: the runs
    that pretrain, each with that one row as ``step_0`` (``step_count`` 0) and as its absolute metrics; empty when
    no run pretrains.

    marl-eval reads the number of steps from the first run and indexes every other run by it, so every run must
    have the same steps, and step ``i`` must be the same point of the schedule in each. Methods that pretrain are
    evaluated once more than the others, at 0 environment steps; kept among the steps, it would give them one step
    more (marl-eval's ``create_matrices_for_rliable`` then fails on a missing ``step_<n>``) and shift each of their
    later evaluations by one against the others'. It measures the demonstrations' policy, which only they have, so
    it gets a file of its own, which marl-eval reads as it reads the main one. Runs whose schedules still differ
    (their ``point`` sequences) are refused with the two schedules named.

    Metric names lose their ``eval/`` prefix (``success_rate``, ``return``, ``flock_distance``, ``length``,
    ``force``), so marl-eval's ``metrics_to_normalize=["return"]`` applies; a metric holding a list (one value per
    episode) is kept as that list.
    """
    if not run_dirs:
        raise ExportError("export_marl_eval: pass at least one run folder.")
    online: dict[str, Any] = {env_name: {}}
    pretrain: dict[str, Any] = {env_name: {}}
    origin: dict[tuple, str] = {}
    schedule: tuple | None = None
    for run_dir in run_dirs:
        config = read_config(run_dir)
        task = task_name or _task_of(config, run_dir)
        evals = [(n, r) for n, r in read_metrics(run_dir) if r["kind"] == "eval"]
        path = runfolder.metrics_file(run_dir)
        if not evals:
            raise ExportError(f"{path} has no evaluation rows (\"kind\": \"eval\"): nothing to export.")
        for (algo, seed), rows in _by_run(evals, config, path).items():
            finals = [n for n, r in rows if r.get("point") == "final"]
            if not finals:
                raise ExportError(f"{path}: {algo} seed {seed} has no evaluation row with \"point\": \"final\", "
                                  "which marl-eval's absolute metrics need: export finished runs.")
            if len(finals) > 1:
                raise ExportError(f"{path}: {algo} seed {seed} has {len(finals)} evaluation rows with \"point\": "
                                  f"\"final\" (lines {finals}); keep one (a run folder holds each run once).")
            key = (task, algo, seed)
            if key in origin:
                raise ExportError(f"{algo} seed {seed} on {task} appears in both {origin[key]} and {run_dir}: "
                                  "pass each run once.")
            origin[key] = str(run_dir)
            for lineno, row in rows:
                if not _is_number(row.get("env_steps")):
                    raise ExportError(f"{path}, line {lineno}: evaluation rows need \"env_steps\" (marl-eval's step_count).")
            rows = sorted(rows, key=lambda nr: nr[1]["env_steps"])
            pre = [(n, r) for n, r in rows if r.get("point") == PRETRAIN_POINT]
            steps = [(n, r) for n, r in rows if r.get("point") != PRETRAIN_POINT]
            if schedule is None:
                schedule = (f"{algo} seed {seed} on {task}", _points(steps))
            elif _points(steps) != schedule[1]:
                raise ExportError(f"marl-eval needs every run to have the same evaluation steps: {schedule[0]} has "
                                  f"{list(schedule[1])}, {algo} seed {seed} on {task} ({path}) has "
                                  f"{list(_points(steps))}; export runs of one evaluation schedule together.")
            run: dict[str, Any] = {}
            for i, (lineno, row) in enumerate(steps):
                run[f"step_{i}"] = {"step_count": int(row["env_steps"]), **_marl_metrics(row, f"{path}, line {lineno}")}
            final = next(r for n, r in rows if n == finals[0])
            run["absolute_metrics"] = _marl_metrics(final, f"{path}, line {finals[0]}")
            online[env_name].setdefault(task, {}).setdefault(algo, {})[f"seed_{seed}"] = run
            if len(pre) > 1:
                raise ExportError(f"{path}: {algo} seed {seed} has {len(pre)} evaluation rows with \"point\": "
                                  f"\"{PRETRAIN_POINT}\" (lines {[n for n, _ in pre]}); keep one.")
            if pre:
                metrics = _marl_metrics(pre[0][1], f"{path}, line {pre[0][0]}")
                pretrain[env_name].setdefault(task, {}).setdefault(algo, {})[f"seed_{seed}"] = {
                    "step_0": {"step_count": int(pre[0][1]["env_steps"]), **metrics}, "absolute_metrics": metrics}
    return online, pretrain


def pretrain_path(out_path: str | os.PathLike) -> Path:
    """Where the post-pretraining evaluations go beside ``out_path``: ``results.json`` -> ``results-pretrain.json``."""
    out_path = Path(out_path)
    return out_path.with_name(f"{out_path.stem}-pretrain{out_path.suffix}")


def export_marl_eval(run_dirs: Sequence[str | os.PathLike], out_path: str | os.PathLike, env_name: str = "mjflock",
                     task_name: str | None = None, pretrain_out: str | os.PathLike | None = None
                     ) -> tuple[dict[str, Any], Path | None]:
    """Write :func:`marl_eval_data`'s online evaluations to ``out_path`` and, where some run pretrains, its
    post-pretraining evaluations to ``pretrain_out`` (default :func:`pretrain_path`).

    Returns the online dict and the pretraining file's path (None where no run pretrains and none was written)."""
    online, pretrain = marl_eval_data(run_dirs, env_name, task_name)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(online, indent=2) + "\n")
    if not pretrain[env_name]:
        return online, None
    pretrain_out = Path(pretrain_out or pretrain_path(out_path))
    pretrain_out.write_text(json.dumps(pretrain, indent=2) + "\n")
    return online, pretrain_out


def _cli_tensorboard(run_dir: tyro.conf.Positional[Path]) -> None:
    """Write RUN_DIR/tensorboard/<algo>-seed<k>/ event files from RUN_DIR/metrics.jsonl."""
    out = write_tensorboard(run_dir)
    print(f"wrote {out}; view it with: tensorboard --logdir {out}")


def _cli_marl_eval(run_dirs: tyro.conf.Positional[tuple[Path, ...]], out: Path, env_name: str = "mjflock",
                   task_name: str | None = None, pretrain_out: Path | None = None, overwrite: bool = False) -> None:
    """Write the evaluation rows of one or more run folders as marl-eval's raw-data JSON.

    Args:
        run_dirs: run folders, each with config.json and metrics.jsonl.
        out: the JSON file to write: every run's evaluations during online training, the same steps for all.
        env_name: the environment level of the layout.
        task_name: the task level; by default each run's arena.
        pretrain_out: where the evaluations after pretraining go, where some run pretrains (default: beside --out,
            OUT-pretrain.json).
        overwrite: replace --out (and the pretraining file) if they exist (otherwise an existing file is refused).
    """
    out = output_path(out, overwrite, (".json",))
    pretrain_out = output_path(pretrain_out or pretrain_path(out), overwrite, (".json",))
    data, pretrained = export_marl_eval(run_dirs, out, env_name, task_name, pretrain_out)
    runs = sum(len(seeds) for algos in data[env_name].values() for seeds in algos.values())
    print(f"wrote {out}: {runs} runs (task, algorithm, seed) from {len(run_dirs)} run folder(s)")
    if pretrained is not None:
        print(f"wrote {pretrained}: the evaluations after pretraining, of the runs that pretrain")


def main(args: Sequence[str] | None = None) -> None:
    """The command line: ``tensorboard RUN_DIR`` or ``marl-eval RUN_DIR [RUN_DIR ...] --out FILE``."""
    try:
        tyro.extras.subcommand_cli_from_dict({"tensorboard": _cli_tensorboard, "marl-eval": _cli_marl_eval},
                                             prog="python -m training.export", args=args)
    except (ExportError, OutputError) as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
