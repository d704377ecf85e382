"""cvp-tune-alpha (impls/experiments/tune_alpha.py): successive halving finds the smallest stable α
of the ladder against a fake trainer whose stability threshold is known, drops unstable α, climbs
when every α is unstable, and says when the ladder is too low; and one tiny end-to-end run on
forged data through the reproduction's planner (run files, resumable)."""

from __future__ import annotations

import math

import pytest

from impls.common.stability import Verdict
from impls.experiments import tune_alpha


def fake(threshold, unstable_seeds=(), calls=None):
    """A trainer: α >= threshold is stable, except seeds listed in unstable_seeds at α == threshold."""
    def evaluate(alphas, seeds, steps):
        if calls is not None:
            calls.append((tuple(alphas), tuple(seeds), steps))
        return {a: [(s, Verdict(a >= threshold and not (a == threshold and s in unstable_seeds)), None) for s in seeds]
                for a in alphas}
    return evaluate


LADDER = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


def test_the_smallest_stable_alpha_of_the_ladder_is_chosen():
    calls = []
    result = tune_alpha.successive_halving(LADDER, fake(1e-4, calls=calls), rounds=3, eta=2, first_steps=100,
                                           seeds=(1, 2, 2))
    assert result.chosen == 1e-4
    # round 1: all six at 100 updates, one seed; the stable are 1e-4 ... 1e-1, the smallest half go on
    assert calls[0] == (LADDER, (0,), 100)
    assert calls[1] == ((1e-4, 1e-3), (0, 1), 200)
    assert calls[2] == ((1e-4,), (0, 1), 400)


def test_an_alpha_unstable_in_one_seed_drops_out():
    result = tune_alpha.successive_halving(LADDER, fake(1e-4, unstable_seeds=(1,)), rounds=2, first_steps=10,
                                           seeds=(1, 2))
    assert result.chosen == 1e-3             # 1e-4 fails seed 1 of round 2
    assert not result.rounds[1].stable(1e-4) and result.rounds[1].stable(1e-3)


def test_no_stable_alpha_climbs_and_then_says_the_ladder_is_too_low():
    result = tune_alpha.successive_halving((1e-6, 1e-5), fake(1.0), rounds=2, first_steps=10)
    assert result.chosen is None and "ladder is too low" in result.note
    climbing = tune_alpha.successive_halving((1e-6, 1e-5, 1e-2, 1e-1), fake(1e-2), rounds=2, first_steps=10,
                                             seeds=(1, 1))
    assert climbing.chosen == 1e-2


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="positive"):
        tune_alpha.successive_halving((0.0, 1e-3), fake(1e-3))
    with pytest.raises(ValueError, match="eta >= 2"):
        tune_alpha.successive_halving(LADDER, fake(1e-3), eta=1)


def test_end_to_end_on_forged_data_writes_its_report_and_resumes(tmp_path, monkeypatch):
    """Two α, 20 then 40 updates at width 16 on 2000 forged hopper-random transitions: a report
    with every verdict; a rerun trains nothing (the run files are read)."""
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "datasets"))
    argv = ["hopper-random", "--alphas", "1e-3", "1e-1", "--rounds", "2", "--first-steps", "20", "--seeds", "1",
            "--width", "16", "--data", "forged/hopper-random-v0", "--data-size", "2000", "--executor", "inline",
            "--out", str(tmp_path / "t")]
    status = tune_alpha.main(argv)
    out = tmp_path / "t" / "hopper-random"
    report = (out / "README.md").read_text()
    assert status in (0, 1) and "## Round 1: 20 updates, seeds [0]" in report and "| 0.001 |" in report
    runs = sorted((out / "runs").glob("*.json"))
    assert len(runs) >= 3                                   # round 1: two α; round 2: at least one
    stamps = [p.stat().st_mtime_ns for p in runs]
    assert tune_alpha.main(argv) == status
    assert [p.stat().st_mtime_ns for p in sorted((out / "runs").glob("*.json"))] == stamps


