"""App. H's rule on a finished α ladder (impls/experiments/alpha_rule.py): hand-built run records whose
stability and scores are known, the pick (smallest α stable in every seed), the best α and the
regret checked against closed forms; missing runs, one-seed α, no stable α, and the cvp-tune-alpha
row read from a result.json beside it.

The records' data scale: rewards in [-1, 1], γ = 0.9, μ_Q = 0, mean return-to-go 5, so q_max =
1 / (1 - 0.9) = 10 (impls/common/stability.py) and the value fit is the last mean Q / 5."""

from __future__ import annotations

import json

import pytest

from impls.experiments import alpha_rule, tune_alpha

SCALE = {"r_min": -1.0, "r_max": 1.0, "gamma": 0.9, "mu_q": 0.0, "mean_return_to_go": 5.0}
STEPS = [100 * i for i in range(1, 11)]          # ten logs over a 1,000-update run


def record(alpha, seed, score, *, kind="stable", q_mean=4.0, evals=None):
    """A d4rl run file of CVP-SAC on halfcheetah-medium: ``kind`` "stable" (every Q flat at 4 < q_max),
    "heading" (max Q climbing linearly to 9: within q_max now, past it at twice the run), or
    "diverged" (max Q up to 50 and the trainer's stop at step 700). ``evals``: the normalised scores
    of its evaluations (the last is ``score``)."""
    if kind == "stable":
        q_max = [4.0] * len(STEPS)
    elif kind == "heading":
        q_max = [0.9 * i for i in range(1, 11)]     # slope 0.009 per update: heads to ~18 at 2,000 updates
    else:
        q_max = [5.0 * i for i in range(1, 11)]
    diags = {"step": STEPS, "q1_max": q_max, "q1_mean": [q_mean] * len(STEPS), "qf1_loss": [0.1] * len(STEPS)}
    evals = list(evals) if evals is not None else [0.0, score]
    return {"run_id": f"cvp_sac__halfcheetah-medium__alpha={alpha:g}__seed{seed}", "algorithm": "cvp_sac",
            "task": "halfcheetah-medium", "seed": seed, "sweep": {"alpha": alpha}, "config": {"alpha": alpha},
            "run": {"steps": 1000}, "updates": 700 if kind == "diverged" else 1000,
            "eval": {"step": [100 * (i + 1) for i in range(len(evals))], "normalized_score": evals},
            "diagnostics": diags, "stability_scale": SCALE, "final_score": score,
            "diverged": {"reason": "|Q| past the bound", "step": 700} if kind == "diverged" else None}


def ladder():
    """1e-6: seed 0 stable (50), seed 1 diverged (5) -> not stable in every seed; 1e-4: stable, 30 and 34,
    value fit 0.8; 1e-2: stable, 40 and 44, value fit 0.2 (over-regularised)."""
    return [record(1e-6, 0, 50.0), record(1e-6, 1, 5.0, kind="diverged"),
            record(1e-4, 0, 30.0, evals=[0, 10, 20, 30, 40, 30]), record(1e-4, 1, 34.0),
            record(1e-2, 0, 40.0, q_mean=1.0), record(1e-2, 1, 44.0, q_mean=1.0)]


def test_the_pick_the_best_alpha_and_the_regret_match_hand_computations():
    o = alpha_rule.rule_outcome(ladder())
    assert o["pick"] == 1e-4                      # 1e-6 fails seed 1; 1e-4 is the smallest stable in both
    assert o["best"] == 1e-2                      # means: 1e-6 27.5, 1e-4 32, 1e-2 42
    assert o["regret"] == pytest.approx(42.0 - 32.0)
    # two seeds a side: the bootstrap's extremes are min(best) - max(pick) and max(best) - min(pick), each
    # drawn with probability 1/16 >> 2.5%, so the 95% interval is [40 - 34, 44 - 30]
    assert o["regret_ci"] == pytest.approx([6.0, 14.0])
    assert o["picks_best"] is False and o["complete"] and not o["missing"]
    a4, a2, a6 = o["alphas"][1e-4], o["alphas"][1e-2], o["alphas"][1e-6]
    assert a4["mean"] == pytest.approx(32.0) and a4["mean_ci"] == pytest.approx([30.0, 34.0])
    assert a4["last_evals"][0] == (pytest.approx((10 + 20 + 30 + 40 + 30) / 5), 5)
    assert a4["last_evals"][1] == (pytest.approx((0 + 34) / 2), 2)
    assert a4["value_fits"] == pytest.approx([0.8, 0.8]) and a4["over_regularised"] == [False, False]
    assert a2["value_fits"] == pytest.approx([0.2, 0.2]) and a2["over_regularised"] == [True, True]
    assert a6["stable"] == 1 and not a6["stable_all"]
    assert a6["diverged"] == [False, True] and a6["diverged_step"] == [None, 700]
    assert a6["over_regularised"][1] is None       # the flag is for stable runs only


