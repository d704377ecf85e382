"""``reproduce gp --plan-only``: every planned GP run marked done, stale or missing, with its estimated
wall time, and the cost of the runs to do; nothing is trained and no report is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from impls.experiments import runs
from impls.experiments.gp import RunSpec, as_run, estimated_core_s, load_config, maze_deep_settings, plan


def _cost_key(spec: RunSpec, cfg: dict) -> tuple:
    """What a run's wall time depends on: its kind, framework, algorithm, dataset, actor
    initialisation and number of steps (the seed and the settings that do not change its work aside)."""
    if spec.kind == "maze_deep":
        steps = int(maze_deep_settings(spec, cfg)["steps"])
    elif spec.kind == "mc_td3":
        steps = int(spec.params["steps"])
    else:
        steps = int(cfg["steps"])
    return (spec.kind, spec.framework, spec.params.get("algorithm"), spec.params.get("dataset"),
            spec.params.get("actor_init", "random"), steps)


def _run_files(runs_dir: Path) -> dict[str, dict]:
    """The readable run files in ``runs_dir``, by run id (whatever their fingerprint)."""
    records = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        records[record.get("run_id", path.stem)] = record
    return records


def plan_status(planned: list[tuple[RunSpec, dict]], runs_dir: Path) -> list[dict]:
    """Each planned run's state and estimated wall time (``--plan-only``): ``status`` is done (its file has
    today's fingerprint and its arrays), stale (a file made with other inputs: it is redone) or missing;
    ``estimate_s`` comes, in this order, from its own file's wall time, the mean wall time of the run
    files of similar runs (:func:`_cost_key`: same kind, framework, algorithm, dataset, actor
    initialisation and steps), or the planner's cost model (:func:`estimated_core_s`), as ``estimate_from`` says."""
    records = _run_files(runs_dir)
    similar: dict[tuple, list[float]] = {}
    for record in records.values():
        try:
            key = _cost_key(RunSpec(record["kind"], record["framework"], record["seed"], record["params"]),
                            record["config"])
        except (KeyError, TypeError, ValueError):   # a file of an older layout: no estimate from it
            continue
        if record.get("wall_s") is not None:
            similar.setdefault(key, []).append(float(record["wall_s"]))
    out = []
    for spec, cfg in planned:
        run, own = as_run(spec, cfg), records.get(spec.run_id)
        status = "done" if runs.is_done(run, runs_dir) else ("stale" if own is not None else "missing")
        if own is not None and status == "stale" and own.get("fingerprint") == run.fingerprint:
            status = "missing"                                  # today's inputs, but its arrays (.npz) are gone
        walls = similar.get(_cost_key(spec, cfg), [])
        if own is not None and own.get("wall_s") is not None:
            estimate, source = float(own["wall_s"]), "its own run file's wall time"
        elif walls:
            estimate, source = float(np.mean(walls)), f"the mean wall time of {len(walls)} similar run files"
        else:
            estimate, source = estimated_core_s(spec, cfg), "the planner's cost model (no similar run file)"
        out.append({"run_id": spec.run_id, "status": status, "estimate_s": estimate, "estimate_from": source})
    return out


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h ({seconds:.0f} s)"


def print_plan(status: list[dict], profile: str, workers: int, echo=print) -> None:
    """``--plan-only``'s listing: every planned run with its state and estimate, then the cost of the runs to do."""
    echo(f"[gp] plan (profile {profile}): {len(status)} runs")
    width = max((len(s["run_id"]) for s in status), default=0)
    for s in status:
        echo(f"[gp]   {s['status']:<7} {s['run_id']:<{width}}  ~{s['estimate_s']:.0f} s ({s['estimate_from']})")
    counts = {k: sum(s["status"] == k for s in status) for k in ("done", "stale", "missing")}
    todo = [s for s in status if s["status"] != "done"]
    cost = sum(s["estimate_s"] for s in todo)
    measured = sum(not s["estimate_from"].startswith("the planner's") for s in todo)
    echo(f"[gp] {counts['done']} done, {counts['stale']} stale, {counts['missing']} missing: {len(todo)} to do, "
         f"estimated {_hours(cost)} of one worker's compute (about {_hours(cost / max(workers, 1))} with {workers} "
         f"workers); {measured} of the {len(todo)} estimates from committed wall times, the rest from the cost model")


def run(out_dir: Path, smoke: bool = False, workers: int = 2, profile: str = "default",
        only: list[str] | None = None, **_ignored) -> None:
    """Print the plan of ``reproduce gp [--profile P] [--only ...]`` (the other options of a training
    run do not change it)."""
    runs_dir = Path(out_dir) / "runs"
    mc, maze = load_config("mountain_car", smoke), load_config("maze", smoke)
    specs = plan(mc, maze, profile)
    chosen = {spec.run_id for spec, _ in specs}
    if only:
        chosen = {r.run_id for r in runs.select([as_run(s, c) for s, c in specs], only, label="gp", profile=profile,
                                                 hint=f"see {runs_dir}", echo=lambda m: print(m, flush=True))}
    print_plan(plan_status([(s, c) for s, c in specs if s.run_id in chosen], runs_dir), profile, workers,
               echo=lambda m: print(m, flush=True))
    print("[gp] --plan-only: nothing trained, no report written", flush=True)
