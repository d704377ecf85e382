"""The one run planner/executor (impls/experiments/runs.py): resume, redo on a changed setting,
failures that do not stop the others, results written by the driver, executors that agree."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from impls.experiments import runs


def toy_worker(n: int, fail: bool = False, *, work_dir: Path) -> tuple[dict, dict]:
    """A run: sum of squares 1..n (closed form n(n+1)(2n+1)/6 checks it); leaves a mark per call."""
    work_dir.mkdir(parents=True, exist_ok=True)
    with open(work_dir / "calls.txt", "a") as fh:
        fh.write(f"{n}\n")
    if fail:
        raise RuntimeError(f"run {n} fails on purpose")
    xs = np.arange(1, n + 1, dtype=float)
    return {"n": n, "sum_sq": float((xs ** 2).sum())}, {"xs": xs}


def _runs(ns, fail=(), fingerprint=lambda n: f"fp{n}"):
    return [runs.Run(f"toy_{n}", fingerprint(n), "tests.test_runs:toy_worker", (n, n in fail), cost=n) for n in ns]


def _calls(runs_dir: Path) -> list[int]:
    path = runs_dir / "_work" / "calls.txt"
    return [int(x) for x in path.read_text().split()] if path.exists() else []


def test_results_are_written_and_done_runs_are_not_repeated(tmp_path):
    failures = runs.execute_plan(_runs([3, 5]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    assert failures == []
    for n in (3, 5):
        rec = json.loads((tmp_path / f"toy_{n}.json").read_text())
        assert rec["sum_sq"] == n * (n + 1) * (2 * n + 1) / 6
        assert rec["fingerprint"] == f"fp{n}" and rec["run_id"] == f"toy_{n}"
        assert {"commit", "versions", "wall_s", "finished"} <= set(rec)
        with np.load(tmp_path / f"toy_{n}.npz") as z:
            np.testing.assert_array_equal(z["xs"], np.arange(1, n + 1))
    runs.execute_plan(_runs([3, 5, 7]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    assert sorted(_calls(tmp_path)) == [3, 5, 7]          # 3 and 5 were not run again


def test_a_changed_setting_redoes_exactly_that_run(tmp_path):
    runs.execute_plan(_runs([2, 4]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    changed = _runs([2, 4], fingerprint=lambda n: f"fp{n}" + ("-new" if n == 4 else ""))
    runs.execute_plan(changed, tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    assert sorted(_calls(tmp_path)) == [2, 4, 4]
    assert json.loads((tmp_path / "toy_4.json").read_text())["fingerprint"] == "fp4-new"


def test_a_run_without_its_arrays_is_not_done(tmp_path):
    runs.execute_plan(_runs([2]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    (tmp_path / "toy_2.npz").unlink()                      # e.g. deleted, or a crash between the two writes
    assert not runs.is_done(_runs([2])[0], tmp_path)


def test_a_failure_does_not_stop_the_others_and_a_rerun_retries_it(tmp_path):
    lines = []
    failures = runs.execute_plan(_runs([1, 2, 3], fail={2}), tmp_path, runs.InlineExecutor(), echo=lines.append)
    assert [f[0] for f in failures] == ["toy_2"] and "fails on purpose" in failures[0][1]
    assert (tmp_path / "toy_1.json").exists() and (tmp_path / "toy_3.json").exists()
    assert not (tmp_path / "toy_2.json").exists()
    assert any("toy_2 FAILED" in line for line in lines)
    assert runs.execute_plan(_runs([1, 2, 3]), tmp_path, runs.InlineExecutor(), echo=lambda m: None) == []
    assert sorted(_calls(tmp_path)) == [1, 2, 2, 3]


def test_an_error_after_a_run_file_is_written_does_not_stop_the_plan(tmp_path):
    # the d4rl driver prunes parked checkpoints in on_written; an error there once left the loop, so
    # the pool cancelled the queued runs and the finished ones' results were never written
    lines, seen = [], []

    def on_written(record):
        seen.append(record["run_id"])
        if record["run_id"] == "toy_1":
            raise NotADirectoryError("rmdir on a link")

    failures = runs.execute_plan(_runs([1, 2, 3]), tmp_path, runs.InlineExecutor(), echo=lines.append,
                                 on_written=on_written)
    assert failures == [] and seen == ["toy_1", "toy_2", "toy_3"]
    assert all((tmp_path / f"toy_{n}.json").exists() for n in (1, 2, 3))
    assert any("after writing toy_1: NotADirectoryError" in line for line in lines)


def test_max_runs_leaves_the_rest_to_do(tmp_path):
    runs.execute_plan(_runs([1, 2, 3]), tmp_path, runs.InlineExecutor(), max_runs=1, echo=lambda m: None)
    assert _calls(tmp_path) == [1]


def test_progress_reports_done_of_total(tmp_path):
    lines = []
    runs.execute_plan(_runs([1, 2]), tmp_path, runs.InlineExecutor(), echo=lines.append)
    assert "0/2 runs already done" in lines[0]
    assert lines[1].startswith("[runs] 1/2 toy_1 done") and lines[2].startswith("[runs] 2/2 toy_2 done")


def test_duplicate_ids_and_unknown_executors_are_refused(tmp_path):
    with pytest.raises(ValueError, match="share an id"):
        runs.execute_plan(_runs([1, 1]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    with pytest.raises(ValueError, match="unknown executor"):
        runs.make_executor("slurm")


def test_local_processes_give_the_inline_results(tmp_path):
    runs.execute_plan(_runs([2, 6, 9]), tmp_path / "inline", runs.InlineExecutor(), echo=lambda m: None)
    runs.execute_plan(_runs([2, 6, 9]), tmp_path / "local", runs.LocalExecutor(2), echo=lambda m: None)
    for n in (2, 6, 9):
        a, b = (json.loads((tmp_path / d / f"toy_{n}.json").read_text()) for d in ("inline", "local"))
        assert a["sum_sq"] == b["sum_sq"] and a["fingerprint"] == b["fingerprint"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_local_workers_ask_to_die_with_the_driver():
    """runs.die_with_parent (the local executor's worker initializer) sets the parent-death signal
    to SIGTERM, read back with prctl(PR_GET_PDEATHSIG) in a fresh process."""
    import subprocess

    code = ("import ctypes, signal; from impls.experiments import runs; runs.die_with_parent(); "
            "libc = ctypes.CDLL(None); v = ctypes.c_int(); libc.prctl(2, ctypes.byref(v), 0, 0, 0); "
            "print(v.value == int(signal.SIGTERM))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True"


def test_a_run_records_the_commit_it_started_at_and_the_one_it_finished_at(tmp_path, monkeypatch):
    """The record's ``commit`` is HEAD when the worker started (the code it imported); a commit that
    landed while it ran is recorded beside it as ``commit_at_finish``, and only then."""
    from impls.common import provenance

    heads = iter(["aaa1111", "bbb2222", "ccc3333", "ccc3333"])
    monkeypatch.setattr(provenance, "git_commit", lambda: next(heads))
    runs.execute_plan(_runs([2]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    rec = json.loads((tmp_path / "toy_2.json").read_text())
    assert rec["commit"] == "aaa1111" and rec["commit_at_finish"] == "bbb2222"
    runs.execute_plan(_runs([4]), tmp_path, runs.InlineExecutor(), echo=lambda m: None)
    rec = json.loads((tmp_path / "toy_4.json").read_text())
    assert rec["commit"] == "ccc3333" and "commit_at_finish" not in rec
