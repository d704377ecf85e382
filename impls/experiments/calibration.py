"""Calibrate before you plan: every profile algorithm's in-loop update rate on the machine at hand,
pinned to one core, with one worker and with two at once, and the plan's projected wall time from it.

    python -m impls.experiments.campaign calibrate --profile long   -> <report dir>/calibration.json

One *shape* per (algorithm, environment, network widths) of the plan (Fig. 10's alphas share one:
the prior's weight does not change the cost of an update). For each shape the trainer itself
(:func:`impls.common.training.train`: the real loop, logging every ``log_every``, no evaluation) runs
``updates`` updates (scaled by the shape's expected cost so each measurement takes ~20 s):

* alone, pinned to the first core (the rate of a one-worker layout);
* twice at once, pinned to the first two cores (each copy's rate: what each of two workers gets,
  the memory bandwidth and caches they share included -- not assumed to be a perfect 2x).

The campaign's runs should be paused (nothing else running): ``calibration.json`` records the load
average before and after so a reader can tell. The report's "Projected wall time" and
``campaign status`` read it; the evaluation time per run comes from the profile's finished run files
(the loop's phase clock), since an untrained policy's episodes are shorter than a trained one's.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Nothing imported at the top loads numpy or a framework: the measuring child (``__main__`` below)
# pins itself to its core before any of them starts threads. The modules that do (the trainer, the
# data loaders, the runner, the plan, the report's run files) are imported where they are used.
from impls.common.deep_configs import build_configs, family_of
from impls.common.provenance import git_commit, machine, machine_line

CALIBRATION_FILE = "calibration.json"
#: seconds one measurement aims at (the expected cost sets the number of updates)
TARGET_S = 20.0
BASE_UPDATES = 400      # CVP-SAC at 3 x 128: ~20 updates/s on one AVX2 core


def shape_of(run) -> str:
    """The shape key of a planned run: algorithm, environment and widths (what an update costs)."""
    s = run.settings
    widths = "x".join(str(w) for w in (s.get("critic_hidden") or s.get("hidden") or ()))
    return f"{run.algorithm}/{run.task.split('-')[0]}/{widths}"


def _width_factor(run) -> float:
    """An SAC-family update's cost relative to 3 x 128 (~ width squared); other families are timed at
    their own widths by d4rl_plan.relative_cost already. Clamped, so tiny test networks stay short."""
    if family_of(run.algorithm) != "sac":
        return 1.0
    hidden = run.settings.get("critic_hidden") or (128,)
    return min(16.0, max(0.25, (max(hidden) / 128.0) ** 2))


def shapes(planned: list) -> dict[str, object]:
    """{shape: its first planned run} in plan order."""
    out: dict[str, object] = {}
    for r in planned:
        out.setdefault(shape_of(r), r)
    return out


def updates_for(run, base: int = BASE_UPDATES) -> int:
    from impls.experiments.d4rl_plan import relative_cost  # loads numpy: see the imports above

    return min(25 * base, max(100, int(round(base / (relative_cost(run.algorithm) * _width_factor(run)), -1))))


def _measure(run_pickle: str, updates: int, out: str) -> None:
    """Child process: train ``updates`` updates of the pickled run (no evaluation) and print the rate."""
    from impls.common.training import train  # here, after the pinning: see the imports above
    from impls.data import loaders  # (numpy too)

    run = pickle.loads(Path(run_pickle).read_bytes())
    data = loaders.load_or_forge(run.dataset)

    def timed(steps: int, where: Path):
        settings = {**run.settings, "steps": steps, "eval_every": steps, "eval_episodes": 0,
                    "checkpoint_every": steps, "progress": False, "num_threads": 1}
        algo_cfg, run_cfg = build_configs(run.algorithm, settings, {})
        return train(run.algorithm, algo_cfg, run_cfg, data, where, echo=lambda m: None)

    timed(max(10, updates // 10), Path(out) / "warm-up")   # first-call costs (allocator, kernels) out of the rate
    result = timed(updates, Path(out) / "timed")
    print(json.dumps({"updates_per_s": result.updates_per_s,
                      "in_updates_s": (result.time_s or {}).get("updates")}), flush=True)


def _spawn(run_pickle: Path, updates: int, core: int, out: Path) -> subprocess.Popen:
    from impls.experiments.runs import WORKER_ENV  # loads numpy: see the imports above

    env = {**os.environ, **WORKER_ENV, "CVP_PINNED_CORE": str(core)}
    return subprocess.Popen([sys.executable, "-m", "impls.experiments.calibration", str(run_pickle), str(updates),
                             str(out), str(core)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _collect(proc: subprocess.Popen, what: str) -> float:
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"calibration of {what} failed (exit {proc.returncode}):\n{err[-2000:]}")
    return float(json.loads(out.strip().splitlines()[-1])["updates_per_s"])


def calibrate(out_dir: Path, profile: dict, planned: list, updates: int | None = None, echo=print) -> Path:
    """Measure every shape of the plan (alone and two at once, pinned) and write calibration.json."""
    from impls.experiments.runs import usable_cores  # loads numpy: see the imports above

    cores = usable_cores()
    if len(cores) < 2:
        raise RuntimeError(f"calibration pins two workers to two cores; this process may use {cores}")
    base = updates or int(profile.get("calibration_updates", BASE_UPDATES))
    todo = shapes([r for r in planned if not r.blocked])
    load_before = os.getloadavg()
    if load_before[0] > 0.5:
        echo(f"[calibrate] warning: load average {load_before[0]:.2f}: something else is running (pause the "
             "campaign's runs for a calibration of this machine; the load is recorded)")
    results = {}
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cvp-calibrate-") as tmp:
        tmp = Path(tmp)
        for k, (shape, run) in enumerate(todo.items(), start=1):
            n = updates_for(run, base)
            pkl = tmp / f"run{k}.pkl"
            pkl.write_bytes(pickle.dumps(run))
            one = _collect(_spawn(pkl, n, cores[0], tmp / f"{k}-alone"), shape)
            pair = [_spawn(pkl, n, cores[i], tmp / f"{k}-pair{i}") for i in (0, 1)]
            two = [_collect(p, shape) for p in pair]
            results[shape] = {"algorithm": run.algorithm, "task": run.task, "example_run": run.run_id,
                              "updates": n, "one_worker": one, "two_workers": two,
                              "two_worker_speedup": sum(two) / one}
            echo(f"[calibrate] {k}/{len(todo)} {shape}: {n} updates; alone {one:.1f} updates/s, two at once "
                 f"{two[0]:.1f} + {two[1]:.1f} ({sum(two) / one:.2f}x one)")
    record = {"profile": profile.get("profile"), "measured": time.strftime("%Y-%m-%d %H:%M:%S"),
              "commit": git_commit(), "machine": machine(), "cores": cores[:2],
              "load_before": list(load_before), "load_after": list(os.getloadavg()),
              "wall_s": time.perf_counter() - t_start, "shapes": results}
    path = Path(out_dir) / CALIBRATION_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    echo(f"[calibrate] wrote {path}")
    return path


def load(out_dir: Path) -> dict | None:
    path = Path(out_dir) / CALIBRATION_FILE
    return json.loads(path.read_text()) if path.exists() else None


def eval_seconds(run_files: list[dict]) -> dict[str, float]:
    """Seconds one evaluation takes per (algorithm, environment), from finished run files' phase clocks."""
    per: dict[str, list[float]] = {}
    for r in run_files:
        phases, evals = r.get("loop_time_s") or {}, len((r.get("eval") or {}).get("step", []))
        if phases.get("eval") and evals:
            per.setdefault(f"{r['algorithm']}/{r['task'].split('-')[0]}", []).append(phases["eval"] / evals)
    return {k: sum(v) / len(v) for k, v in per.items()}


