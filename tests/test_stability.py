"""The diagnostics-only stability verdict (impls/common/stability.py, App. H) on hand-made metric
streams: a diverging one, one still climbing out of the value range, a flat one, an
over-regularised one, one with a NaN; its data-derived bound against the closed form."""

from __future__ import annotations

import numpy as np
import pytest

from impls.common import stability

#: rewards in [-1, 2], γ = 0.9: no value leaves [-20, 20] (max |r| / (1 - γ)); μ_Q = 0
SCALE = stability.DataScale(r_min=-1.0, r_max=2.0, gamma=0.9, mu_q=0.0, mean_return_to_go=8.0)
STEPS = np.arange(1, 41) * 250


def stream(q_max, q_mean=None, loss=None):
    q_max = np.broadcast_to(np.asarray(q_max, float), STEPS.shape)
    return {"step": STEPS.tolist(), "q1_max": q_max.tolist(), "q_pseudo_max": (0.9 * q_max).tolist(),
            "q1_mean": (np.full(STEPS.shape, 8.0) if q_mean is None else np.broadcast_to(q_mean, STEPS.shape)).tolist(),
            "qf1_loss": (np.full(STEPS.shape, 0.05) if loss is None else np.broadcast_to(loss, STEPS.shape)).tolist()}


def checks(v):
    return {name: passed for name, passed, _ in v.checks}


def test_the_bound_is_the_largest_value_any_policy_can_have():
    assert SCALE.q_max == pytest.approx(2.0 / (1 - 0.9))
    assert stability.DataScale(-3.0, 1.0, 0.99, mu_q=5.0).q_max == pytest.approx(3.0 / 0.01 + 5.0)
    scale = stability.DataScale.from_data([1.0, 0.0, 2.0, 1.0], [0, 1, 0, 0], [0, 0, 0, 0], gamma=0.5)
    # returns-to-go by hand: [1 + 0.5 * 0, 0, 2 + 0.5 * 1, 1] (a terminal after the second, the last ends the data)
    assert scale.mean_return_to_go == pytest.approx(np.mean([1.0, 0.0, 2.5, 1.0]))
    assert (scale.r_min, scale.r_max) == (0.0, 2.0)
    with pytest.raises(ValueError, match="gamma"):
        stability.DataScale.from_data([1.0], [0], [0], gamma=1.0)


def test_a_flat_stream_is_stable_and_fits_the_data():
    v = stability.verdict(stream(12.0), SCALE)
    assert v.stable and all(checks(v).values()) and v.over_regularised is False


def test_a_diverging_stream_is_unstable_by_the_bound():
    v = stability.verdict(stream(np.exp(np.linspace(0, 8, STEPS.size))), SCALE)       # to e^8 ≈ 2981 > 20
    assert not v.stable and not checks(v)["bounded"] and "q1_max" in v.summary()


def test_a_stream_still_climbing_at_the_end_is_unstable_though_within_the_bound():
    climbing = np.concatenate([np.full(20, 5.0), np.linspace(5.0, 19.0, 20)])      # at 19 < 20, slope up
    v = stability.verdict(stream(climbing), SCALE)
    assert checks(v)["bounded"] and not checks(v)["not heading out"] and not v.stable
    assert stability.verdict(stream(climbing), SCALE, horizon=1.0).stable           # "as it is now" it is within


def test_an_over_regularised_stream_is_stable_and_flagged():
    v = stability.verdict(stream(1.0, q_mean=0.5), SCALE)      # Q at the data stays near μ_Q = 0, the data's mean is 8
    assert v.stable and v.over_regularised
    # the value fit by hand: (0.5 - μ_Q) / (8 - μ_Q) with μ_Q = 0
    assert v.value_fit == pytest.approx(0.5 / 8.0)
    assert v.summary() == "stable, over-regularised (mean Q at 0.06 of the return-to-go)"


def test_nan_or_a_broken_fit_is_unstable():
    q = np.full(STEPS.shape, 10.0)
    q[30] = np.nan
    v = stability.verdict(stream(q), SCALE)
    assert not v.stable and not checks(v)["finite"]
    v = stability.verdict(stream(10.0, loss=500.0), SCALE)     # TD error^2 above q_max^2 = 400
    assert not v.stable and not checks(v)["Bellman loss within the value range"]


def test_a_stream_without_q_statistics_is_refused():
    with pytest.raises(ValueError, match="none of the Q statistics"):
        stability.verdict({"step": [1, 2], "qf1_loss": [1.0, 1.0]}, SCALE)
