"""How fast methods learn, and which choices make PwD-MARL's lead over MADDPG appear or vanish.

    python results/screening.py results/raw/gpu_screening                # tables to stdout
    python results/screening.py results/raw/gpu_screening --out screening.md --figure screening.png

Reads one program's rows (a run folder, or a ``results/raw/`` folder with ``metrics.jsonl.gz``), typically a
``training.compare --sweep`` program whose runs are labelled ``maddpg``, ``pwd``, ``maddpg[input_scaling=none]``,
... (a method, and the choices its runs changed). For each label it tells:

* the success of the exploring (noisy) training episodes per span of training episodes (:data:`SPANS`), mean and
  95% bootstrap interval over seeds, each seed's rows in the span weighted by the episodes they hold;
* for each form (what is in the brackets, or the program's own), PwD-MARL minus MADDPG per span, with a bootstrap
  interval of the difference (the two methods' seeds resampled on their own): clear of zero or not;
* sample efficiency, the paper's headline: episodes each run needed before its exploring success, averaged over
  the last :data:`WINDOW` episodes, first reached 0.70, 0.80 and 0.85 (:data:`LEVELS`); mean and interval over
  seeds, how many seeds got there, and the ratio of PwD-MARL's mean to MADDPG's.

The figure shows each form's two methods, success on a linear 0-1 axis against training episodes on a log axis,
where learning is fast enough that equal spans of 5,000 episodes would hide it in their first point.
"""

from __future__ import annotations

import argparse
import itertools
import re
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from training.core.stats import bootstrap_ci, bootstrap_diff_ci, diff_cell  # noqa: E402
from viz.plots import RunError, load_runs  # noqa: E402

SPANS = (0, 1_000, 2_500, 5_000, 10_000, 20_000)
"""Edges of the early spans of training episodes the tables show (the paper's protocol trains 200,000)."""
LEVELS = (0.70, 0.80, 0.85)
"""Exploring success levels of the sample-efficiency table."""
WINDOW = 1_000
"""Episodes over which a run's exploring success is averaged before it is compared with a level."""

LABEL = re.compile(r"^(?P<method>[^\[\]]+)(\[(?P<form>.*)\])?$")


def split_label(label: str) -> tuple[str, str]:
    """``"pwd[noise=ou]"`` -> ``("pwd", "noise=ou")``; a plain method's form is ``""``."""
    m = LABEL.match(label)
    if m is None:
        raise ValueError(f"run label {label!r} is not a method with an optional [form]")
    return m["method"], m["form"] or ""