def projection(calib: dict, planned: list, remaining: dict[str, int], evals_s: dict[str, float]) -> dict:
    """Projected hours of the planned runs' ``remaining`` updates ({run_id: updates left}) at the
    calibrated rates: worker-hours and wall hours with one worker and with two pinned workers."""
    rows, missing = {}, []
    one_h = two_worker_h = 0.0
    for r in planned:
        left = remaining.get(r.run_id, 0)
        if left <= 0:
            continue
        shape = calib["shapes"].get(shape_of(r))
        if shape is None:
            missing.append(r.run_id)
            continue
        n_evals = math.ceil(left / max(1, int(r.settings.get("eval_every") or left)))
        ev = evals_s.get(f"{r.algorithm}/{r.task.split('-')[0]}", 0.0) * n_evals
        t1 = left / shape["one_worker"] + ev
        t2 = left / (sum(shape["two_workers"]) / 2) + ev
        one_h, two_worker_h = one_h + t1 / 3600, two_worker_h + t2 / 3600
        row = rows.setdefault(shape_of(r), {"runs": 0, "updates": 0, "one_worker_h": 0.0, "two_workers_h": 0.0,
                                            "one_worker": shape["one_worker"],
                                            "two_workers": sum(shape["two_workers"]) / 2})
        row["runs"] += 1
        row["updates"] += left
        row["one_worker_h"] += t1 / 3600
        row["two_workers_h"] += t2 / 3600
    return {"rows": rows, "missing": missing, "one_worker_wall_h": one_h,
            "two_workers_wall_h": two_worker_h / 2, "two_workers_worker_h": two_worker_h}