def test_the_section_says_it_in_words():
    text = "\n".join(alpha_rule.rule_section(ladder(), tune_alpha_dir=None))
    assert text.startswith("## App. H's rule at this budget")
    assert "| 0.0001 | 0, 1 | 30.0, 34.0 | 32.0 [30.0, 34.0] | 26.0, 17.0 (2 evals) | 2 of 2 | 0.80, 0.80 | no, no | no, no |" in text
    assert "| 1e-06 | 0, 1 | 50.0, 5.0 | 27.5 [5.0, 50.0] |" in text and "| 1 of 2 |" in text
    assert "no, yes, at step 700 |" in text
    assert "**The rule's pick**: α = 0.0001" in text and "**The best α by mean final score**: α = 0.01 (mean 42.0)" in text
    assert "= 10.0 [6.0, 14.0]" in text
    assert "At 1,000 updates the rule does not pick the best α: it picks α = 0.0001, and α = 0.01 scores 10.0 more" in text
    assert "α 1e-06, seed 1: " in text and "not stopped as diverged" in text
    assert "[../tune_alpha/README.md](../tune_alpha/README.md)" in text and "cannot stand side by side" in text


def test_an_alpha_heading_out_of_the_value_range_is_not_picked_and_the_best_can_be_the_pick():
    records = [record(1e-6, 0, 10.0), record(1e-6, 1, 12.0, kind="heading"),
               record(1e-4, 0, 60.0), record(1e-4, 1, 64.0), record(1e-2, 0, 40.0), record(1e-2, 1, 44.0)]
    o = alpha_rule.rule_outcome(records)
    assert not o["alphas"][1e-6]["diverged"][1] and not o["alphas"][1e-6]["stable_all"]
    assert o["pick"] == 1e-4 and o["best"] == 1e-4 and o["picks_best"] is True
    assert o["regret"] == 0.0 and o["regret_ci"] is None
    text = "\n".join(alpha_rule.rule_section(records, tune_alpha_dir=None))
    assert "the rule picks the best α of the ladder (α = 0.0001)" in text and "Regret of the pick**: 0" in text
    assert "not heading out: q1_max heads to" in text


def test_ties_in_the_best_mean_go_to_the_smaller_alpha():
    records = [record(1e-4, 0, 30.0), record(1e-4, 1, 40.0), record(1e-2, 0, 35.0), record(1e-2, 1, 35.0)]
    assert alpha_rule.rule_outcome(records)["best"] == 1e-4      # both mean 35 (tune_alpha.Validation.best_alpha)


def test_no_alpha_stable_in_every_seed_picks_none():
    records = [record(1e-6, 0, 5.0, kind="diverged"), record(1e-2, 0, 20.0), record(1e-2, 1, 6.0, kind="diverged")]
    o = alpha_rule.rule_outcome(records)
    assert o["pick"] is None and o["best"] == 1e-2 and o["regret"] is None and o["picks_best"] is None
    assert "ladder is too low" in o["pick_note"]
    text = "\n".join(alpha_rule.rule_section(records, tune_alpha_dir=None))
    assert "**The rule's pick**: none" in text and "the rule picks no α" in text
    # seed 1 of 1e-6 was not run (seed 1 is seen elsewhere): 1 of 4
    assert "Not run: 1 of 4 runs (α 1e-06 seed 1)" in text


