"""The D4RL reproduction end to end on the smoke profile: every Table 1 algorithm trains on
forged data, the report is written, a rerun repeats nothing, and the Ray executor (a local Ray
instance) gives the same runs as training in this process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from impls.experiments import d4rl


def _records(runs_dir: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(runs_dir.glob("*.json"))}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("datasets")


@pytest.fixture(scope="module")
def inline_out(tmp_path_factory, data_dir):
    mp = pytest.MonkeyPatch()
    mp.setenv("CVP_DATASETS_DIR", str(data_dir))
    mp.setenv("MPLBACKEND", "Agg")
    out = tmp_path_factory.mktemp("inline")
    d4rl.run(out, smoke=True, executor="inline", echo=lambda m: None)
    yield out
    mp.undo()


def test_smoke_trains_every_planned_run_and_reports(inline_out):
    planned = d4rl.plan(d4rl.load_profile("smoke"))
    recs = _records(inline_out / "runs")
    assert set(recs) == {r.run_id for r in planned}
    assert {r["algorithm"] for r in recs.values()} >= {"bc", "sac", "cql", "td3_bc", "iql", "cvp_sac"}
    for r in recs.values():
        assert r["updates"] == r["run"]["steps"] and r["dataset"]["source"] == "forged"
        if r["run"]["eval_episodes"]:
            assert r["eval"]["step"][-1] == r["run"]["steps"] and r["final_score"] == r["eval"]["normalized_score"][-1]
    readme = (inline_out / "README.md").read_text()
    assert "Claims" in readme and "Table 1" in readme
    plan = json.loads((inline_out / "plan.json").read_text())
    assert {s["status"] for s in plan["runs"]} == {"done"}


def test_a_rerun_repeats_nothing(inline_out, data_dir, monkeypatch):
    monkeypatch.setenv("CVP_DATASETS_DIR", str(data_dir))
    before = {k: r["finished"] + r["commit"] for k, r in _records(inline_out / "runs").items()}
    lines = []
    d4rl.run(inline_out, smoke=True, executor="inline", echo=lines.append)
    assert {k: r["finished"] + r["commit"] for k, r in _records(inline_out / "runs").items()} == before
    assert any(f"{len(before)}/{len(before)} runs already done" in line for line in lines)


def test_ray_executor_gives_the_runs_of_the_inline_one(inline_out, data_dir, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.setenv("CVP_DATASETS_DIR", str(data_dir))
    d4rl.run(tmp_path, smoke=True, executor="ray", workers=2, echo=lambda m: None)
    a, b = _records(inline_out / "runs"), _records(tmp_path / "runs")
    assert set(a) == set(b)
    for run_id in a:   # same seed, same data, one thread: the same training, whichever process ran it
        assert a[run_id]["fingerprint"] == b[run_id]["fingerprint"]
        assert a[run_id]["final_score"] == b[run_id]["final_score"], run_id
        assert a[run_id]["diagnostics"] == b[run_id]["diagnostics"], run_id
