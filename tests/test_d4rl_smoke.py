"""The D4RL reproduction end to end on the smoke profile: every Table 1 algorithm trains on
forged data, the report is written, a rerun repeats nothing, and the Ray executor (a local Ray
instance) gives the same runs as training in this process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from impls.experiments import d4rl, d4rl_profiles, runs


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
    readme = (inline_out / "smoke.md").read_text()
    assert "Claims" in readme and "Table 1" in readme
    assert "[smoke.md](smoke.md)" in (inline_out / "README.md").read_text()     # the directory's index
    plan = json.loads((inline_out / "plan_smoke.json").read_text())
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
    try:
        d4rl.run(tmp_path, smoke=True, executor="ray", workers=2, echo=lambda m: None)
    except runs.RayUnavailableError as err:   # Ray itself cannot run a task on this machine
        pytest.skip(f"Ray runs no task here: {err}")
    a, b = _records(inline_out / "runs"), _records(tmp_path / "runs")
    assert set(a) == set(b)
    for run_id in a:   # same seed, same data, one thread: the same training, whichever process ran it
        assert a[run_id]["fingerprint"] == b[run_id]["fingerprint"]
        assert a[run_id]["final_score"] == b[run_id]["final_score"], run_id
        assert a[run_id]["diagnostics"] == b[run_id]["diagnostics"], run_id


def test_a_ray_that_runs_no_task_is_an_error_not_a_hang(data_dir, tmp_path, monkeypatch):
    """The executor's first task is an empty probe; if Ray has not run it within
    CVP_RAY_START_TIMEOUT_S the run stops with RayUnavailableError (here: a microsecond, which
    no task round trip meets), no run file is written and the local Ray is shut down."""
    ray = pytest.importorskip("ray")
    monkeypatch.setenv("CVP_DATASETS_DIR", str(data_dir))
    monkeypatch.setenv("CVP_RAY_START_TIMEOUT_S", "1e-6")
    with pytest.raises(runs.RayUnavailableError, match="ran no task in 0 s"):
        d4rl.run(tmp_path, smoke=True, executor="ray", workers=1, echo=lambda m: None)
    assert not list((tmp_path / "runs").glob("*.json"))
    assert not ray.is_initialized()


def test_a_ray_temp_dir_inside_the_virtualenv_is_refused_before_ray_starts(data_dir, tmp_path, monkeypatch):
    """Ray's workers refuse a temp dir inside $VIRTUAL_ENV and ray.init then waits for ever (nox's
    session.create_tmp() set TMPDIR there and CI hung): the executor says so before starting Ray."""
    import tempfile

    ray = pytest.importorskip("ray")
    venv = tmp_path / "venv"
    (venv / "tmp").mkdir(parents=True)
    monkeypatch.setenv("CVP_DATASETS_DIR", str(data_dir))
    monkeypatch.setenv("VIRTUAL_ENV", str(venv))
    monkeypatch.delenv("RAY_TMPDIR", raising=False)
    monkeypatch.setenv("TMPDIR", str(venv / "tmp"))
    monkeypatch.setattr(tempfile, "tempdir", None)          # gettempdir() reads TMPDIR again
    with pytest.raises(runs.RayUnavailableError, match="inside the virtual environment"):
        d4rl.run(tmp_path / "out", smoke=True, executor="ray", workers=1, echo=lambda m: None)
    assert not ray.is_initialized()
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "ray"))   # Ray's own override, outside it: accepted
    runs._check_ray_temp_dir()


VMAP_PROFILE = """
steps: 20
eval_every: 20
eval_episodes: 1
log_every: 10
checkpoint_every: 10
seeds: [0, 1]
bootstrap_reps: 50
overrides:
  sac: {actor_hidden: [16, 16], critic_hidden: [16, 16], batch_size: 32}
  bc: {hidden: [16, 16], batch_size: 32}
datasets:
  hopper-medium: {id: forged/hopper-medium-v0, size: 2000, ref_episodes: 5}
groups:
  table1: {tasks: [hopper-medium], algorithms: [bc, sac, cvp_sac]}
"""


def test_jax_seed_batches_train_each_seed_as_its_own_run(data_dir, tmp_path, monkeypatch):
    """``--framework jax --vmap-seeds``: the runs the jax trainer implements (CVP-SAC, naive SAC)
    train their two seeds as one vmapped batch, every other run alone with torch; each seed still
    gets its own run file, and its training matches the same run trained alone (to float32
    rounding: the batched products may sum in another order)."""
    pytest.importorskip("jax")
    monkeypatch.setenv("CVP_DATASETS_DIR", str(data_dir))
    (tmp_path / "full.yaml").write_text((d4rl.PROFILE_DIR / "full.yaml").read_text())   # the report's projection
    monkeypatch.setattr(d4rl_profiles, "PROFILE_DIR", tmp_path)
    (tmp_path / "vmap.yaml").write_text(VMAP_PROFILE)
    planned = d4rl.plan(d4rl.load_profile("vmap") | {"jax_where_supported": True})
    work = d4rl.as_runs(planned, vmap_seeds=True)
    batches = {r.run_id: [m[0] for m in r.members] for r in work if r.members}
    assert batches == {f"{a}__hopper-medium__default__seeds0-1": [f"{a}__hopper-medium__default__seed{s}" for s in (0, 1)]
                       for a in ("sac", "cvp_sac")}
    assert len(work) == 4                                           # two batches + bc's two seeds

    lines = []
    d4rl.run(tmp_path / "vmap", profile="vmap", executor="inline", framework="jax", vmap_seeds=True, echo=lines.append)
    d4rl.run(tmp_path / "single", profile="vmap", executor="inline", framework="jax", echo=lambda m: None)
    batched, single = _records(tmp_path / "vmap" / "runs"), _records(tmp_path / "single" / "runs")
    assert set(batched) == set(single) == {r.run_id for r in planned}
    for run_id, rec in batched.items():
        jax_run = rec["algorithm"] in ("sac", "cvp_sac")
        assert rec["framework"] == ("jax" if jax_run else "torch") and ("seed_batch" in rec) == jax_run
        assert rec["fingerprint"] == single[run_id]["fingerprint"]
        for key, values in single[run_id]["diagnostics"].items():
            assert rec["diagnostics"][key] == pytest.approx(values, rel=1e-4, abs=1e-6), (run_id, key)
    # resume: a rerun finds every member done
    d4rl.run(tmp_path / "vmap", profile="vmap", executor="inline", framework="jax", vmap_seeds=True, echo=lines.append)
    assert any("4/4 runs already done" in line for line in lines)
    with pytest.raises(ValueError, match="add --framework jax"):
        d4rl.run(tmp_path / "x", profile="vmap", executor="inline", vmap_seeds=True, echo=lambda m: None)
