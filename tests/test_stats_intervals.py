"""stats.mean_ci and stats.difference_of_means_ci (the regret table's intervals): against closed forms
of the percentile bootstrap where the resampling distribution is small enough to write down, and
against the normal approximation where the sample is large."""

from __future__ import annotations

import numpy as np
import pytest

from impls.experiments import stats


def test_two_seeds_interval_spans_them():
    """Two seeds a < b: a bootstrap mean is a, (a+b)/2 or b with probabilities 1/4, 1/2, 1/4, so the 2.5%
    and 97.5% percentiles are a and b themselves."""
    mean, low, high = stats.mean_ci([3.0, 11.0])
    assert (mean, low, high) == (7.0, 3.0, 11.0)


def test_difference_of_two_two_seed_groups_has_closed_form_ends():
    """x = (x1 < x2), y = (y1 < y2): P(mean*_x = x1 and mean*_y = y2) = 1/16 > 2.5%, so the lower end is
    x1 - y2 and, likewise, the upper end x2 - y1."""
    diff, low, high = stats.difference_of_means_ci([60.0, 64.0], [40.0, 50.0])
    assert diff == pytest.approx(17.0)
    assert low == pytest.approx(60.0 - 50.0) and high == pytest.approx(64.0 - 40.0)


def test_large_samples_match_the_normal_interval():
    rng = np.random.default_rng(1)
    x, y = rng.normal(10.0, 2.0, 400), rng.normal(7.0, 3.0, 300)
    diff, low, high = stats.difference_of_means_ci(x, y, reps=4000)
    se = np.sqrt(x.var(ddof=1) / len(x) + y.var(ddof=1) / len(y))
    assert diff == pytest.approx(x.mean() - y.mean())
    assert low == pytest.approx(diff - 1.96 * se, abs=0.1 * se * 1.96 + 1e-9)
    assert high == pytest.approx(diff + 1.96 * se, abs=0.1 * se * 1.96 + 1e-9)
    mean, lo, hi = stats.mean_ci(x, reps=4000)
    se_x = x.std(ddof=1) / np.sqrt(len(x))
    assert lo == pytest.approx(mean - 1.96 * se_x, abs=0.2 * se_x) and hi == pytest.approx(mean + 1.96 * se_x,
                                                                                           abs=0.2 * se_x)


def test_seeded_and_bad_input_refused():
    assert stats.mean_ci([1.0, 5.0, 2.0]) == stats.mean_ci([1.0, 5.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        stats.mean_ci([1.0, float("nan")])
    with pytest.raises(ValueError, match="non-empty 1-D"):
        stats.difference_of_means_ci([], [1.0])


def test_resampled_interval_is_the_mean_intervals_for_the_mean():
    """stats.resampled_interval (any statistic of resampled groups: the trend's slope) draws as mean_ci and
    difference_of_means_ci do, so for the mean (the difference of means) it gives their intervals."""
    rng = np.random.default_rng(3)
    x, y = list(rng.normal(10.0, 2.0, 5)), list(rng.normal(7.0, 3.0, 4))
    assert stats.resampled_interval(np.mean, [x], reps=500, seed=4) == pytest.approx(
        stats.mean_ci(x, reps=500, seed=4)[1:], rel=1e-12)
    assert stats.resampled_interval(lambda a, b: np.mean(a) - np.mean(b), [x, y], reps=500) == pytest.approx(
        stats.difference_of_means_ci(x, y, reps=500)[1:], rel=1e-12)


def test_resampled_interval_of_one_member_is_none():
    assert stats.resampled_interval(len, [[1.0]]) is None
    assert stats.resampled_interval(lambda a, b: 0.0, [[1.0, 2.0], [3.0]]) is None
    runs = [{"score": 1.0}, {"score": 5.0}]               # members may be anything the statistic reads
    lo, hi = stats.resampled_interval(lambda rs: np.mean([r["score"] for r in rs]), [runs], reps=400)
    assert (lo, hi) == (1.0, 5.0)