def test_missing_runs_and_a_one_seed_alpha():
    records = [r for r in ladder() if not (r["sweep"]["alpha"] == 1e-2 and r["seed"] == 1)]
    planned = [(a, s) for a in (1e-6, 1e-4, 1e-2, 1e-1) for s in (0, 1)]
    o = alpha_rule.rule_outcome(records, planned=planned)
    assert o["missing"] == [(1e-2, 1), (1e-1, 0), (1e-1, 1)] and not o["complete"]
    assert o["pick"] == 1e-4 and o["best"] == 1e-2                 # 40 (one seed) vs 32
    assert o["regret"] == pytest.approx(8.0) and o["regret_ci"] is None
    assert o["alphas"][1e-2]["mean_ci"] is None
    text = "\n".join(alpha_rule.rule_section(records, tune_alpha_dir=None, planned=planned))
    assert "Not run: 3 of 8 runs (α 0.01 seed 1, α 0.1 seed 0, α 0.1 seed 1)" in text
    assert "| 0.01 | 0 | 40.0 | 40.0 (one seed: no interval) |" in text
    assert "| 0.1 | — | not run |" in text
    assert "= 8.0 (one seed on a side: no interval)" in text and "Provisional" in text
    assert alpha_rule.rule_section([], tune_alpha_dir=None, planned=planned)[2].startswith("Not run: 8 of 8 runs")


def test_a_run_without_a_score_leaves_its_alpha_out_of_the_best():
    records = ladder()
    records[1]["final_score"] = None               # 1e-6 seed 1 diverged before its first evaluation
    records[1]["eval"] = {"step": [], "normalized_score": []}
    o = alpha_rule.rule_outcome(records)
    assert o["alphas"][1e-6]["unscored"] == [1] and o["alphas"][1e-6]["mean"] == 50.0
    assert o["best"] == 1e-2 and o["pick"] == 1e-4       # 1e-6's 50 alone does not make it the best
    assert "no score for seed(s) [1]" in "\n".join(alpha_rule.rule_section(records, tune_alpha_dir=None))


def test_one_ladder_only():
    other = record(1e-4, 0, 1.0)
    other["task"] = "hopper-medium"
    with pytest.raises(ValueError, match="one task"):
        alpha_rule.rule_outcome([record(1e-4, 0, 1.0), other])
    with pytest.raises(ValueError, match="appear twice"):
        alpha_rule.rule_outcome([record(1e-4, 0, 1.0), record(1e-4, 0, 2.0)])


def test_the_tune_alpha_row_is_read_from_its_result_json(tmp_path):
    rows = [{"method": tune_alpha.BEST, "alpha": "0.001", "scores": [19.0, 21.0], "mean": 20.0,
             "mean_ci": [19.0, 21.0], "regret": 0.0, "regret_ci": None},
            {"method": tune_alpha.TOOL, "alpha": "1e-06", "scores": [3.0, 4.0], "mean": 3.5,
             "mean_ci": [3.0, 4.0], "regret": 16.5, "regret_ci": [15.0, 18.0]}]
    fixed = {a: [] for a in ("1e-06", "0.0001", "0.001", "0.01")}
    (tmp_path / "halfcheetah-medium").mkdir()
    (tmp_path / "halfcheetah-medium" / "result.json").write_text(json.dumps(
        {"task": "halfcheetah-medium", "algorithm": "cvp_sac",
         "validation": {"steps": 4000, "seeds": [0, 1], "rows": rows, "fixed": fixed}}))
    text = "\n".join(alpha_rule.rule_section(ladder(), tune_alpha_dir=tmp_path))
    assert ("| 4,000 updates (cvp-tune-alpha validation) | 2 | 1e-06, 0.0001, 0.001, 0.01 | 1e-06 | 0.001 (20.0) "
            "| 16.5 [15.0, 18.0] | [../tune_alpha/halfcheetah-medium/result.json]"
            "(../tune_alpha/halfcheetah-medium/result.json) |") in text
    assert "| 1,000 updates (this report) | 2 | 1e-06, 0.0001, 0.01 | 0.0001 | 0.01 (42.0) | 10.0 [6.0, 14.0] |" in text
    assert "The ladders differ" in text
    empty = tmp_path / "none"
    empty.mkdir()
    assert "No cvp-tune-alpha validation of halfcheetah-medium" in "\n".join(
        alpha_rule.rule_section(ladder(), tune_alpha_dir=empty))
