"""The long profile's decision aids (impls/experiments/d4rl_decisions.py) against hand computations:
the last-five mean, the trend of a gap between straight-line learning curves (its slope is known in
closed form), the seeds a straddling interval would need, the verdict rules of the claims, and the
width check's order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from impls.experiments import d4rl_decisions as dd


def run(algorithm: str, seed: int, steps, scores, planned: int = 100_000, task: str = "hopper-medium",
        groups=("table1",), label: str = "default", hidden=(128, 128, 128)) -> dict:
    return {"run_id": f"{algorithm}__{task}__{label}__seed{seed}", "algorithm": algorithm, "task": task,
            "seed": seed, "label": label, "groups": list(groups), "run": {"steps": planned},
            "updates": int(steps[-1]), "config": {"critic_hidden": list(hidden)},
            "eval": {"step": list(steps), "normalized_score": list(scores)}, "final_score": float(scores[-1])}


STEPS = np.arange(5_000, 100_001, 5_000)


def test_last_five_is_the_mean_of_the_last_five_evaluations():
    r = run("cql", 0, STEPS, np.arange(20.0))                   # scores 0..19: last five 15..19
    assert dd.last_k_mean(r) == pytest.approx(17.0)
    assert dd.final_score(r) == 19.0
    short = run("sac", 0, [5_000, 10_000], [3.0, 1.0])          # a diverged run: what it has
    assert dd.last_k_mean(short) == pytest.approx(2.0)


def test_the_trend_of_two_straight_lines_is_the_difference_of_their_slopes():
    # ours: 10 + 3 per 10k updates; other: 40 + 1 per 10k; gap slope = +2 per 10k, gap < 0: closing
    ours = [run("cvp_sac", s, STEPS, 10 + 3 * STEPS / 1e4 + s) for s in range(3)]
    other = [run("cql", s, STEPS, 40 + 1 * STEPS / 1e4 - s) for s in range(3)]
    t = dd.trend(ours, other, reps=200)
    assert t["slope"] == pytest.approx(2.0)
    assert t["from"] == 70_000 and t["to"] == 100_000 and t["n_evals"] == 7   # the last 30%: 70k..100k
    lo, hi = t["interval"]
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)   # every seed has the same slope
    gap_end = (10 + 30 + 1) - (40 + 10 - 1)                        # mean over seeds at 100k: 41 - 49 = -8
    assert t["gap_at_end"] == pytest.approx(gap_end)
    words = dd.trend_words(t, gap_end)
    assert "still closing" in words and "2.0 per 10k" in words and "40,000 more updates" in words


def test_a_threshold_trend_is_the_mean_curve_minus_the_threshold():
    ours = [run("sac", s, STEPS, 30 - 2 * STEPS / 1e4) for s in range(2)]     # falling 2 per 10k
    t = dd.trend(ours, None, threshold=10.0, reps=100)
    assert t["slope"] == pytest.approx(-2.0) and t["gap_at_end"] == pytest.approx(30 - 20 - 10.0)
    assert "no clear trend" not in dd.trend_words(t, 0.0 - 1e-9)


def test_the_trend_interval_comes_from_the_statistics_module(monkeypatch):
    # one bootstrap convention for every interval of every report: stats.py's
    seen = []
    monkeypatch.setattr(dd.stats, "resampled_interval",
                        lambda statistic, groups, reps, seed: seen.append((len(groups), reps, seed)) or (-1.0, 1.0))
    ours = [run("cvp_sac", s, STEPS, 10 + 3 * STEPS / 1e4 + s) for s in range(3)]
    other = [run("cql", s, STEPS, 40 + 1 * STEPS / 1e4 - s) for s in range(2)]
    assert dd.trend(ours, other, reps=7)["interval"] == (-1.0, 1.0)
    assert dd.trend(ours, None, threshold=5.0, reps=7)["interval"] == (-1.0, 1.0)
    assert seen == [(2, 7, dd.stats.SEED), (1, 7, dd.stats.SEED)]


def test_no_trend_without_three_evaluations_in_the_window():
    ours = [run("cvp_sac", 0, [5_000, 10_000, 80_000, 100_000], [1, 2, 3, 4])]
    assert dd.trend(ours, None, reps=10) is None
    assert "no trend" in dd.trend_words(None, 1.0)


def test_seeds_needed_is_the_normal_interval_rule():
    x, y = [10.0, 20.0, 30.0], [5.0, 10.0, 15.0]
    sd2 = np.var(x, ddof=1) + np.var(y, ddof=1)                   # 100 + 25
    gap = 20.0 - 10.0
    want = math.ceil((1.96 * math.sqrt(sd2) / gap) ** 2)           # n with 1.96 * sqrt(sd2 / n) < gap
    assert dd.seeds_needed(x, y, 0.0) == want == 5
    assert dd.seeds_needed([18.0, 22.0], None, 20.0) is None       # the mean sits on the threshold
    assert dd.seeds_needed([1.0], None, 0.0) is None


@pytest.mark.parametrize("iv,thr,higher,difference,want", [
    ((1.0, 3.0), 0.0, True, True, "yes"), ((-1.0, 3.0), 0.0, True, True, "not decided"),
    ((-3.0, -1.0), 0.0, True, True, "no"), ((0.0, 2.0), 0.0, True, True, "yes"),
    ((21.0, 30.0), 20.0, True, False, "yes"), ((20.0, 30.0), 20.0, True, False, "not decided"),
    ((2.0, 9.0), 10.0, False, False, "yes"), ((2.0, 10.0), 10.0, False, False, "not decided"),
    ((12.0, 19.0), 10.0, False, False, "no"), (None, 0.0, True, True, "not decided")])
def test_verdicts_follow_the_claims_rules(iv, thr, higher, difference, want):
    assert dd.verdict(iv, thr, higher, difference) == want


def test_the_decisions_table_flags_a_disagreement_between_final_and_last_five():
    # ours ends high on its last evaluation but averages low over the last five; the baseline is flat
    ours = [run("cvp_sac", s, STEPS, [10.0] * 19 + [60.0 + s]) for s in range(3)]
    base = [run("cql", s, STEPS, [30.0 + s] * 20) for s in range(3)]
    profile = {"claims": [{"id": "cvp_ge_cql", "rule": "at_least", "tasks": ["hopper-medium"], "ours": "cvp_sac",
                           "baseline": "cql"}]}
    by = {"cvp_sac": ours, "cql": base}
    (row,) = [dd.decide_row(r, reps=300) for r in dd.comparisons(profile, lambda a, t: by[a])]
    assert row["final"]["verdict"] == "yes" and row["final"]["gap"] == pytest.approx(61.0 - 31.0)
    assert row["last5"]["verdict"] == "no" and row["last5"]["gap"] == pytest.approx((40 + 61) / 5 - 31.0)
    assert row["disagree"]
    text = "\n".join(dd.decisions_section(profile, lambda a, t: by[a], reps=300))
    assert "(disagrees)" in text and "disagree on 1 of 1" in text


def test_width_check_order_compares_the_last_common_evaluation(tmp_path):
    steps = [5_000, 10_000, 15_000, 20_000]
    runs = {}
    for alg, narrow, wide in (("cvp_sac", [1, 2, 3, 30], [1, 2, 3, 10]), ("cql", [1, 2, 3, 20], [1, 2, 3, 25])):
        n = run(alg, 0, STEPS, narrow + [40.0] * 16)
        w = run(alg, 0, steps, wide, planned=20_000, groups=("width_check",), label="width256", hidden=(256,) * 3)
        runs[n["run_id"]], runs[w["run_id"]] = n, w
    text = "\n".join(dd.width_check_section(runs, tmp_path, "t_"))
    assert "3×256 cql > cvp_sac; 3×128 cvp_sac > cql" in text and "changes" in text
    assert (tmp_path / "t_width_check.png").exists()


def test_one_seed_gives_a_slope_but_no_interval_and_no_verdict_on_the_trend():
    ours = [run("cvp_sac", 0, STEPS, 10 + 2 * STEPS / 1e4)]
    t = dd.trend(ours, None, threshold=20.0, reps=50)
    assert t["slope"] == pytest.approx(2.0) and t["interval"] is None
    words = dd.trend_words(t, 10.0)
    assert "no interval" in words and "closing" not in words and "widening" not in words