def test_on_the_deep_maze_with_ground_truth_beside_the_verdicts(tmp_path):
    """One round of two α on App. F's maze (20 updates, width 16): each verdict with the score the
    tool does not use (share reaching the goal x share of steps in support)."""
    argv = ["maze/goal_directed", "--alphas", "1e-3", "1e-1", "--rounds", "1", "--first-steps", "20", "--seeds", "1",
            "--width", "16", "--executor", "inline", "--out", str(tmp_path)]
    status = tune_alpha.main(argv)
    report = (tmp_path / "maze_goal_directed" / "README.md").read_text()
    assert status in (0, 1) and "## Round 1: 20 updates, seeds [0]" in report
    row = next(line for line in report.splitlines() if line.startswith("| 0.1 |"))
    assert float(row.rstrip(" |").rsplit("|", 1)[1]) >= 0.0                 # a score in [0, 100]
    assert tune_alpha.main(["maze/nowhere", "--out", str(tmp_path)]) == 2   # unknown maze dataset: an error


def scored(threshold, score_of, final_of=None):
    """A trainer with ground truth: α >= threshold is stable; the score is score_of(α, seed, adaptive);
    an adaptive run ends at final_of(α)."""
    def evaluate(alphas, seeds, steps, adaptive=False):
        return {a: [(s, Verdict(a >= threshold), score_of(a, s, adaptive),
                     (final_of(a) if adaptive and final_of else a)) for s in seeds] for a in alphas}
    return evaluate


def test_validation_regret_against_hand_computed_means(tmp_path):
    """Scores peak at α = 1e-3; the rule picks 1e-4 (the smallest stable): its regret is the hand-computed
    difference of the seed means, the paper's α (1e-2) and the adaptive α likewise; the tuning's cost
    counts every round's updates."""
    ladder = (1e-5, 1e-4, 1e-3, 1e-2)
    table = {1e-5: 10.0, 1e-4: 40.0, 1e-3: 60.0, 1e-2: 30.0}
    evaluate = scored(1e-4, lambda a, s, adaptive: (55.0 + s if adaptive else table[a] + 2 * s), lambda a: 7e-4)
    result = tune_alpha.successive_halving(ladder, evaluate, rounds=2, eta=2, first_steps=100, seeds=(1, 2))
    assert result.chosen == 1e-4
    val = tune_alpha.validate(result, evaluate, ladder=ladder, seeds=range(3), paper_alpha=1e-2,
                              adaptive_start=1e-4)
    # seed means: table[a] + 2 * mean(0, 1, 2) = table[a] + 2; adaptive: 55 + 1
    assert val.steps == 200 and val.best_alpha() == 1e-3
    rows = {r["method"]: r for r in tune_alpha.regret_rows(result, val)}
    assert rows[tune_alpha.BEST]["regret"] == 0.0
    assert rows[tune_alpha.TOOL]["regret"] == pytest.approx((60 + 2) - (40 + 2))
    assert rows[tune_alpha.PAPER]["regret"] == pytest.approx((60 + 2) - (30 + 2))
    assert rows[tune_alpha.ADAPTIVE]["regret"] == pytest.approx((60 + 2) - 56)
    assert "0.0007" in rows[tune_alpha.ADAPTIVE]["alpha"]
    # intervals: the best α's seeds are 60, 62, 64 and the tool's 40, 42, 44, so every bootstrap difference
    # lies in [60 - 44, 64 - 40]; the best row has no regret interval (0 by definition)
    low, high = rows[tune_alpha.TOOL]["regret_ci"]
    assert 16.0 <= low < 20.0 < high <= 24.0 and rows[tune_alpha.BEST]["regret_ci"] is None
    assert 40.0 <= rows[tune_alpha.TOOL]["mean_ci"][0] < 42.0 < rows[tune_alpha.TOOL]["mean_ci"][1] <= 44.0
    assert f"20.0 [{low:.1f}, {high:.1f}]" in tune_alpha.regret_markdown(result, val)
    # round 1: 4 α x 1 seed x 100; round 2: the smallest half of the 3 stable (2 α) x 2 seeds x 200
    assert val.tuning_updates == 4 * 100 + 2 * 2 * 200
    text = tune_alpha.rule_failures(result, val)
    assert "it chose 0.0001" in text and "the best fixed α is 0.001" in text

    # the index gathers the task's table from result.json
    task_dir = tmp_path / "fake_task"
    task_dir.mkdir()
    (task_dir / "result.json").write_text(__import__("json").dumps(
        {"task": "fake/task", "algorithm": "cvp_td3", "validation": tune_alpha.validation_json(result, val)}))
    index = tune_alpha.write_index(tmp_path).read_text()
    line = next(x for x in index.splitlines() if x.startswith("| fake/task"))
    assert "| 3 × 200 |" in line and "0.001 (62.0)" in line and "0.0001: 20.0" in line and "6.0× one run" in line   # (400 + 800) / 200


