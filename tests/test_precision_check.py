"""benchmarks/precision_check.py's verdict (is training with a reduced-precision path unchanged?),
on hand-made diagnostic streams: the bound is 4 standard errors of the difference of the seed means
plus 2% of the diagnostic's scale, at every logged step after the first."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import precision_check as pc


def _runs(keys, fp32: dict, reduced: dict, path="bf16"):
    """runs[path][seed] from {seed: {key: stream}} per path."""
    return {"fused": {s: {"diagnostics": {k: list(v[k]) for k in keys}, "final_return": 0.0} for s, v in fp32.items()},
            path: {s: {"diagnostics": {k: list(v[k]) for k in keys}, "final_return": 0.0} for s, v in reduced.items()}}


def _streams(keys, base, seeds=3, points=4, noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    return {s: {k: base + noise * rng.normal(size=points) for k in keys} for s in range(seeds)}


def test_the_same_streams_are_unchanged_and_a_shifted_diagnostic_is_not():
    keys = pc.KEYS_BY_ALGORITHM["cvp_sac"]
    fp32 = _streams(keys, 1.0)
    same = pc.compare(_runs(keys, fp32, fp32))
    assert same["verdict"] == "unchanged"
    assert all(v["paired_max_abs_diff"] == 0.0 for v in same["per_diagnostic"].values())
    shifted = {s: {k: (v + 0.5 if k == "q1_mean" else v) for k, v in d.items()} for s, d in fp32.items()}
    out = pc.compare(_runs(keys, fp32, shifted))
    assert out["verdict"] == "changed"
    assert not out["per_diagnostic"]["q1_mean"]["passes"]
    assert all(v["passes"] for k, v in out["per_diagnostic"].items() if k != "q1_mean")


def test_the_bound_is_four_standard_errors_plus_two_percent_of_the_scale():
    keys = ("q1_mean",)
    a = {0: {"q1_mean": np.array([1.0, 1.0])}, 1: {"q1_mean": np.array([1.0, 3.0])}}
    b = {0: {"q1_mean": np.array([1.0, 2.0])}, 1: {"q1_mean": np.array([1.0, 4.0])}}
    out = pc.compare(_runs(keys, a, b))["per_diagnostic"]["q1_mean"]
    # at the second point: means 2 and 3 (gap 1); variances (ddof 1) 2 and 2 over 2 seeds: se = sqrt(1 + 1)
    se = np.sqrt(2 / 2 + 2 / 2)
    scale = np.mean(np.abs([1, 1, 1, 3, 1, 2, 1, 4]))
    assert out["max_gap_over_bound"] == pytest.approx(1 / (4 * se + 0.02 * scale))
    assert out["passes"]


def test_cql_runs_are_judged_on_cqls_diagnostics():
    keys = pc.KEYS_BY_ALGORITHM["cql"]
    fp32 = _streams(keys, 2.0)
    out = pc.compare(_runs(keys, fp32, fp32))
    assert {"q_rand_mean", "cql_std_q1"} <= set(out["per_diagnostic"])
    assert "q_pseudo_mean" not in out["per_diagnostic"]
    assert set(out["per_diagnostic"]) == set(keys)


def test_alpha_is_cvp_sacs_setting_only(capsys):
    with pytest.raises(SystemExit) as exc:
        pc.main(["--algorithm", "cql", "--alpha", "0.1"])
    assert exc.value.code == 2
    assert "cql_alpha" in capsys.readouterr().err
