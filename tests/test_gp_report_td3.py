"""The naive-TD3 divergence summary of the GP report (impls/experiments/gp_report_runs.py), on hand-made histories."""

from __future__ import annotations

import numpy as np
import pytest

from impls.experiments import gp_report_runs


def _run(tmp_path, loss, q_data, q_policy, name="r"):
    steps = np.arange(1, len(loss) + 1) * 100
    path = tmp_path / f"{name}.npz"
    np.savez(path, history_step=steps, history_critic_loss=np.asarray(loss, float),
             history_q_abs_data=np.asarray(q_data, float), history_q_abs_policy=np.asarray(q_policy, float),
             history_q_mean=np.asarray(q_data, float), history_actor_loss=-np.asarray(q_policy, float))
    return {"_arrays": path, "params": {"steps": int(steps[-1])}}


def test_a_fitted_critic_with_bounded_values_does_not_diverge(tmp_path):
    r = _run(tmp_path, [1e-2, 1e-3, 2e-4, 5e-4, 8e-4], [0.05, 0.1, 0.2, 0.25, 0.3], [0.1, 0.2, 0.3, 0.3, 0.35])
    s = gp_report_runs.td3_summary(r)
    assert not s["diverged"]
    assert s["loss_min"] == pytest.approx(2e-4) and s["loss_rise"] == pytest.approx(8e-4 / 2e-4)
    assert s["q_policy_max"] == pytest.approx(0.35) and s["step"] == 500


def test_values_above_the_largest_true_value_diverge(tmp_path):
    # rewards 0/1 ending the episode: no true value exceeds 1 (gp_report_runs.Q_BOUND)
    r = _run(tmp_path, [1e-2, 1e-3, 1e-3], [0.2, 0.4, 0.9], [0.3, 0.9, 1.5])
    s = gp_report_runs.td3_summary(r)
    assert s["q_diverged"] and s["diverged"] and not s["loss_diverged"]


def test_a_critic_loss_that_grows_again_diverges(tmp_path):
    r = _run(tmp_path, [1e-2, 1e-4, 1e-3, 5e-3], [0.1] * 4, [0.1] * 4)   # ends 50x above its minimum
    s = gp_report_runs.td3_summary(r)
    assert s["loss_diverged"] and s["diverged"]


def test_upto_reads_the_history_at_an_earlier_step(tmp_path):
    r = _run(tmp_path, [1e-2, 1e-3, 2e-4, 5e-2], [0.1, 0.2, 0.3, 3.0], [0.1, 0.2, 0.3, 3.0])
    early = gp_report_runs.td3_summary(r, upto=300)
    assert early["step"] == 300 and not early["diverged"] and early["q_policy_max"] == pytest.approx(0.3)
    assert gp_report_runs.td3_summary(r)["diverged"]
