"""Checkpoints (issue 22): written to a temporary file and renamed, the previous one kept as
checkpoint.prev.pt; a damaged checkpoint.pt (cut at any offset, emptied, overwritten, a flipped
byte) is named and the run resumes from the previous one, ending with exactly the parameters and
metrics of an uninterrupted run; both damaged is a clear error that changes nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from impls.common import checkpoints
from impls.common import deep_configs as dc
from impls.common.checkpoints import CheckpointDamaged
from impls.common.run_files import RunDirectoryMismatch
from impls.common.training import train
from impls.data.offline import OfflineDataset
from spec_tests.tools.train_bad_inputs import tiny_maze_transitions

NET = {"actor_hidden": (16, 16), "critic_hidden": (16, 16), "batch_size": 16}


def dataset() -> OfflineDataset:
    t = tiny_maze_transitions()
    return OfflineDataset(t["observations"], t["actions"], t["rewards"], t["next_observations"], t["terminals"],
                          t["timeouts"], env_id="cvp/ContinuousMaze-v0", name="tiny")


def configs(steps: int):
    algo = dataclasses.replace(dc.algorithm_config("cvp_sac"), **NET)
    run = dataclasses.replace(dc.RunConfig(), steps=steps, log_every=5, eval_every=10, eval_episodes=1,
                              checkpoint_every=10, progress=False, num_threads=1)
    return algo, run


def run(out, steps: int, msgs=None):
    algo, rc = configs(steps)
    return train("cvp_sac", algo, rc, dataset(), out, echo=(msgs.append if msgs is not None else lambda m: None))


def agent_state(path):
    return torch.load(path, map_location="cpu", weights_only=False)["agent"]


def assert_same_parameters(a: dict, b: dict) -> None:
    for name in ("actor", "critics", "target_critics", "log_alpha"):
        assert a[name].keys() == b[name].keys()
        for k in a[name]:
            assert torch.equal(a[name][k], b[name][k]), f"{name}.{k} differs"
    for name in ("actor_opt", "critic_opt"):                # the optimiser moments too
        sa, sb = a[name]["state"], b[name]["state"]
        assert sa.keys() == sb.keys()
        for k in sa:
            for key in sa[k]:
                assert torch.equal(torch.as_tensor(sa[k][key]), torch.as_tensor(sb[k][key])), f"{name}[{k}].{key}"
    assert torch.equal(a["gen"], b["gen"]) and a["step"] == b["step"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """40 updates in one go: the parameters and metrics every resumed run must end with."""
    out = tmp_path_factory.mktemp("uninterrupted")
    run(out, 40)
    return agent_state(out / "checkpoint.pt"), (out / "metrics.jsonl").read_text()


def test_each_checkpoint_keeps_the_previous_one(tmp_path):
    run(tmp_path, 30)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["step"] == 30
    assert torch.load(tmp_path / "checkpoint.prev.pt", weights_only=False)["step"] == 20
    assert not list(tmp_path.glob(".*.tmp"))                 # no temporary files left behind
    assert (tmp_path / "checkpoint.pt").stat().st_ino != (tmp_path / "checkpoint.prev.pt").stat().st_ino


def _cut(n):
    return lambda raw, rng: raw[:n]


DAMAGE = {
    "emptied": _cut(0),
    "cut to 7 bytes": _cut(7),
    "cut at a quarter": lambda raw, rng: raw[: len(raw) // 4],
    "cut in half": lambda raw, rng: raw[: len(raw) // 2],
    "last byte cut": lambda raw, rng: raw[:-1],
    "random bytes": lambda raw, rng: rng.integers(0, 256, len(raw), dtype=np.uint8).tobytes(),
    "random bytes after a valid start": lambda raw, rng: raw[:100] + rng.integers(0, 256, len(raw) - 100,
                                                                                 dtype=np.uint8).tobytes(),
    "one byte flipped in the tensor data": lambda raw, rng: raw[: len(raw) // 2] + bytes([raw[len(raw) // 2] ^ 0xFF])
    + raw[len(raw) // 2 + 1:],
    "a pickle of something else": None,
}


@pytest.mark.parametrize("how", list(DAMAGE))
def test_a_damaged_checkpoint_resumes_from_the_previous_one_to_the_uninterrupted_parameters(how, tmp_path,
                                                                                          uninterrupted):
    want_state, want_metrics = uninterrupted
    run(tmp_path, 30)                                       # checkpoints at 10, 20, 30: prev = 20
    ck = tmp_path / "checkpoint.pt"
    if DAMAGE[how] is None:
        torch.save({"not": "a checkpoint"}, ck)
    else:
        ck.write_bytes(DAMAGE[how](ck.read_bytes(), np.random.default_rng(1)))
    msgs: list[str] = []
    res = run(tmp_path, 40, msgs)
    assert res.resumed_from == 20
    warning = " ".join(m for m in msgs if "warning" in m)
    assert f"{ck} is damaged" in warning and "checkpoint.prev.pt at step 20" in warning, msgs
    assert (tmp_path / "checkpoint.pt.damaged").exists()
    assert_same_parameters(want_state, agent_state(tmp_path / "checkpoint.pt"))
    assert (tmp_path / "metrics.jsonl").read_text() == want_metrics   # no duplicated or missing lines


def test_a_missing_checkpoint_with_a_previous_one_resumes_from_it(tmp_path, uninterrupted):
    run(tmp_path, 30)
    (tmp_path / "checkpoint.pt").unlink()
    msgs: list[str] = []
    res = run(tmp_path, 40, msgs)
    assert res.resumed_from == 20 and any("does not exist" in m for m in msgs)
    assert_same_parameters(uninterrupted[0], agent_state(tmp_path / "checkpoint.pt"))
    assert (tmp_path / "metrics.jsonl").read_text() == uninterrupted[1]


def test_a_crash_while_writing_leaves_the_last_checkpoint_intact(tmp_path, uninterrupted, monkeypatch):
    """torch.save dies half-way through the step-30 checkpoint: checkpoint.pt still holds step 20."""
    real_save = torch.save

    def dying_save(obj, f, *a, **k):
        if obj.get("step") == 30:
            f.write(b"PK\x03\x04 half a checkpoint")
            raise OSError("disk full")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(OSError, match="disk full"):
        run(tmp_path, 40)
    monkeypatch.setattr(torch, "save", real_save)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["step"] == 20
    msgs: list[str] = []
    res = run(tmp_path, 40, msgs)
    assert res.resumed_from == 20 and not any("warning" in m for m in msgs)
    assert_same_parameters(uninterrupted[0], agent_state(tmp_path / "checkpoint.pt"))
    assert (tmp_path / "metrics.jsonl").read_text() == uninterrupted[1]


@pytest.mark.parametrize("prev", ["emptied", "missing"])
def test_both_checkpoints_unusable_is_a_clear_error_that_changes_nothing(prev, tmp_path):
    run(tmp_path, 30)
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    if prev == "emptied":
        (tmp_path / "checkpoint.prev.pt").write_bytes(b"")
    else:
        (tmp_path / "checkpoint.prev.pt").unlink()
    kept = ("checkpoint.pt", "checkpoint.prev.pt", "metrics.jsonl", "result.json")   # config.json records the call
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name in kept}
    with pytest.raises(CheckpointDamaged) as err:
        run(tmp_path, 40)
    msg = str(err.value)
    assert f"{tmp_path / 'checkpoint.pt'} is damaged" in msg
    assert str(tmp_path / "checkpoint.prev.pt") in msg and ("is damaged" if prev == "emptied" else "does not exist") in msg
    assert f"delete the directory {tmp_path}" in msg
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name in kept} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["config.json", *before])


def test_cvp_train_reports_both_damaged_in_one_line_and_exits_2(tmp_path, capsys):
    from impls.train import main

    data = tmp_path / "tiny.npz"
    d = dataset()
    np.savez(data, **d.arrays(), env_id=np.array(d.env_id))
    out = tmp_path / "run"
    args = ["cvp_sac", "--dataset", str(data), "--out", str(out), "--set", "steps=20", "log_every=10",
            "eval_episodes=0", "checkpoint_every=10", "progress=false", "actor_hidden=[8,8]", "critic_hidden=[8,8]",
            "batch_size=16"]
    assert main(args) == 0
    (out / "checkpoint.pt").write_bytes(b"\x00" * 10)
    (out / "checkpoint.prev.pt").write_bytes(b"")
    capsys.readouterr()
    assert main(args) == 2
    line, = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("cvp-train: error: cannot resume the run in") and "checkpoint.prev.pt is damaged" in line


def test_a_checkpoint_of_another_run_is_refused_not_replaced_by_the_previous(tmp_path):
    run(tmp_path, 30)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    ck["fingerprint"] = "0" * 16
    ck["digest"] = checkpoints.state_digest({k: v for k, v in ck.items() if k != "digest"})
    torch.save(ck, tmp_path / "checkpoint.pt")
    with pytest.raises(RunDirectoryMismatch, match="written by another run"):
        run(tmp_path, 40)


def test_a_checkpoint_written_before_digests_still_resumes(tmp_path, uninterrupted):
    run(tmp_path, 30)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    del ck["digest"]
    torch.save(ck, tmp_path / "checkpoint.pt")
    res = run(tmp_path, 40)
    assert res.resumed_from == 30
    assert_same_parameters(uninterrupted[0], agent_state(tmp_path / "checkpoint.pt"))


def test_a_resumed_run_counts_the_wall_time_of_every_call(tmp_path):
    """Each checkpoint carries the training wall time spent reaching it; a resumed run's result adds
    this call's to it (campaign run files recorded only their last segment, and a run resumed at its
    end read 0.0 updates/s). Bounds from the caller's own clock around each call."""
    import math
    import time

    t = time.perf_counter()
    first = run(tmp_path, 20)
    first_call = time.perf_counter() - t
    at_20 = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["train_wall_s"]
    assert 0 < at_20 <= first.wall_s_all_calls <= first_call   # the checkpoint is written before the call ends
    t = time.perf_counter()
    second = run(tmp_path, 40)
    second_call = time.perf_counter() - t
    assert second.resumed_from == 20
    assert second.wall_s_all_calls == pytest.approx(at_20 + second.wall_s)
    assert second.wall_s < second.wall_s_all_calls <= first_call + second_call
    assert second.updates_per_s_all_calls == pytest.approx(40 / second.wall_s_all_calls)
    assert second.updates_per_s == pytest.approx(20 / second.wall_s)
    at_end = run(tmp_path, 40)                        # resumed at its end: no update, no rate
    assert at_end.resumed_from == 40 and math.isnan(at_end.updates_per_s)
    assert at_end.wall_s_all_calls >= torch.load(tmp_path / "checkpoint.pt", weights_only=False)["train_wall_s"]


def test_a_checkpoint_from_before_the_wall_time_record_resumes_with_it_unknown(tmp_path):
    run(tmp_path, 20)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    del ck["train_wall_s"], ck["digest"]
    torch.save(ck, tmp_path / "checkpoint.pt")
    res = run(tmp_path, 40)
    assert res.resumed_from == 20 and res.wall_s_all_calls is None and res.updates_per_s_all_calls is None
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["train_wall_s"] is None
