"""Summary statistics and the paired bootstrap of the comparison report, on hand-checkable numbers."""

import math

import numpy as np
import pytest

from rlhab.report.stats import bootstrap_mean_ci, paired_difference, summarize


def test_summary_of_one_to_four_by_hand():
    # numpy's linear quantiles of 1, 2, 3, 4: q25 = 1 + 0.75 * 1 = 1.75, q75 = 3.25
    s = summarize([4.0, 1.0, 3.0, 2.0])
    assert (s.n, s.mean, s.median, s.q25, s.q75) == (4, 2.5, 2.5, 1.75, 3.25)
    assert s.iqr == 1.5


def test_summary_ignores_nan_and_reports_empty():
    assert summarize([1.0, float("nan"), 3.0]).mean == 2.0
    empty = summarize([float("nan")])
    assert empty.n == 0 and math.isnan(empty.mean)


def test_paired_difference_is_b_minus_a_episode_by_episode():
    a = [1.0, 2.0, 3.0, 4.0]
    b = [2.0, 4.0, 6.0, 8.0]  # differences 1, 2, 3, 4
    d = paired_difference(a, b, resamples=2000, seed=1)
    assert (d.n_pairs, d.mean_diff, d.median_diff) == (4, 2.5, 2.5)
    # every resampled mean of {1, 2, 3, 4} lies in [1, 4], and the interval holds the mean
    assert 1.0 <= d.ci_low < 2.5 < d.ci_high <= 4.0


def test_constant_difference_has_a_point_interval():
    d = paired_difference([0.5, 0.7, 0.1], [0.6, 0.8, 0.2])
    assert d.ci_low == pytest.approx(0.1) and d.ci_high == pytest.approx(0.1)


def test_pairs_with_a_missing_value_are_dropped():
    d = paired_difference([1.0, float("nan"), 3.0], [2.0, 5.0, 4.0])
    assert d.n_pairs == 2 and d.mean_diff == 1.0


def test_interval_matches_the_normal_approximation():
    # mean of 400 draws with sd 1: the 95 % interval half-width is about 1.96 / sqrt(400) = 0.098
    v = np.random.default_rng(7).standard_normal(400)
    lo, hi = bootstrap_mean_ci(v, resamples=4000, seed=3)
    assert (hi - lo) / 2 == pytest.approx(1.96 * v.std(ddof=1) / 20.0, rel=0.1)
    assert lo < v.mean() < hi


def test_same_seed_same_interval_other_seed_other_draws():
    v = np.arange(30.0) ** 1.5
    assert bootstrap_mean_ci(v, seed=5) == bootstrap_mean_ci(v, seed=5)
    assert bootstrap_mean_ci(v, seed=5) != bootstrap_mean_ci(v, seed=6)


def test_misaligned_samples_are_refused():
    with pytest.raises(ValueError):
        paired_difference([1.0, 2.0], [1.0])
