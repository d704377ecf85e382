"""Where the training loop's time goes (impls.common.training.PhaseClock): the accounting that
says why train()'s rate falls short of the bare update's in ``nox -s bench``."""

from __future__ import annotations

import json

import pytest

from impls.common import training
from impls.common.training import PhaseClock


class FakeTime:
    """A clock that moves only when told to: the phases' seconds are then known exactly."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def advance(self, dt):
        self.now += dt


@pytest.fixture
def fake_time(monkeypatch):
    clock = FakeTime()
    monkeypatch.setattr(training.time, "perf_counter", clock)
    return clock


def test_timed_counts_only_the_time_spent_producing_each_item(fake_time):
    clock = PhaseClock()

    def updates():
        for i in range(3):
            fake_time.advance(2.0)        # an update batch: 2 s each
            yield i

    for _ in clock.timed("updates", updates()):
        with clock("log"):
            fake_time.advance(0.5)        # the consumer's logging: not the generator's time
        fake_time.advance(0.25)           # untimed work between the phases
    assert clock.seconds["updates"] == 6.0
    assert clock.seconds["log"] == 1.5


def test_summary_other_is_the_untimed_rest_of_the_wall(fake_time):
    clock = PhaseClock()
    with clock("eval"):
        fake_time.advance(3.0)
    with clock("checkpoint"):
        fake_time.advance(1.0)
    s = clock.summary(wall=10.0)
    assert s == {"updates": 0.0, "log": 0.0, "eval": 3.0, "checkpoint": 1.0, "other": 6.0, "total": 10.0}
    assert set(s) == {*training.PHASES, "total"}


def test_a_phase_is_charged_even_when_it_raises(fake_time):
    clock = PhaseClock()
    with pytest.raises(RuntimeError), clock("eval"):
        fake_time.advance(2.0)
        raise RuntimeError("an evaluation that failed")
    assert clock.seconds["eval"] == 2.0


def test_result_json_accounts_for_the_whole_wall_and_the_rate_without_evaluation(tmp_path):
    """A real run (tiny maze, evaluation every 10 updates): the phases add up to the wall time, and
    the rate without evaluation is the updates over the wall minus the evaluation seconds."""
    from tests.test_checkpoints import run

    result = run(tmp_path, 20)
    saved = json.loads((tmp_path / "result.json").read_text())
    t = saved["time_s"]
    assert set(t) == {*training.PHASES, "total"}
    assert all(v >= 0 for v in t.values())
    assert sum(t[k] for k in training.PHASES) == pytest.approx(t["total"], rel=1e-9)
    assert t["total"] == pytest.approx(saved["wall_s_this_call"], rel=1e-12)
    assert t["eval"] > 0 and t["updates"] > 0 and t["checkpoint"] > 0
    assert saved["updates_per_s_excluding_eval"] == pytest.approx(20 / (t["total"] - t["eval"]), rel=1e-9)
    assert saved["updates_per_s"] == pytest.approx(20 / t["total"], rel=1e-9)
    assert result.updates_per_s_excluding_eval == pytest.approx(saved["updates_per_s_excluding_eval"])
    assert result.time_s == pytest.approx(t)


def test_a_resumed_call_times_only_its_own_updates(tmp_path):
    from tests.test_checkpoints import run

    run(tmp_path, 10)
    run(tmp_path, 20)                      # resumes at 10: 10 updates in this call
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["resumed_from"] == 10
    t = saved["time_s"]
    assert saved["updates_per_s_excluding_eval"] == pytest.approx(10 / (t["total"] - t["eval"]), rel=1e-9)

