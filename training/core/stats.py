"""The numbers a results table shows for per-seed values: mean and a 95% percentile bootstrap interval.

numpy only, so that plots and results/build.py share them without importing the training stack.
"""

from __future__ import annotations

import numpy as np


def summary_stats(values) -> dict:
    """Mean and 95% bootstrap interval of per-seed values (None for both where a seed's value is null: a run that
    diverged), with the values themselves."""
    if any(v is None for v in values):
        return {"mean": None, "ci95": [None, None], "per_seed": list(values)}
    lo, hi = bootstrap_ci(values)
    return {"mean": float(np.mean(values)), "ci95": [lo, hi], "per_seed": list(values)}


def summary_cell(stats: dict) -> str:
    """A table cell of :func:`summary_stats`: ``mean [95% bootstrap interval]``; one seed, its number alone;
    "not finite" where a seed's value is null."""
    if stats["mean"] is None:
        return "not finite"
    if len(stats["per_seed"]) == 1:
        return f"{stats['mean']:.3f}"
    return f"{stats['mean']:.3f} [{stats['ci95'][0]:.3f}, {stats['ci95'][1]:.3f}]"


def bootstrap_diff_ci(a, b, num: int = 10_000, seed: int = 0, ratio: bool = False) -> tuple[float, float]:
    """95% percentile bootstrap interval of mean(a) - mean(b) (or mean(a) / mean(b) where ``ratio``), the seeds of
    each resampled on their own: two methods' seeds are independent runs, not pairs."""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    rng = np.random.default_rng(seed)
    mx = x[rng.integers(0, x.size, (num, x.size))].mean(axis=1)
    my = y[rng.integers(0, y.size, (num, y.size))].mean(axis=1)
    stat = mx / my if ratio else mx - my
    return float(np.percentile(stat, 2.5)), float(np.percentile(stat, 97.5))


def diff_cell(a, b) -> tuple[str, bool]:
    """A table cell of mean(a) - mean(b) with its :func:`bootstrap_diff_ci` interval, starred where the interval is
    clear of zero, and whether it is."""
    lo, hi = bootstrap_diff_ci(a, b)
    clear = lo > 0 or hi < 0
    return f"{np.mean(a) - np.mean(b):+.3f} [{lo:+.3f}, {hi:+.3f}]" + ("*" if clear else ""), clear


def bootstrap_ci(values, num: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean over seeds (one value: the value itself)."""
    v = np.asarray(values, np.float64)
    if v.size == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, (num, v.size))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))
