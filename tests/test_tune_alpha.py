"""cvp-tune-alpha (impls/experiments/tune_alpha.py): successive halving finds the smallest stable α
of the ladder against a fake trainer whose stability threshold is known, drops unstable α, climbs
when every α is unstable, and says when the ladder is too low; and one tiny end-to-end run on
forged data through the reproduction's planner (run files, resumable)."""

from __future__ import annotations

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