def projection_lines(calib: dict | None, planned: list, remaining: dict[str, int], evals_s: dict[str, float]) -> list[str]:
    """The report's "Projected wall time" section (markdown lines)."""
    if calib is None:
        return [(f"No `{CALIBRATION_FILE}`: run `python -m impls.experiments.campaign calibrate --profile "
                 "<profile>` on the machine at hand (campaign paused) for a projection.")]
    p = projection(calib, planned, remaining, evals_s)
    speedups = [s["two_worker_speedup"] for s in calib["shapes"].values()]
    lines = [(f"From `{CALIBRATION_FILE}` (measured {calib['measured']} on {machine_line(calib.get('machine'))}, "
              f"pinned to cores {calib.get('cores')}, load average {calib['load_before'][0]:.2f} before, "
              f"{calib['load_after'][0]:.2f} after; commit {str(calib.get('commit'))[:12]}): the trainer's own loop "
              "(logging included, evaluation not), each shape alone on one core and twice at once on two. "
              "Evaluation time per run: from this profile's finished run files (their loop's phase clock), where "
              "there are any for the shape's algorithm and environment, else not included."), "",
             ("| shape (algorithm/env/widths) | runs left | updates left | updates/s alone | updates/s each, 2 at once "
              "| hours, 1 worker | worker-hours, 2 workers |"), "|---|---|---|---|---|---|---|"]
    for shape, row in sorted(p["rows"].items()):
        lines.append(f"| {shape} | {row['runs']} | {row['updates']:,} | {row['one_worker']:.1f} | "
                     f"{row['two_workers']:.1f} | {row['one_worker_h']:.1f} | {row['two_workers_h']:.1f} |")
    lines += ["", (f"Left: **{p['one_worker_wall_h']:.1f} h** of wall time with one worker, **{p['two_workers_wall_h']:.1f} "
                   f"h** with two pinned workers ({p['two_workers_worker_h']:.1f} worker-hours; two workers give "
                   f"{min(speedups):.2f}–{max(speedups):.2f}x one, measured per shape, not an assumed 2x)."),
              "", ("Worker layout (from this measurement): "
                   + ("two workers, one thread each, worker k pinned to core k (`--workers 2 --pin-cores`): two "
                      "at once beat one for every shape." if min(speedups) > 1.05 else
                      "one worker: two at once do not beat one here (`--workers 1 --pin-cores`)."))]
    if p["missing"]:
        lines += ["", f"Not projected (no calibrated shape): {', '.join(p['missing'])}."]
    return lines


def remaining_updates(planned: list, status: list[dict]) -> dict[str, int]:
    """{run_id: updates left} from campaign status rows (done and diverged runs: 0)."""
    by = {r["run_id"]: r for r in status}
    out = {}
    for run in planned:
        row = by.get(run.run_id)
        if row is None or row["state"] in ("done", "diverged"):
            continue
        out[run.run_id] = int(run.settings["steps"]) - int(row.get("at", 0))
    return out


def projection_text(out_dir: Path, profile: dict, planned: list, status: list[dict]) -> str:
    from impls.experiments.d4rl_report_runs import load_runs  # loads numpy: see the imports above

    files = list(load_runs(Path(out_dir) / "runs").values())
    return "\n".join(projection_lines(load(out_dir), planned, remaining_updates(planned, status),
                                      eval_seconds(files)))


if __name__ == "__main__":      # the child process of a measurement: RUN_PICKLE UPDATES OUT_DIR CORE
    os.sched_setaffinity(0, {int(sys.argv[4])})     # pinned before any framework starts its threads
    _measure(sys.argv[1], int(sys.argv[2]), sys.argv[3])
