"""Runs that outlast the machine (issue 34, impls/experiments/campaign.py): a d4rl run cut half-way,
its checkpoint parked in the tracked store, and resumed on a "fresh machine" that has nothing but
the store (no work dir) ends with exactly the parameters, optimiser state and metric lines of an
uncut run; a damaged parked copy is refused; a finished run's parked copy is deleted; git tracks
the store despite .gitignore's checkpoint rules. Also: the calibration's projection arithmetic and
--pin-cores."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from impls.experiments import calibration, campaign, d4rl, runs

ROOT = Path(__file__).resolve().parents[1]


def _profile(steps: int) -> dict:
    prof = d4rl.load_profile("smoke")
    prof["groups"] = {"table1": {"tasks": ["hopper-medium"], "algorithms": ["cvp_sac"]}}
    prof["steps"], prof["checkpoint_every"], prof["eval_every"], prof["log_every"] = steps, 20, 20, 10
    return prof


def _run(steps: int) -> d4rl.D4RLRun:
    (run,) = d4rl.plan(_profile(steps))
    return run


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    d = tmp_path_factory.mktemp("datasets")
    mp.setenv("CVP_DATASETS_DIR", str(d))
    yield d
    mp.undo()


def _train(run, out_dir: Path) -> dict:
    record, _ = d4rl.execute_run(run, work_dir=out_dir / "runs" / "_work")
    return record


def _work(run, out_dir: Path) -> Path:
    return out_dir / "runs" / "_work" / f"{run.run_id}-{run.work_key}"


def _state(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)["agent"]


def _assert_same(a: dict, b: dict, where: str = "") -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            _assert_same(a[k], b[k], f"{where}.{k}")
        elif isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), f"{where}.{k} differs"
        else:
            assert a[k] == b[k], f"{where}.{k} differs"


@pytest.fixture(scope="module")
def uncut(tmp_path_factory, data_dir):
    out = tmp_path_factory.mktemp("uncut")
    _train(_run(40), out)
    return out


def test_a_parked_run_resumes_on_a_fresh_machine_exactly_as_an_uncut_run(uncut, tmp_path, data_dir, capfd):
    full, half = _run(40), _run(20)
    assert full.work_key == half.work_key and full.fingerprint != half.fingerprint
    old_machine = tmp_path / "old"
    _train(half, old_machine)                                   # cut at 20 of 40 updates
    (meta,) = campaign.park(old_machine, [full], echo=lambda m: None)
    assert meta["step"] == 20 and meta["steps"] == 40
    stored = campaign.store_dir(old_machine) / f"{full.run_id}-{full.work_key}"
    assert sorted(p.name for p in stored.iterdir()) == sorted([*campaign.PARKED_FILES, campaign.PARKED_META])
    assert campaign.park(old_machine, [full], echo=lambda m: None) == []       # nothing newer: not parked again

    new_machine = tmp_path / "new"                             # a fresh clone: only the tracked store
    shutil.copytree(campaign.store_dir(old_machine), campaign.store_dir(new_machine))
    assert not (new_machine / "runs").exists()
    record = _train(full, new_machine)
    assert "resuming from the parked checkpoint at step 20" in capfd.readouterr().err
    assert record["updates"] == 40 and record["eval"]["step"] == [20, 40]
    # it trained 20 updates here, from the parked step (a run from scratch would end equal too)
    assert json.loads((_work(full, new_machine) / "result.json").read_text())["resumed_from"] == 20
    _assert_same(_state(_work(full, uncut) / "checkpoint.pt"), _state(_work(full, new_machine) / "checkpoint.pt"))
    assert ((_work(full, uncut) / "metrics.jsonl").read_text()
            == (_work(full, new_machine) / "metrics.jsonl").read_text())

    runs.write_result(new_machine / "runs", {**record, "run_id": full.run_id, "fingerprint": full.fingerprint}, None)
    assert campaign.prune(new_machine, [full], echo=lambda m: None) == [f"{full.run_id}-{full.work_key}"]
    assert not campaign.store_dir(new_machine).exists()          # the commit adding the run file removes it


def test_a_damaged_parked_checkpoint_is_refused_and_changes_nothing(tmp_path, data_dir):
    full, half = _run(40), _run(20)
    _train(half, tmp_path)
    campaign.park(tmp_path, [full], echo=lambda m: None)
    shutil.rmtree(tmp_path / "runs")
    ck = campaign.store_dir(tmp_path) / f"{full.run_id}-{full.work_key}" / "checkpoint.pt"
    blob = bytearray(ck.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    ck.write_bytes(bytes(blob))
    with pytest.raises(campaign.ParkedCheckpointDamaged, match=r"damaged.*git checkout"):
        campaign.unpark_run(full, tmp_path / "runs" / "_work", echo=lambda m: None)
    assert not (tmp_path / "runs").exists()


def test_a_work_dir_ahead_of_the_parked_copy_is_kept(tmp_path, data_dir):
    full, half = _run(40), _run(20)
    _train(half, tmp_path)
    campaign.park(tmp_path, [full], echo=lambda m: None)
    _train(full, tmp_path)                                      # this machine went on to 40
    assert campaign.unpark_run(full, tmp_path / "runs" / "_work", echo=lambda m: None) is None
    assert torch.load(_work(full, tmp_path) / "checkpoint.pt", weights_only=False)["step"] == 40


def test_pruning_the_last_parked_run_keeps_a_linked_store(tmp_path):
    # a campaign run from a worktree links checkpoints/ to the main checkout's: pruning its last
    # parked run must delete the run's folder and leave the link (rmdir on a link raises)
    target = tmp_path / "main_checkpoints"
    (target / "some_run-key").mkdir(parents=True)
    out = tmp_path / "worktree"
    out.mkdir()
    (out / campaign.STORE).symlink_to(target, target_is_directory=True)
    assert campaign.prune(out, [], echo=lambda m: None) == []          # no planned run: nothing to prune
    shutil.rmtree(target / "some_run-key")
    assert campaign.prune(out, [], echo=lambda m: None) == []          # an empty linked store stays
    assert (out / campaign.STORE).is_symlink() and target.is_dir()
    plain = tmp_path / "plain"
    (plain / campaign.STORE).mkdir(parents=True)
    campaign.prune(plain, [], echo=lambda m: None)
    assert not (plain / campaign.STORE).exists()                       # a plain empty store goes


def test_git_tracks_parked_checkpoints_but_not_work_dirs():
    def ignored(path: str) -> bool:
        return subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT, check=False).returncode == 0

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    assert not ignored("reports/d4rl_long/checkpoints/cvp_sac__hopper-medium__default__seed0-0123/checkpoint.pt")
    assert not ignored("reports/d4rl_long/checkpoints/cvp_sac__hopper-medium__default__seed0-0123/metrics.jsonl")
    assert ignored("reports/d4rl_long/runs/_work/cvp_sac__hopper-medium__default__seed0-0123/checkpoint.pt")
    assert ignored("somewhere/checkpoint.pt")


def test_the_long_plan_is_seed_major_and_longest_first():
    prof = d4rl.load_profile("long")
    planned = d4rl.plan(prof, resolve_data=False)
    order = d4rl.execution_order(planned, prof)
    seeds = [r.seed for r in order]
    assert seeds == sorted(seeds)                               # every seed-0 run before any seed-1 run
    assert order[0].algorithm == "cql" and order[0].settings["steps"] == 100_000
    assert sum(1 for r in planned if r.task == "hopper-medium" and "table1" in r.groups) == 18
    assert sum(1 for r in planned if r.task == "hopper-medium-replay") == 6
    assert sum(1 for r in planned if "fig10" in r.groups) == 6
    assert all(list(r.settings["critic_hidden"]) == [128, 128, 128] for r in planned
               if r.algorithm in ("cvp_sac", "sac", "cql") and "width_check" not in r.groups)
    assert {tuple(r.settings["critic_hidden"]) for r in planned if "width_check" in r.groups} == {(256, 256, 256)}


# ----------------------------------------------------------------------------- calibration


def test_projection_is_updates_over_the_calibrated_rates_plus_evaluations():
    prof = d4rl.load_profile("long")
    planned = d4rl.plan(prof, resolve_data=False)
    shapes = calibration.shapes(planned)
    calib = {"shapes": {s: {"one_worker": 20.0, "two_workers": [15.0, 15.0], "two_worker_speedup": 1.5}
                        for s in shapes}}
    run = next(r for r in planned if r.algorithm == "cvp_sac" and r.task == "hopper-medium" and r.seed == 0
               and r.label == "default")
    remaining = {run.run_id: 36_000}
    p = calibration.projection(calib, planned, remaining, {"cvp_sac/hopper": 10.0})
    # by hand: 36,000 updates at 20/s = 1800 s, at 15/s = 2400 s; 36,000 / 5,000 -> 8 evaluations x 10 s
    assert p["one_worker_wall_h"] == pytest.approx((1800 + 80) / 3600)
    assert p["two_workers_worker_h"] == pytest.approx((2400 + 80) / 3600)
    assert p["two_workers_wall_h"] == pytest.approx((2400 + 80) / 3600 / 2)
    assert p["missing"] == []


def test_shapes_share_fig10_alphas_and_split_widths():
    planned = d4rl.plan(d4rl.load_profile("long"), resolve_data=False)
    shapes = calibration.shapes(planned)
    assert "cvp_sac/halfcheetah/128x128x128" in shapes and "cvp_sac/hopper/256x256x256" in shapes
    assert "cql/hopper/128x128x128" in shapes and "bc/hopper/256x256" in shapes
    assert len(shapes) == 9


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux and 2 cores")
def test_pinned_local_workers_each_run_on_a_core_of_their_own(tmp_path):
    executor = runs.make_executor("local", workers=2, pin_cores=True)
    todo = [runs.Run(f"r{i}", "fp", "tests.test_campaign:_report_affinity", (i,), arrays=False) for i in range(4)]
    out = {run.run_id: res[0] for run, res, err in executor.map(todo, tmp_path) if err is None}
    assert len(out) == 4
    cores = {tuple(r["worker"]["affinity"]) for r in out.values()}
    assert cores <= {(c,) for c in runs.usable_cores()[:2]} and all(len(c) == 1 for c in cores)
    assert all(r["worker"]["pinned"] and r["worker"]["pool_workers"] == 2 for r in out.values())


def test_pinning_more_workers_than_cores_is_a_clear_error():
    with pytest.raises(ValueError, match="needs 99 cores"):
        runs.make_executor("local", workers=99, pin_cores=True)
    with pytest.raises(ValueError, match="local executor"):
        runs.make_executor("inline", pin_cores=True)


def _report_affinity(i, *, work_dir):
    return {"i": i, "seen": json.dumps(sorted(os.sched_getaffinity(0)))}, None
