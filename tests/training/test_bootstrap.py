"""The 95% percentile bootstrap interval of a mean over seeds (the results table's CI), against numbers of our own."""

import math

import numpy as np
import pytest

from training.core.stats import bootstrap_ci

# Ten skewed values (exponential): their percentile interval is neither their min/max nor mean +- 1.96 se.
TEN = np.random.default_rng(3).exponential(size=10)


def independent_interval(values, num=200_000, seed=12345):
    """The 2.5 and 97.5 percentiles of the means of ``num`` resamples with replacement, drawn here."""
    v = np.asarray(values, np.float64)
    means = v[np.random.default_rng(seed).integers(0, v.size, (num, v.size))].mean(axis=1)
    return np.percentile(means, [2.5, 97.5])


def test_one_success_in_five_has_the_binomial_interval():
    # A resample's mean of [0, 0, 0, 0, 1] is k / 5 with k ~ Binomial(5, 1/5): P(k = 0) = 0.33 > 2.5%, so the
    # low end is 0; P(k <= 2) = 0.942 < 97.5% <= P(k <= 3) = 0.993, so the high end is 3/5, not the max 1.
    cdf = np.cumsum([math.comb(5, k) * 0.2 ** k * 0.8 ** (5 - k) for k in range(6)])
    assert cdf[0] > 0.1 and cdf[2] < 0.96 and cdf[3] > 0.99  # far from the percentiles: any 10,000 resamples agree
    lo, hi = bootstrap_ci([0, 0, 0, 0, 1])
    assert (lo, hi) == (0.0, pytest.approx(0.6))


def test_ten_values_match_an_independent_resampling():
    lo, hi = bootstrap_ci(TEN)
    want_lo, want_hi = independent_interval(TEN)
    # Monte Carlo error of 10,000 resamples here is about 0.008; a 90% interval or mean +- 1.96 se is 0.045+ off.
    assert lo == pytest.approx(want_lo, abs=0.03) and hi == pytest.approx(want_hi, abs=0.03)
    assert TEN.min() < lo < TEN.mean() < hi < TEN.max()
    assert hi - lo < 0.5 * (TEN.max() - TEN.min())


def test_the_seed_fixes_the_resampling():
    assert bootstrap_ci(TEN, seed=4) == bootstrap_ci(TEN, seed=4)
    other = bootstrap_ci(TEN, seed=5)
    assert other != bootstrap_ci(TEN, seed=4)
    assert other == pytest.approx(bootstrap_ci(TEN, seed=4), abs=0.03)


def test_one_value_is_its_own_interval():
    assert bootstrap_ci([0.37]) == (0.37, 0.37)
    assert bootstrap_ci(np.array([5])) == (5.0, 5.0)
    lo, hi = bootstrap_ci([2.0, 2.0, 2.0])  # identical seeds: no spread
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)
    assert all(type(x) is float for x in bootstrap_ci([1, 2, 4]))
