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
