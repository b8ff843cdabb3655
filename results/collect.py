"""Copy a finished run folder's raw numbers into ``results/raw/<name>/``, beside the seeds already there.

    python results/collect.py runs/paper-cpu-svl-s0 paper_svl            # a new raw folder, or one more seed
    python results/collect.py runs/paper-cpu-svl-s1 paper_svl            # its rows after seed 0's, config_s1.json, ...
    python results/collect.py runs/paper-cpu-svl-s0 paper_svl --replace  # the same runs again (after a resume)
    python results/collect.py runs/diag-x paper_x --part-way             # a run that has not finished yet

``results/build.py`` pools the runs of one raw folder by their rows' (method, seed), so a folder holds
every seed of one protocol: the first run's ``config.json``, ``eval.json`` and ``results.md`` as they
are, each later run's as ``config_<suffix>.json``, ... (suffix ``s<seed>``, with the methods first where
they are not the folder's), and every run's rows in one ``metrics.jsonl.gz`` (gzip: ``zcat`` reads it).
This refuses, with one sentence and nothing written: a run whose protocol, learner or arena differs from
the folder's (their numbers do not pool); runs already in the folder, unless ``--replace`` (which swaps
their rows and files for the run folder's, and removes those of their files the run folder no longer
has, such as a finished run's ``eval.json`` when a part-way run replaces it); a run without
``results.md`` (not finished), unless ``--part-way``. Then run ``python results/build.py``. """

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]

from study import RAW_FILES  # noqa: E402

from training.core.runfolder import (  # noqa: E402
    METRICS,
    RunFolderError,
    metrics_file,
    portable_config,
    read_config,
    write_metrics_gz,
)
from training.export import ExportError, read_metrics  # noqa: E402

FILES = tuple(f for f in RAW_FILES if f != METRICS)
"""Each run's files beside its rows (``metrics.jsonl.gz``, which the folder's runs share)."""

UNPOOLED = {"checkpoint_seconds", "record_episodes"}
"""Protocol settings that do not change a run's numbers: runs that differ only in them pool."""


class CollectError(ValueError):
    """A run that cannot go into the raw folder, with one sentence saying why and what to do."""


def settings(config: dict, where: Path) -> dict:
    """What must match for two runs to pool: the resolved protocol and learner, and the arena's hash."""
    from training.core.config import config_from_json

    try:
        cfg = config_from_json(config, str(where))
    except ValueError as e:
        raise CollectError(str(e)) from None
    protocol = {k: v for k, v in dataclasses.asdict(cfg.protocol).items() if k not in UNPOOLED}
    learner = dataclasses.asdict(cfg.learner)
    return {**{f"protocol.{k}": v for k, v in protocol.items()}, **{f"learner.{k}": v for k, v in learner.items()},
            "arena_sha256": config.get("arena_sha256")}


def _runs(config: dict) -> list[tuple[str, int]]:
    """The (method, seed) pairs a run folder trained."""
    seed, n = int(config.get("seed", 0)), int(config.get("num_seeds", 1))
    return [(v, seed + s) for v in config.get("variants", []) for s in range(n)]


def _metrics(folder: Path) -> Path | None:
    """``folder``'s metrics file (``metrics.jsonl`` or ``metrics.jsonl.gz``), or None; :class:`CollectError` if both."""
    try:
        return metrics_file(folder)
    except RunFolderError as e:
        raise CollectError(str(e)) from None


def _rows(folder: Path) -> list[dict]:
    """Every row of ``folder/metrics.jsonl`` (``training.export.read_metrics``: each a JSON object with a seed)."""
    try:
        return [row for _, row in read_metrics(folder)]
    except ExportError as e:
        raise CollectError(str(e)) from None


