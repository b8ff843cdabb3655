"""Learning curves from run folders, one figure comparing algorithms (the paper's Fig. 3-6).

    python -m viz.plots runs/A runs/B ... --out fig.png

A run folder is what training writes: ``config.json`` (with the ``"algo"`` name) and ``metrics.jsonl``,
one JSON object per line. Rows with ``"kind": "eval"`` are plotted: ``"episodes"`` (training episodes
so far) on x, and ``"eval/success_rate"`` (fifth-root y axis) and ``"eval/return"`` (symlog y axis),
or any ``eval/...`` metrics asked for. Rows are grouped by ``"algo"`` (a row without one takes the
folder's ``config.json`` algo); every (folder, ``"seed"``) pair is one seed. Each curve is the mean
over seeds at each evaluation point, shaded by a 95% t-interval of that mean (Student's t with k-1
degrees of freedom for k seeds; no shading where only one seed was evaluated).
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402
from scipy import stats  # noqa: E402

SCALES = {"eval/success_rate": "fifth-root", "eval/return": "symlog"}
"""y-axis scale of each metric (the paper's); other metrics are plotted on a linear axis."""

_FIFTH_ROOT_TICKS = [0, 0.001, 0.01, 0.05, 0.2, 0.4, 0.6, 0.8, 1.0]


class RunError(ValueError):
    """A run folder that cannot be plotted."""


@dataclasses.dataclass(frozen=True)
class Args:
    runs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """Run folders (each with metrics.jsonl); curves are grouped by algorithm across all of them."""
    out: Path = Path("learning_curves.png")
    """PNG file to write."""
    metrics: tuple[str, ...] = ("eval/success_rate", "eval/return")
    """Evaluation metrics to plot, one panel each."""
    title: str = ""
    """Figure title (none if empty)."""
    dpi: int = 100


def load_runs(runs) -> list[dict]:
    """Every evaluation row of the run folders, each with ``"algo"`` and ``"run"`` (its folder) set.

    Raises :class:`RunError` for a folder without ``metrics.jsonl``, a line that is not JSON, or an
    evaluation row without an algorithm, seed or episode count.
    """
    rows = []
    for run in map(Path, runs):
        metrics = run / "metrics.jsonl"
        if not metrics.is_file():
            raise RunError(f"run folder '{run}' has no metrics.jsonl; give folders that training wrote "
                           "(each holds config.json and metrics.jsonl).")
        config = run / "config.json"
        default_algo = json.loads(config.read_text()).get("algo") if config.is_file() else None
        for number, line in enumerate(metrics.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                raise RunError(f"{metrics}, line {number}, is not JSON; each line must be one JSON object.") from None
            if row.get("kind") != "eval":
                continue
            row.setdefault("algo", default_algo)
            missing = [k for k in ("algo", "seed", "episodes") if row.get(k) is None]
            if missing:
                raise RunError(f"{metrics}, line {number}: evaluation row without {', '.join(missing)}; "
                               "training writes algo, seed and episodes in every eval row.")
            rows.append(dict(row, run=str(run)))
    if not rows:
        raise RunError(f"no evaluation rows (\"kind\": \"eval\") in {', '.join(map(str, runs))}; "
                       "has training evaluated yet?")
    return rows


def t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean of ``values`` (one per seed) and the ends of its ``level`` Student-t interval (NaN for one seed)."""
    values = np.asarray(values, float)
    mean = float(values.mean())
    if len(values) < 2:
        return mean, float("nan"), float("nan")
    half = stats.t.ppf(0.5 + level / 2, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return mean, mean - half, mean + half


def curves(rows: list[dict], metric: str) -> dict[str, np.ndarray]:
    """Per algorithm, an array (P, 5) of episodes, mean, interval low, interval high, number of seeds."""
    by_algo: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if metric in row and row[metric] is not None:
            by_algo[row["algo"]][int(row["episodes"])].append(float(row[metric]))
    out = {}
    for algo, points in sorted(by_algo.items()):
        out[algo] = np.array([(x, *t_interval(v), len(v)) for x, v in sorted(points.items())])
    return out


def _fifth_root(ax):
    ax.set_yscale("function", functions=(lambda y: np.sign(y) * np.abs(y) ** 0.2, lambda y: np.sign(y) * np.abs(y) ** 5))
    ax.set_yticks(_FIFTH_ROOT_TICKS)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_ylim(0, 1)


def plot(rows: list[dict], metrics=("eval/success_rate", "eval/return"), title: str = "") -> Figure:
    """One panel per metric, one curve per algorithm (mean over seeds, shaded 95% t-interval)."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 4), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    algos = sorted({row["algo"] for row in rows})
    for ax, metric in zip(axes[0], metrics, strict=True):
        data = curves(rows, metric)
        if not data:
            raise RunError(f"no evaluation row holds '{metric}'; pick metrics the runs logged (e.g. eval/success_rate).")
        scale = SCALES.get(metric, "linear")
        for algo, c in data.items():
            color = colors[algos.index(algo) % len(colors)]
            seeds = int(c[:, 4].max())
            ax.plot(c[:, 0], c[:, 1], color=color, label=f"{algo} ({seeds} seed{'s' if seeds > 1 else ''})")
            ok = c[:, 4] > 1
            low, high = c[ok, 2], c[ok, 3]
            if scale == "fifth-root":  # a rate: its interval is cut to [0, 1]
                low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
            ax.fill_between(c[ok, 0], low, high, color=color, alpha=0.2, linewidth=0)
        if scale == "fifth-root":
            _fifth_root(ax)
        elif scale == "symlog":
            ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("training episodes")
        ax.set_ylabel(metric + ("" if scale == "linear" else f" ({scale} axis)"))
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize="small")
    fig.text(0.99, 0.01, "mean over seeds; shaded: 95% t-interval", ha="right", va="bottom", fontsize="x-small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def main(args: Args) -> Path:
    """Write the figure for ``args`` and return its path."""
    if not args.runs:
        raise RunError("give at least one run folder: python -m viz.plots runs/A [runs/B ...] --out fig.png.")
    fig = plot(load_runs(args.runs), args.metrics, args.title)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=args.dpi)
    plt.close(fig)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except RunError as e:
        raise SystemExit(f"error: {e}") from None