def test_validation_where_the_rule_is_right_and_without_ground_truth():
    ladder = (1e-4, 1e-3)
    evaluate = scored(1e-4, lambda a, s, adaptive: 50.0 if a == 1e-4 else 20.0)
    result = tune_alpha.successive_halving(ladder, evaluate, rounds=1, first_steps=10, seeds=(1,))
    val = tune_alpha.validate(result, evaluate, ladder=ladder, seeds=range(2), paper_alpha=1e-3, adaptive_start=1e-4)
    assert tune_alpha.rule_failures(result, val).startswith("nowhere")
    blind = scored(1e-4, lambda a, s, adaptive: None)
    val = tune_alpha.validate(result, blind, ladder=ladder, seeds=range(1), paper_alpha=1e-3, adaptive_start=1e-4)
    with pytest.raises(ValueError, match="--eval-episodes"):
        tune_alpha.regret_rows(result, val)


def test_validate_seeds_on_a_d4rl_task_needs_the_ground_truth(tmp_path, capsys):
    assert tune_alpha.main(["hopper-medium", "--validate-seeds", "2", "--out", str(tmp_path)]) == 2
    assert "--eval-episodes" in capsys.readouterr().err


def test_validation_end_to_end_on_the_deep_maze(tmp_path):
    """--validate-seeds on the maze (20 updates, width 16): the task's report gets its regret table and
    the index a row; the adaptive α's run logs the α it moved to."""
    argv = ["maze/goal_directed", "--algorithm", "cvp_td3", "--alphas", "1e-3", "1e-1", "--rounds", "1",
            "--first-steps", "20", "--seeds", "1", "--width", "16", "--validate-seeds", "1", "--adaptive-lr", "0.1",
            "--executor", "inline", "--out", str(tmp_path)]
    status = tune_alpha.main(argv)
    report = (tmp_path / "maze_goal_directed" / "README.md").read_text()
    assert status in (0, 1) and "## Regret: 1 seeds × 20 updates each" in report
    assert "| the paper's α | 0.001 |" in report
    result = __import__("json").loads((tmp_path / "maze_goal_directed" / "result.json").read_text())
    adaptive = result["validation"]["adaptive"][0]
    assert adaptive["final_alpha"] is not None and adaptive["final_alpha"] != pytest.approx(0.01)  # sqrt(1e-3 * 1e-1)
    assert "| maze/goal_directed (cvp_td3) | 1 × 20 |" in (tmp_path / "README.md").read_text()


def test_where_every_alpha_is_stable_and_flagged_the_failure_note_says_so():
    """Every α stable and every run over-regularised (value fit 0.1-0.2, the smallest α included): the note
    says that the rule could not separate the ladder at this budget and that the flag reads the budget;
    neither sentence appears when one α is unstable or one run fits the data."""
    ladder = (1e-5, 1e-4, 1e-3)

    def evaluate(alphas, seeds, steps, adaptive=False):
        return {a: [(s, Verdict(True, [], True, 0.1 + 0.1 * s), 10.0 * math.log10(a / 1e-6), a) for s in seeds]
                for a in alphas}

    result = tune_alpha.successive_halving(ladder, evaluate, rounds=1, first_steps=10, seeds=(2,))
    val = tune_alpha.validate(result, evaluate, ladder=ladder, seeds=range(2), paper_alpha=1e-3, adaptive_start=1e-4)
    text = tune_alpha.rule_failures(result, val)
    assert result.chosen == 1e-5 and "cannot separate them" in text and "at 10 updates" in text
    assert "value fits 0.10–0.20" in text and "reads the budget" in text
    assert "| 1e-05 | yes, yes | 0.10, 0.20 |" in tune_alpha.regret_markdown(result, val)

    def evaluate_fit(alphas, seeds, steps, adaptive=False):   # the smallest α unstable; the largest fits the data
        return {a: [(s, Verdict(a > 1e-5, [], None if a == 1e-5 else a < 1e-3, 0.9 if a == 1e-3 else 0.1),
                     10.0 * math.log10(a / 1e-6), a) for s in seeds] for a in alphas}

    result = tune_alpha.successive_halving(ladder, evaluate_fit, rounds=1, first_steps=10, seeds=(2,))
    val = tune_alpha.validate(result, evaluate_fit, ladder=ladder, seeds=range(2), paper_alpha=1e-3,
                              adaptive_start=1e-4)
    text = tune_alpha.rule_failures(result, val)
    assert "cannot separate" not in text and "reads the budget" not in text
