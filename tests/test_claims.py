"""The claims engine (impls.experiments.claims): claims as data, decided by named rules, for the GP
experiments and the D4RL profiles alike."""

from __future__ import annotations

import pytest

from impls.experiments import claims, d4rl_report_claims, gp_report_claims, gp_report_runs


def test_both_experiments_register_their_rules_in_one_registry():
    for name in ("collapse", "at_least", "alpha_diagnostics", "compare_settings",          # D4RL profiles
                 "reach_all", "fail_to_reach", "td3_diverges", "sweep_counts", "in_support",  # GP checks
                 "hanging_std_ratio", "probe_action", "deep_reach", "deep_probe"):
        assert name in claims.RULES, name
    assert d4rl_report_claims.evaluate_claim.__module__ == "impls.experiments.d4rl_report_claims"


def test_every_gp_check_names_a_known_rule_and_a_paper_claim():
    paper_ids = {c["id"] for c in __import__("json").loads(gp_report_runs.PAPER_CLAIMS.read_text())["claims"]}
    checks = gp_report_claims.load_checks()
    assert len({c["id"] for c in checks}) == len(checks)                   # ids are unique
    for c in checks:
        assert c["rule"] in claims.RULES and c["paper"] in paper_ids, c["id"]


def test_unknown_rule_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown rule 'beats_all' \(known: .*reach_all"):
        claims.evaluate({"id": "x", "rule": "beats_all"}, claims.Evidence(runs={}))


def test_a_rule_name_cannot_be_taken_twice_and_rows_have_one_shape():
    with pytest.raises(ValueError, match="defined twice"):
        claims.rule("reach_all")(lambda c, ev: [])
    claims.rule("_test_bad_row")(lambda c, ev: [{"id": "x"}])
    try:
        with pytest.raises(TypeError, match="without"):
            claims.evaluate({"id": "x", "rule": "_test_bad_row"}, claims.Evidence(runs={}))
    finally:
        del claims.RULES["_test_bad_row"]


def _maze_run(seed, reached, support_min):
    return {"run_id": f"maze_cvp_datasetgoal_directed_torch_seed{seed}", "kind": "maze_cvp", "framework": "torch",
            "seed": seed, "params": {"dataset": "goal_directed"}, "config": {"steps": 1000},
            "reached_goal": reached, "n_starts": 75, "support_fraction_mean": 0.99, "support_fraction_min": support_min}


def test_gp_checks_decide_from_the_runs_they_select():
    check = {"id": "c", "paper": "maze_goal", "rule": "reach_all", "claim": "reaches",
             "select": {"kind": "maze_cvp", "dataset": "goal_directed"}}
    ev = lambda *rs: claims.Evidence(runs={r["run_id"]: r for r in rs}, configs={"mountain_car": {"expert": "e", "actor_input": "raw"}})  # noqa: E731
    (row,) = claims.evaluate(check, ev(_maze_run(0, 75, 1.0), _maze_run(1, 75, 0.9)))
    assert row["reproduced"] == "yes" and row["we_get"] == "75/75, 75/75" and row["runs"].startswith("2 seeds")
    (row,) = claims.evaluate(check, ev(_maze_run(0, 75, 1.0), _maze_run(1, 74, 1.0)))
    assert row["reproduced"] == "no"                                    # one seed misses one start
    (row,) = claims.evaluate({**check, "rule": "in_support"}, ev(_maze_run(0, 75, 1.0), _maze_run(1, 75, 0.9)))
    assert row["reproduced"] == "no"                                    # one seed leaves the support
    (row,) = claims.evaluate(check, ev())
    assert row["we_get"] == "not run" and row["reproduced"].startswith("not decided")   # no run: no verdict
