"""Learning curves from run folders, one figure comparing algorithms (the paper's Fig. 3-6).

    python -m viz.plots runs/A runs/B ... --out fig.png

A run folder is what training writes: ``config.json`` (with the ``"algo"`` name) and ``metrics.jsonl``,
one JSON object per line. Rows with ``"kind": "eval"`` are plotted by default: ``"episodes"``
(training episodes so far) on x, and ``"eval/success_rate"`` (fifth-root y axis) and ``"eval/return"``
(symlog y axis), or any ``eval/...`` metrics asked for. Rows are grouped by ``"algo"`` (a row without
one takes the folder's ``config.json`` algo); every (folder, ``"seed"``) pair is one seed. Each curve
is the mean over seeds at each evaluation point, shaded by the 95% percentile bootstrap interval of
that mean that the results tables give (``training.core.stats.bootstrap_ci``; with few seeds it covers
less than 95%; no shading where only one seed was evaluated). Evaluation
rows that name their ``"point"`` (``"pretrain"``, ``"episodes_6000"``, ...) are grouped by it and
placed at the seeds' mean episode count: runs with several envs reach a point a few episodes apart.

Training curves (the paper's figures plot success during training)::

    python -m viz.plots runs/A --kind train --bins 40 --metrics charts/success_rate charts/episode_return

plot the ``"kind": "train"`` rows of the online phase, each seed averaged within ``--bins`` equal
spans of training episodes first, then across seeds; a curve ends where its shortest seed does.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path
from typing import Annotated, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator  # noqa: E402

from training.core.outputs import OutputError, output_path  # noqa: E402
from training.core.runfolder import RunFolderError, metrics_file, read_config, read_rows  # noqa: E402
from training.core.stats import bootstrap_ci  # noqa: E402

SCALES = {"eval/success_rate": "fifth-root", "eval/return": "symlog", "charts/success_rate": "fifth-root",
          "charts/episode_return": "symlog"}
"""y-axis scale of each metric (the paper's); other metrics are plotted on a linear axis."""

_FIFTH_ROOT_TICKS = [0, 0.001, 0.01, 0.05, 0.2, 0.4, 0.6, 0.8, 1.0]


class RunError(ValueError):
    """A run folder that cannot be plotted."""


class NoRowsYet(RunError):
    """Run folders that hold no rows of the asked kind yet (or no metrics.jsonl): nothing wrong, nothing to plot."""


SYMLOG_TICKS = sorted({0.0, -0.2, 0.2, -0.5, 0.5} | {sign * m * 10.0 ** k for sign in (-1, 1) for m in (1, 2, 5)
                                                     for k in range(7)})
"""The symlog axis' ticks (linear within +-1): round numbers that stay apart on it; matplotlib draws those in view."""

LABELS = {"eval/success_rate": "success rate (noise-free evaluation)", "eval/return": "return (noise-free evaluation)",
          "eval/flock_distance": "distance to the flock centre (evaluation)", "eval/length": "episode length (evaluation)",
          "eval/force": "force per episode (evaluation)", "charts/success_rate": "success rate (exploring episodes)",
          "charts/episode_return": "return (exploring episodes)", "charts/episode_length": "episode length (exploring)"}
"""Each metric's axis label, in words."""

METHODS = {"pwd": "PwD-MARL", "maddpg": "MADDPG", "svl": "SVL-MARL", "marlwd": "MARLwD", "pwd_no_bc": "PwD no BC",
           "pwd_no_rl": "PwD no RL", "pwd_no_overfitting": "PwD no overfitting", "pwd_online_bc": "PwD + online BC"}
"""Each method's name in a legend (a run label's ``[form]`` is kept after it)."""


def method_name(label: str) -> str:
    """``pwd[noise=ou]`` -> ``PwD-MARL [noise=ou]``: a run label as a legend shows it."""
    method, _, form = label.partition("[")
    return METHODS.get(method, method) + (f" [{form}" if form else "")


DEFAULT_METRICS = {"eval": ("eval/success_rate", "eval/return"),
                   "train": ("charts/success_rate", "charts/episode_return")}
"""What ``--metrics`` plots when not given, by ``--kind``."""


@dataclasses.dataclass(frozen=True)
class Args:
    runs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """Run folders (each with metrics.jsonl); curves are grouped by algorithm across all of them."""
    out: Path = Path("learning_curves.png")
    """Figure file to write: .png, or any format matplotlib writes (.pdf, .svg, ...); no suffix: .png."""
    overwrite: bool = False
    """Replace --out if it exists (otherwise an existing file is refused)."""
    metrics: tuple[str, ...] | None = None
    """Metrics to plot, one panel each (default: success rate and return, eval/... or charts/... by --kind)."""
    kind: Literal["eval", "train"] = "eval"
    """Which rows: evaluations, or the training rows of the online phase (then give charts/... metrics)."""
    bins: int | None = None
    """Average each seed's rows within this many equal spans of training episodes (for --kind train)."""
    title: str = ""
    """Figure title (none if empty)."""
    dpi: int = 100


def load_runs(runs, kind: str = "eval") -> list[dict]:
    """Every ``kind`` row of the run folders, each with ``"algo"`` and ``"run"`` (its folder) set.

    ``kind`` is ``"eval"`` (evaluations) or ``"train"`` (training rows of the online phase; pretraining
    rows are left out). A folder's rows are its ``metrics.jsonl``, or ``metrics.jsonl.gz`` (``results/raw/``).
    Raises :class:`NoRowsYet` (a :class:`RunError`) for a folder without ``metrics.jsonl``
    or without rows of ``kind``, and :class:`RunError` for a line that is
    not JSON, or a row without an algorithm, seed or episode count.
    """
    if kind not in ("eval", "train"):
        raise RunError(f"kind must be 'eval' or 'train', not {kind!r}.")
    what = "evaluation" if kind == "eval" else "training"
    rows = []
    for run in map(Path, runs):
        try:
            metrics = metrics_file(run)
            if metrics is None:
                raise NoRowsYet(f"run folder '{run}' has no metrics.jsonl; give folders that training wrote "
                                "(each holds config.json and metrics.jsonl).")
            default_algo = read_config(run).get("algo") if (run / "config.json").is_file() else None
            numbered = read_rows(run)
        except RunFolderError as e:
            raise RunError(str(e)) from None
        for number, row in numbered:
            if row.get("kind") != kind or (kind == "train" and row.get("phase", "online") != "online"):
                continue
            row.setdefault("algo", default_algo)
            missing = [k for k in ("algo", "seed", "episodes") if row.get(k) is None]
            if missing:
                raise RunError(f"{metrics}, line {number}: {what} row without {', '.join(missing)}; "
                               f"training writes algo, seed and episodes in every {kind} row.")
            rows.append(dict(row, run=str(run)))
    if not rows:
        hint = "has training evaluated yet?" if kind == "eval" else "has the online phase started yet?"
        raise NoRowsYet(f"no {what} rows (\"kind\": \"{kind}\") in {', '.join(map(str, runs))}; {hint}")
    return rows


def interval(values) -> tuple[float, float, float]:
    """Mean of ``values`` (one per seed) and the ends of its 95% bootstrap interval (NaN for one seed)."""
    values = np.asarray(values, float)
    if len(values) < 2:
        return float(values.mean()), float("nan"), float("nan")
    return (float(values.mean()), *bootstrap_ci(values))


def curves(rows: list[dict], metric: str, bins: int | None = None, log_bins: bool = False) -> dict[str, np.ndarray]:
    """Per algorithm, an array (P, 5) of episodes, mean, interval low, interval high, number of seeds.

    Without ``bins``, a point is an evaluation point: rows that name their ``"point"`` are grouped by
    it (at the mean of their episode counts), others by their episode count. With ``bins``, the
    episodes from 0 to the largest are cut into that many equal spans; each seed's rows in a span are
    averaged first, and a point (at the span's middle) is the mean over seeds. Spans past the episodes
    every seed of the algorithm has reached (a run stopped part-way, beside others that went further) are
    left out, so that a curve's end is not the mean of the furthest seeds alone. ``log_bins``: spans of equal
    ratio from the first row's episodes on instead (for the early episodes, on a log axis), each point at its
    span's geometric middle.
    """
    if bins is not None and int(bins) < 1:
        raise RunError(f"bins must be a positive number, not {bins}.")
    rows = [r for r in rows if metric in r and r[metric] is not None]
    out: dict[str, np.ndarray] = {}
    if not rows:
        return out
    if bins is not None:
        top = max(float(r["episodes"]) for r in rows) or 1.0
        if log_bins:
            low = max(min(float(r["episodes"]) for r in rows), 1.0)
            edges = np.concatenate([[0.0], np.geomspace(low, top, int(bins) + 1)[1:]])
            middles = np.sqrt(np.maximum(edges[:-1], low) * edges[1:])
        else:
            edges = np.linspace(0.0, top, int(bins) + 1)
            middles = (edges[:-1] + edges[1:]) / 2
        by: dict[str, dict[int, dict[tuple, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
        furthest: dict[str, dict[tuple, float]] = defaultdict(lambda: defaultdict(float))
        for r in rows:
            ep = float(r["episodes"])
            b = min(int(np.searchsorted(edges, ep, side="right")) - 1, int(bins) - 1)
            key = (r.get("run"), r["seed"])
            by[r["algo"]][b][key].append(float(r[metric]))
            furthest[r["algo"]][key] = max(furthest[r["algo"]][key], ep)
        for algo, spans in sorted(by.items()):
            reached = min(furthest[algo].values())  # by every seed: spans starting past it are left out
            out[algo] = np.array([(middles[b], *interval([np.mean(v) for v in seeds.values()]), len(seeds))
                                  for b, seeds in sorted(spans.items()) if edges[b] <= reached])
        return out
    groups: dict[str, dict[object, tuple[list[float], list[float]]]] = defaultdict(dict)
    for r in rows:
        key = r.get("point", int(r["episodes"]))
        xs, vs = groups[r["algo"]].setdefault(key, ([], []))
        xs.append(float(r["episodes"]))
        vs.append(float(r[metric]))
    for algo, points in sorted(groups.items()):
        out[algo] = np.array(sorted((np.mean(xs), *interval(vs), len(vs)) for xs, vs in points.values()))
    return out


def _fifth_root(ax):
    ax.set_yscale("function", functions=(lambda y: np.sign(y) * np.abs(y) ** 0.2, lambda y: np.sign(y) * np.abs(y) ** 5))
    ax.set_yticks(_FIFTH_ROOT_TICKS)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_ylim(0, 1)


def _episodes_label(v: float, _pos=None) -> str:
    """An episode count as a tick label: 0, 500, 2.5k, 100k."""
    if abs(v) < 1000:
        return f"{v:g}"
    return f"{v / 1000:g}k"


def plot(rows: list[dict], metrics=("eval/success_rate", "eval/return"), title: str = "",
         bins: int | None = None, early: bool = False) -> Figure:
    """One panel per metric, one curve per algorithm (mean over seeds, shaded 95% bootstrap interval); see :func:`curves`.

    ``early`` (with ``bins``): a first panel of the first metric on a linear axis against episodes on a log axis,
    in spans of equal ratio: where learning is fast, equal spans put all of it in their first points.
    """
    panels = [(m, False) for m in metrics]
    if early and bins is not None:
        panels = [(metrics[0], True)] + panels
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    algos = sorted({row["algo"] for row in rows})
    for ax, (metric, log_axis) in zip(axes[0], panels, strict=True):
        data = curves(rows, metric, bins, log_bins=log_axis)
        if not data and not any(metric in r for r in rows):
            raise RunError(f"no row holds '{metric}'; pick metrics the runs logged (e.g. eval/success_rate, or "
                           "charts/success_rate with --kind train).")
        if not data:  # logged, but null in every row: not finite (a run that diverged), or no episode ended
            ax.text(0.5, 0.5, f"no finite value of {metric}", transform=ax.transAxes, ha="center", va="center")
            ax.set_title(LABELS.get(metric, metric))
            continue
        scale = "linear" if log_axis else SCALES.get(metric, "linear")
        for algo, c in data.items():
            color = colors[algos.index(algo) % len(colors)]
            seeds = int(c[:, 4].max())
            ax.plot(c[:, 0], c[:, 1], color=color, label=f"{method_name(algo)} ({seeds} seed{'s' if seeds > 1 else ''})")
            ok = c[:, 4] > 1
            low, high = c[ok, 2], c[ok, 3]
            if scale == "fifth-root":  # a rate: its interval is cut to [0, 1]
                low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
            ax.fill_between(c[ok, 0], low, high, color=color, alpha=0.2, linewidth=0)
        if scale == "fifth-root":
            _fifth_root(ax)
        elif scale == "symlog":
            ax.set_yscale("symlog", linthresh=1.0)
            # Decades alone leave a return between -3 and 0 with one labelled tick, and the linear part
            # (-1, 1) with none: 1, 2 and 5 of every decade, and 0, 0.2 and 0.5 on either side of 0.
            ax.yaxis.set_major_locator(FixedLocator(SYMLOG_TICKS))
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            lo, hi = ax.get_ylim()
            if sum(lo <= t <= hi for t in SYMLOG_TICKS) < 2:  # a narrow range (-3.4 to -2.8): widen it to two ticks
                ax.set_ylim(max((t for t in SYMLOG_TICKS if t <= lo), default=lo),
                            min((t for t in SYMLOG_TICKS if t >= hi), default=hi))
        if log_axis:
            ax.set_xscale("log")
            ax.set_ylim(0, 1)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
        ax.xaxis.set_major_formatter(FuncFormatter(_episodes_label))  # 200000 -> 200k: long labels ran together
        ax.set_xlabel("training episodes" + (", log axis" if log_axis else ""))
        ax.set_ylabel(LABELS.get(metric, metric) + ("" if scale == "linear" else f", {scale} axis"))
        ax.grid(True, alpha=0.3)
    drawn = [ax for ax in axes[0] if ax.get_lines()]
    if drawn:
        drawn[0].legend(loc="best", fontsize="small")
    fig.text(0.99, 0.01, "mean over seeds; shaded: 95% bootstrap interval", ha="right", va="bottom", fontsize="x-small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def main(args: Args) -> Path:
    """Write the figure for ``args`` and return its path."""
    if not args.runs:
        raise RunError("give at least one run folder: python -m viz.plots runs/A [runs/B ...] --out fig.png.")
    metrics = args.metrics or DEFAULT_METRICS[args.kind]
    formats = {f".{f}" for f in FigureCanvasBase.get_supported_filetypes()}
    out = output_path(args.out, args.overwrite, (".png", *sorted(formats - {".png"})), default_suffix=".png")
    fig = plot(load_runs(args.runs, args.kind), metrics, args.title, args.bins)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=args.dpi)
    plt.close(fig)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    try:
        main(tyro.cli(Args, prog=f"python -m {__spec__.name}" if __spec__ else None))
    except (RunError, OutputError) as e:
        raise SystemExit(f"error: {e}") from None
