"""results/screening.py on hand-made rows: spans weighted by episodes, episodes to a level, the difference table."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "results"))

import screening  # noqa: E402


def _rows(label, seed, chunks):
    """Training rows of one run from (episodes at the chunk's end, its success) pairs."""
    return [{"algo": label, "seed": seed, "episodes": e, "charts/success_rate": s} for e, s in chunks]


def test_span_success_weights_chunks_by_their_episodes():
    series = screening.episode_series(_rows("maddpg", 0, [(100, 0.0), (400, 1.0), (500, None), (1000, 0.5)]))
    ends, counts, success = series[("maddpg", 0)]
    np.testing.assert_array_equal(ends, [100, 400, 1000])  # the chunk that ended no episode is left out
    np.testing.assert_array_equal(counts, [100, 300, 500])
    # (100 * 0 + 300 * 1) / 400 = 0.75 over (0, 400]; (300 * 1 + 500 * 0.5) / 800 = 0.6875 over (100, 1000]
    assert screening.span_success(ends, counts, success, 0, 400) == pytest.approx(0.75)
    assert screening.span_success(ends, counts, success, 100, 1000) == pytest.approx(0.6875)
    assert screening.span_success(ends, counts, success, 1000, 2000) is None


def test_episodes_to_a_level_averages_the_last_window_of_episodes():
    rows = _rows("pwd", 0, [(500, 0.2), (1000, 0.6), (1500, 1.0), (2000, 1.0)])
    series = screening.episode_series(rows)
    # over the last 1,000 episodes: at 1,000 (0.2 + 0.6) / 2 = 0.4; at 1,500 (0.6 + 1.0) / 2 = 0.8; at 2,000 1.0
    assert screening.episodes_to(*series[("pwd", 0)], 0.8) == 1500
    assert screening.episodes_to(*series[("pwd", 0)], 0.9) == 2000
    assert screening.episodes_to(*series[("pwd", 0)], 0.4) == 1000
    assert screening.episodes_to(*series[("pwd", 0)], 0.3) == 1000  # not before a whole window has passed
    assert screening.episodes_to(*series[("pwd", 0)], 1.01) is None


def test_the_tables_name_forms_and_mark_differences_clear_of_zero():
    rows = []
    for seed in range(4):
        for form, lift in (("", 0.3), ("noise=ou", 0.0)):
            rows += _rows(screening.label_of("maddpg", form), seed, [(1000, 0.1 + 0.01 * seed), (2500, 0.5)])
            rows += _rows(screening.label_of("pwd", form), seed, [(1000, 0.1 + lift + 0.01 * seed), (2500, 0.5)])
    series = screening.episode_series(rows)
    assert screening.split_label("pwd[noise=ou,ou_sigma=0.1]") == ("pwd", "noise=ou,ou_sigma=0.1")
    text = "\n".join(screening.span_tables(series, spans=(0, 1000, 2500)))
    # seeds 0.10-0.13 against 0.40-0.43: each method's seeds resampled alone, the difference 0.3 +- 0.015
    assert "| (program) | +0.300 [+0.285, +0.315]* | +0.000 [+0.000, +0.000] |" in text
    assert "| noise=ou | +0.000 [-0.015, +0.015] | +0.000 [+0.000, +0.000] |" in text  # no star: not clear of zero
    eff = "\n".join(screening.efficiency_table(series, levels=(0.35,)))
    assert "| pwd | (program) | 4 | 1,000 [1,000, 1,000] |" in eff  # 0.4 in its first 1,000 episodes
    assert "| maddpg | noise=ou | 4 | 2,500 [2,500, 2,500] |" in eff
    assert "| (program) | 0.40 [0.40, 0.40] |" in eff  # 1,000 / 2,500