def episode_series(rows: list[dict]) -> dict[tuple[str, int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per run (label, seed): its chunks' episode counts at their end, episodes ended in each, and their success.

    Chunks that ended no episode (success null) are left out. Rows that name their ``program`` (pooled from
    several) are told apart by it: their runs' seeds read ``program:seed``.
    """
    by_run: dict[tuple[str, int], list[dict]] = {}
    for r in rows:  # rows pooled from several programs (their "program") keep their runs apart
        seed = r["seed"] if "program" not in r else f"{r['program']}:{r['seed']}"
        by_run.setdefault((r["algo"], seed), []).append(r)
    out = {}
    for run, rs in by_run.items():
        rs = sorted(rs, key=lambda r: r["episodes"])
        ends = np.array([r["episodes"] for r in rs], np.float64)
        counts = np.diff(np.concatenate([[0.0], ends]))
        success = np.array([np.nan if r.get("charts/success_rate") is None else r["charts/success_rate"] for r in rs])
        keep = (counts > 0) & np.isfinite(success)
        out[run] = (ends[keep], counts[keep], success[keep])
    return out


def span_success(ends, counts, success, lo: float, hi: float) -> float | None:
    """A run's exploring success over the chunks whose last episode falls in (lo, hi], weighted by their episodes;
    None where it has no such chunk."""
    m = (ends > lo) & (ends <= hi)
    return float(np.sum(counts[m] * success[m]) / np.sum(counts[m])) if m.any() else None


def episodes_to(ends, counts, success, level: float, window: int = WINDOW) -> float | None:
    """The first episode count at which the run's success over its last ``window`` episodes (whole chunks, the
    first ``window`` episodes of a run being their own window) reached ``level``; None if it never did."""
    cum = np.cumsum(counts)
    wins = np.cumsum(counts * success)
    for i in range(len(ends)):
        j = np.searchsorted(cum, cum[i] - window, side="right")  # the chunks after the one ending `window` before
        n = cum[i] - (cum[j - 1] if j > 0 else 0.0)
        s = wins[i] - (wins[j - 1] if j > 0 else 0.0)
        if cum[i] >= min(window, cum[-1]) and s / n >= level:
            return float(ends[i])
    return None


def cell(values: list[float]) -> str:
    """``mean [95% bootstrap interval]`` over seeds (one seed: the value)."""
    if len(values) == 1:
        return f"{values[0]:.3f}"
    lo, hi = bootstrap_ci(values)
    return f"{np.mean(values):.3f} [{lo:.3f}, {hi:.3f}]"


def _count(n: float) -> str:
    return f"{n / 1000:g}k" if n >= 1000 else f"{n:g}"


def forms_and_methods(series) -> tuple[list[str], list[str]]:
    """The forms (in the order of their runs) and the methods, of a program's runs."""
    forms, methods = [], []
    for label, _ in series:
        method, form = split_label(label)
        forms += [form] if form not in forms else []
        methods += [method] if method not in methods else []
    return forms, methods


def seeds_of(series, label: str) -> list[int]:
    return sorted(s for lab, s in series if lab == label)


def label_of(method: str, form: str) -> str:
    return f"{method}[{form}]" if form else method


def span_tables(series, spans=SPANS, treatment: str = "pwd", control: str = "maddpg") -> list[str]:
    """The exploring-success table per label and span, then the treatment-minus-control table per form."""
    reached = min(ends[-1] if len(ends) else 0 for ends, _, _ in series.values())
    edges = [e for e in spans if e <= reached]
    pairs = list(itertools.pairwise(edges))
    forms, methods = forms_and_methods(series)
    head = " | ".join(f"{_count(lo)}-{_count(hi)}" for lo, hi in pairs)
    lines = [f"| method | form | seeds | {head} |", "|" + " --- |" * (3 + len(pairs))]
    per: dict[tuple[str, str], list[list[float | None]]] = {}
    for form in forms:
        for method in methods:
            label = label_of(method, form)
            seeds = seeds_of(series, label)
            if not seeds:
                continue
            values = [[span_success(*series[(label, s)], lo, hi) for s in seeds] for lo, hi in pairs]
            per[(method, form)] = values
            cells = [cell(v) if all(x is not None for x in v) else "-" for v in values]
            lines.append(f"| {method} | {form or '(program)'} | {len(seeds)} | " + " | ".join(cells) + " |")
    if treatment in methods and control in methods:
        lines += ["", f"{treatment} minus {control}, the difference of the means over seeds [95% bootstrap interval of "
                  "the difference, each method's seeds resampled on their own]; * where the interval is clear of zero:",
                  "", f"| form | {head} |", "|" + " --- |" * (1 + len(pairs))]
        for form in forms:
            t, c = per.get((treatment, form)), per.get((control, form))
            if t is None or c is None:
                continue
            cells = []
            for tv, cv in zip(t, c, strict=True):
                if any(x is None for x in tv + cv):
                    cells.append("-")
                    continue
                cells.append(diff_cell(tv, cv)[0])
            lines.append(f"| {form or '(program)'} | " + " | ".join(cells) + " |")
    return lines


def efficiency_rows(series, levels=LEVELS) -> dict[tuple[str, float], list[float | None]]:
    """Per (label, level): every seed's episodes to reach the level (None: not reached)."""
    return {(label, level): [episodes_to(*series[(label, s)], level) for s in seeds_of(series, label)]
            for label in dict.fromkeys(lab for lab, _ in series) for level in levels}


def efficiency_table(series, levels=LEVELS, treatment: str = "pwd", control: str = "maddpg") -> list[str]:
    """Episodes to each level per label (mean [interval] over the seeds that reached it, and how many did), then
    the ratio treatment / control per form where every seed of both reached it."""
    eff = efficiency_rows(series, levels)
    forms, methods = forms_and_methods(series)
    head = " | ".join(f"to {lv:.2f}" for lv in levels)
    lines = [f"| method | form | seeds | {head} |", "|" + " --- |" * (3 + len(levels))]
    for form in forms:
        for method in methods:
            label = label_of(method, form)
            if not seeds_of(series, label):
                continue
            cells = []
            for lv in levels:
                got = [v for v in eff[(label, lv)] if v is not None]
                n = len(eff[(label, lv)])
                if not got:
                    cells.append(f"not reached (0/{n})")
                    continue
                lo, hi = bootstrap_ci(got)
                mean = f"{np.mean(got):,.0f}" if len(got) == 1 else f"{np.mean(got):,.0f} [{lo:,.0f}, {hi:,.0f}]"
                cells.append(mean + ("" if len(got) == n else f" ({len(got)}/{n})"))
            lines.append(f"| {method} | {form or '(program)'} | {len(seeds_of(series, label))} | " + " | ".join(cells)
                         + " |")
    if treatment in methods and control in methods:
        lines += ["", f"{treatment} / {control}: the ratio of the mean episodes to each level [95% bootstrap interval]; "
                  "below 1, the treatment needs fewer episodes (\"-\": some seed did not reach the level):", "",
                  f"| form | {head} |", "|" + " --- |" * (1 + len(levels))]
        for form in forms:
            t, c = label_of(treatment, form), label_of(control, form)
            if not (seeds_of(series, t) and seeds_of(series, c)):
                continue
            cells = []
            for lv in levels:
                tv, cv = eff[(t, lv)], eff[(c, lv)]
                if any(v is None for v in tv + cv):
                    cells.append("-")
                    continue
                lo, hi = bootstrap_diff_ci(tv, cv, ratio=True)
                cells.append(f"{np.mean(tv) / np.mean(cv):.2f} [{lo:.2f}, {hi:.2f}]")
            lines.append(f"| {form or '(program)'} | " + " | ".join(cells) + " |")
    return lines


def figure(series, title: str, treatment: str = "pwd", control: str = "maddpg"):
    """Each form's panel: the methods' exploring success (mean over seeds in log-spaced bins) against episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    forms, methods = forms_and_methods(series)
    cols = min(4, len(forms))
    rows = -(-len(forms) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False, sharey=True)
    top = max(ends[-1] for ends, _, _ in series.values())
    edges = np.unique(np.geomspace(100, top, 30).round())
    for ax, form in zip(axes.flat, forms, strict=False):
        for method in methods:
            label = label_of(method, form)
            seeds = seeds_of(series, label)
            if not seeds:
                continue
            curves = np.array([[span_success(*series[(label, s)], lo, hi) or np.nan for lo, hi in
                                itertools.pairwise(np.concatenate([[0], edges]))] for s in seeds], np.float64)
            seen = np.isfinite(curves).any(axis=0)  # bins where some seed ended episodes
            mid, curves = edges[seen], curves[:, seen]
            ax.plot(mid, np.nanmean(curves, axis=0), label={"pwd": "PwD-MARL", "maddpg": "MADDPG"}.get(method, method))
            if len(seeds) > 1:
                ax.fill_between(mid, np.nanmin(curves, axis=0), np.nanmax(curves, axis=0), alpha=0.2)
        ax.set_xscale("log")
        ax.set_ylim(0, 1)
        ax.set_title(form or "as configured", fontsize=9)
        ax.set_xlabel("training episodes")
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("success rate (exploring)")
    for ax in list(axes.flat)[len(forms):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title + " (mean over seeds, band: their range)", fontsize="medium")
    fig.tight_layout()
    return fig


def efficiency_figure(series, title: str, name=str, levels=LEVELS):
    """Episodes to each level per label (``name(label)`` on the axis): a dot per seed that reached it, a bar at their
    mean, and how many did."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eff = efficiency_rows(series, levels)
    labels = list(dict.fromkeys(lab for lab, _ in series))
    fig, axes = plt.subplots(1, len(levels), figsize=(4.5 * len(levels), 0.5 + 0.45 * len(labels) + 1), sharey=True,
                             sharex=True, squeeze=False)
    for ax, lv in zip(axes[0], levels, strict=True):
        for i, label in enumerate(labels):
            got = [v for v in eff[(label, lv)] if v is not None]
            n = len(eff[(label, lv)])
            if got:
                ax.barh(i, np.mean(got), color="tab:blue", alpha=0.35)
                ax.plot(got, [i] * len(got), "o", color="tab:blue", ms=3)
            if len(got) < n:
                ax.text(max(got, default=0), i, f"  {len(got)} of {n} seeds reached it" if got else "  no seed reached it",
                        va="center", fontsize="x-small")
        ax.set_title(f"to exploring success {lv:.2f}")
        ax.set_xlabel("training episodes")
        ax.grid(axis="x", alpha=0.3)
    top = max((v for vs in eff.values() for v in vs if v is not None), default=1.0)
    axes[0][0].set_xlim(0, 1.45 * top)  # room for the seed counts beside the longest bar
    axes[0][0].set_yticks(range(len(labels)), [name(lab) for lab in labels], fontsize="small")
    axes[0][0].invert_yaxis()
    fig.suptitle(f"{title}: training episodes until the success over the last {WINDOW:,} first reached a level "
                 "(dots: seeds; bars: their mean)", fontsize="medium")
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("program", type=Path, help="a run folder or results/raw/ folder of one program")
    ap.add_argument("--out", type=Path, help="write the tables to this Markdown file too")
    ap.add_argument("--figure", type=Path, help="write the curves to this PNG")
    ap.add_argument("--title", default="Exploring success in the first training episodes")
    args = ap.parse_args(argv)
    try:
        series = episode_series(load_runs([args.program], "train"))
    except RunError as e:
        raise SystemExit(f"error: {e}") from None
    text = "\n".join(["Exploring success by span of training episodes (mean [95% bootstrap interval] over seeds):", "",
                      *span_tables(series), "", f"Training episodes until the exploring success over the last {WINDOW:,} "
                      "episodes first reached each level:", "", *efficiency_table(series)]) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    if args.figure:
        figure(series, args.title).savefig(args.figure, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