def _write(path: Path, text: str) -> None:
    """Write through a temporary file and a rename, so a cut-off command leaves the old file whole."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _suffix(run: dict, base: dict) -> str:
    """The file suffix of a run's config, eval and results in a folder whose first run's config is ``base``."""
    variants, seed = list(run.get("variants", [])), int(run.get("seed", 0))
    if variants != list(base.get("variants", [])):
        return f"_{'_'.join(variants)}_s{seed}"
    first = seed == int(base.get("seed", 0)) and run.get("num_seeds", 1) == base.get("num_seeds", 1)
    return "" if first else f"_s{seed}"


def collect(run_dir: Path, dest: Path, replace: bool = False, part_way: bool = False) -> str:
    """Copy ``run_dir``'s raw numbers into ``dest``; what was done, in one line. :class:`CollectError` if refused."""
    try:
        run = read_config(run_dir)
    except RunFolderError as e:
        raise CollectError(str(e)) from None
    if _metrics(run_dir) is None:
        raise CollectError(f"{run_dir} has no metrics.jsonl: it has not trained yet; collect it once it has.")
    if not (run_dir / "results.md").is_file() and not part_way:
        raise CollectError(f"{run_dir} has not finished (no results.md): resume it to the end "
                           f"(python -m training.compare --resume --run-dir {run_dir}), or pass --part-way to "
                           "copy what it has so far.")
    new_rows = _rows(run_dir)
    pairs = set(_runs(run))
    if not dest.joinpath("config.json").is_file():
        if _metrics(dest) is not None:
            raise CollectError(f"{dest} holds rows ({_metrics(dest).name}) but no config.json: restore its config.json "
                               "(version control has it), or collect into a new raw folder.")
        dest.mkdir(parents=True, exist_ok=True)
        suffix, kept = "", []
    else:
        try:
            base = read_config(dest)
        except RunFolderError as e:
            raise CollectError(str(e)) from None
        mine, theirs = settings(run, run_dir / "config.json"), settings(base, dest / "config.json")
        differ = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
        if differ:
            raise CollectError(f"{run_dir} ran another protocol than {dest}'s runs ({', '.join(differ)} differ): "
                               "their numbers do not pool; collect it into a raw folder of its own.")
        kept = _rows(dest) if _metrics(dest) is not None else []
        there = sorted({(r.get("algo"), r.get("seed")) for r in kept} & pairs)
        if there and not replace:
            named = ", ".join(f"{a} seed {s}" for a, s in there)
            raise CollectError(f"{dest} already holds {named}: pass --replace to swap those rows and files for "
                               f"{run_dir}'s (after a resume, say), or collect another seed.")
        kept = [r for r in kept if (r.get("algo"), r.get("seed")) not in pairs]
        suffix = _suffix(run, base)
    lines = "".join(json.dumps(r) + "\n" for r in kept + new_rows)
    dropped = []
    for name in FILES:
        stem, ext = name.rsplit(".", 1)
        target = dest / f"{stem}{suffix}.{ext}"
        if (run_dir / name).is_file():
            text = (run_dir / name).read_text()
            _write(target, portable_config(text) if name == "config.json" else text)
        elif replace and target.is_file():  # with --replace: the run's older file (a later state of it) would mislead
            target.unlink()
            dropped.append(target.name)
    write_metrics_gz(dest, lines)
    (dest / METRICS).unlink(missing_ok=True)  # a folder from before the rows were kept compressed
    done = max((r.get("episodes", 0) for r in new_rows if r.get("kind") == "train"), default=0)
    state = "finished" if (run_dir / "results.md").is_file() else f"part-way, {done:,} episodes"
    return (f"{run_dir} ({', '.join(f'{a} seed {s}' for a, s in sorted(pairs))}; {state}) -> {dest}"
            f"{f' as *{suffix}.*' if suffix else ''}; {len(new_rows)} rows beside {len(kept)}"
            f"{'; removed its older ' + ', '.join(dropped) + ' (the run folder has none now)' if dropped else ''}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a run folder training wrote (runs/...)")
    ap.add_argument("name", help="the raw folder's name: results/raw/<name>/")
    ap.add_argument("--replace", action="store_true", help="swap the rows and files of runs the folder already holds")
    ap.add_argument("--part-way", action="store_true", help="copy a run that has not finished (no results.md) yet")
    ap.add_argument("--raw-dir", type=Path, default=HERE / "raw", help="where the raw folders are (results/raw)")
    args = ap.parse_args(argv)
    if not args.name or "/" in args.name or args.name.startswith("."):
        ap.error(f"name {args.name!r} must be one folder name, e.g. paper_svl.")
    try:
        print(collect(args.run_dir, args.raw_dir / args.name, args.replace, args.part_way))
    except CollectError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print("now rebuild the tables and figures: python results/build.py")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
