"""Live logging (impls/common/live_log.py): ``cvp-train --logger tensorboard`` writes events that
TensorBoard's own reader gives back as the metrics.jsonl records, a resumed run leaves no stale
steps, a missing backend fails with the pip command, and the D4RL planner names each run's logger
by its run id."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from impls.common import live_log

TINY = ["--set", "steps=20", "log_every=5", "eval_every=10", "eval_episodes=1", "checkpoint_every=10",
        "actor_hidden=[16,16]", "critic_hidden=[16,16]", "batch_size=32", "num_threads=1"]


def _tiny_npz(path: Path, n: int = 200, seed: int = 0) -> Path:
    """Random maze-shaped transitions, evaluated in the maze environment."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 3, (n, 2))
    a = rng.uniform(-1, 1, (n, 2))
    s2 = s + a
    r = ((s2[:, 0] > 2) & (s2[:, 0] < 3) & (s2[:, 1] > 0) & (s2[:, 1] < 1)).astype(float)
    np.savez(path, observations=s, actions=a, rewards=r, next_observations=s2, terminals=r.copy(),
             timeouts=np.zeros(n), env_id="cvp/ContinuousMaze-v0")
    return path


def _metrics(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def _events(run_dir: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})   # 0: keep every event
    acc.Reload()
    return acc


def test_scalars_keeps_numbers_and_drops_the_rest():
    rec = {"step": 5, "kind": "eval", "eval/return_mean": 1.5, "eval/returns": [1, 2], "eval/ok": True,
           "eval/note": "x", "eval/none": None, "eval/n": np.float32(2.0), "eval/i": np.int64(3)}
    assert live_log.scalars(rec) == {"eval/return_mean": 1.5, "eval/ok": 1.0, "eval/n": 2.0, "eval/i": 3.0}


def test_cvp_train_tensorboard_events_read_back(tmp_path, monkeypatch):
    pytest.importorskip("tensorboard")
    pytest.importorskip("torch")
    from impls.train import main

    monkeypatch.chdir(tmp_path)
    data, out = _tiny_npz(tmp_path / "tiny.npz"), tmp_path / "run"
    assert main(["cvp_sac", "--dataset", str(data), "--out", str(out), "--logger", "tensorboard",
                 "--run-name", "cvp_sac__tiny__seed0", *TINY]) == 0
    run_dir = out / "tensorboard" / "cvp_sac__tiny__seed0"
    assert list(run_dir.glob("events.out.tfevents.*")), "no event file"
    acc = _events(run_dir)
    records = _metrics(out)
    expected = {}
    for rec in records:
        for k, v in live_log.scalars(rec).items():
            expected.setdefault(k, []).append((rec["step"], v))
    assert "train/qf1_loss" in expected and any(k.startswith("eval/") for k in expected)
    assert set(acc.Tags()["scalars"]) == set(expected)
    for tag, pairs in expected.items():
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        assert [s for s, _ in got] == [s for s, _ in pairs], tag
        np.testing.assert_allclose([v for _, v in got], [v for _, v in pairs], rtol=1e-6, err_msg=tag)

    # a longer run in the same directory continues from the checkpoint: one event per step, no repeats
    assert main(["cvp_sac", "--dataset", str(data), "--out", str(out), "--logger", "tensorboard",
                 "--run-name", "cvp_sac__tiny__seed0", *TINY, "steps=30"]) == 0
    acc = _events(run_dir)
    steps = [e.step for e in acc.Scalars("train/qf1_loss")]
    assert steps == [r["step"] for r in _metrics(out) if r["kind"] == "train"] == [5, 10, 15, 20, 25, 30]


def test_resumed_run_drops_the_interrupted_process_events(tmp_path):
    """Events past the checkpoint (the crashed process's) are purged by the resume's SessionLog.START."""
    pytest.importorskip("tensorboard")
    first = live_log.open_logger("tensorboard", tmp_path, "r")
    for step in (5, 10, 15):
        first.log({"step": step, "kind": "train", "train/x": float(step)})
    first.close()
    resumed = live_log.open_logger("tensorboard", tmp_path, "r", start_step=10)
    for step in (15, 20):
        resumed.log({"step": step, "kind": "train", "train/x": 100.0 + step})
    resumed.close()
    got = [(e.step, e.value) for e in _events(tmp_path / "tensorboard" / "r").Scalars("train/x")]
    assert got == [(5, 5.0), (10, 10.0), (15, 115.0), (20, 120.0)]


def test_cvp_train_wandb_offline_needs_no_network(tmp_path, monkeypatch):
    """Only where wandb is installed (CI does not need it): an offline run directory, no login."""
    pytest.importorskip("wandb")
    pytest.importorskip("torch")
    from impls.train import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_API_KEY", "")
    data, out = _tiny_npz(tmp_path / "tiny.npz"), tmp_path / "run"
    assert main(["cvp_sac", "--dataset", str(data), "--out", str(out), "--logger", "wandb", *TINY]) == 0
    runs = list((out / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and list(runs[0].glob("*.wandb"))


def test_missing_backend_fails_with_the_pip_command(tmp_path, monkeypatch, capsys):
    import importlib.util

    from impls.train import main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a))
    data = _tiny_npz(tmp_path / "tiny.npz")
    assert main(["cvp_sac", "--dataset", str(data), "--out", str(tmp_path / "run"), "--logger", "wandb", *TINY]) == 2
    err = capsys.readouterr().err
    assert "pip install wandb" in err
    assert not (tmp_path / "run").exists(), "nothing is written when the logger cannot start"


def test_unknown_logger_kind_is_rejected():
    with pytest.raises(ValueError, match="unknown logger"):
        live_log.LoggerSpec("mlflow")


def test_d4rl_runs_carry_a_logger_named_by_run_id(tmp_path):
    import dataclasses

    from impls.experiments import d4rl

    # the plan without looking the data up; as_runs leaves runs without data out, so give them some
    planned = [dataclasses.replace(r, dataset={"id": "forged/hopper-medium-v0"})
               for r in d4rl.plan(d4rl.load_profile("smoke"), resolve_data=False)]
    work = d4rl.as_runs(planned, logger="tensorboard", logdir=tmp_path)
    assert work and all(len(w.args) == 2 for w in work)
    for w in work:
        run, spec = w.args
        assert spec == live_log.LoggerSpec("tensorboard", str(tmp_path), run.run_id)
    assert all(len(w.args) == 1 for w in d4rl.as_runs(planned))   # off by default: the arguments as before
