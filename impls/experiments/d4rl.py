"""The D4RL reproduction (Section 6.2-6.3, Appendices G-I): Table 1, Tables 5-6, Figs. 3 and 10.

    python -m impls.experiments.reproduce d4rl [--profile smoke|quick|full] [--executor local|ray]
                                               [--address ADDR] [--workers N] [--max-runs N] [--plan-only]

A **profile** (``configs/d4rl/<profile>.yaml``, read by :mod:`impls.experiments.d4rl_profiles`)
says which groups of runs to make, with which data, how many updates and how often to evaluate,
and which claims the report decides; :mod:`impls.experiments.d4rl_plan` makes its runs
(algorithm, task, dataset, seed, settings: the per-task YAML, then the profile's overrides, then
the group's, then the swept value), each with its fingerprint, and says where the data comes from.

Here: the worker and the driver. Each run is trained by the one training loop
(:mod:`impls.common.training`: checkpoints, resume, divergence stop) in
``runs/_work/<run_id>-<key>/`` (:func:`execute_run`; a checkpoint the campaign parked is
unparked first, :mod:`impls.experiments.campaign`) and summarised in ``runs/<run_id>.json``
(config, seed, framework, commit, dataset provenance, wall time, learning curves, diagnostics,
final score); :mod:`impls.experiments.runs` executes (local processes or Ray) and resumes them,
and :func:`run` plans, runs and has :mod:`impls.experiments.d4rl_report` write ``reports/d4rl/``
from the run files.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

from impls.common import deep_configs as dc
from impls.common.deep_configs import build_configs
from impls.common.live_log import check_available
from impls.common.preprocess import prepare
from impls.common.provenance import portable
from impls.common.stability import returns_to_go, stability_scale  # returns_to_go: each transition's discounted return
from impls.common.training import TrainingDiverged, train, train_seed_batch
from impls.data import loaders, sources
from impls.experiments import campaign, d4rl_report, runs, stats

# Handed on: tests, tools and benchmarks read these as d4rl.load_profile, d4rl.plan, ... . The profiles'
# names live in d4rl_profiles, the plan's in d4rl_plan: a test replaces one there (monkeypatch
# d4rl_profiles.PROFILE_DIR, say); only load_profile is also looked up here, by run().
from impls.experiments.d4rl_plan import D4RLRun, as_runs, execution_order, plan, plan_summary
from impls.experiments.d4rl_profiles import (
    CONFIG_DIR,
    MERGED_KEYS,
    PROFILE_DIR,
    PROFILES,
    RUN_KEYS,
    TASK_CONFIG_DIR,
    load_profile,
)

__all__ = ["CONFIG_DIR", "MERGED_KEYS", "PROFILES", "PROFILE_DIR", "RUN_KEYS", "TASK_CONFIG_DIR", "D4RLRun",
           "as_runs", "execute_run", "execute_seed_batch", "execution_order", "load_profile", "plan",
           "plan_summary", "run"]


# ----------------------------------------------------------------------------- one run (worker)

def _read_metrics(path: Path) -> tuple[dict, dict, dict | None]:
    evals: dict[str, list] = {"step": []}
    diags: dict[str, list] = {"step": []}
    diverged = None
    if not path.exists():
        return evals, diags, None
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec["kind"] == "eval":
            evals["step"].append(rec["step"])
            for k, v in rec.items():
                if k.startswith("eval/") and not isinstance(v, list):
                    evals.setdefault(k[5:], []).append(v)
        elif rec["kind"] == "train":
            diags["step"].append(rec["step"])
            for k, v in rec.items():
                if k.startswith("train/"):
                    diags.setdefault(k[6:], []).append(v)
        elif rec["kind"] == "divergence":
            diverged = {"reason": rec.get("reason"), "step": rec.get("step")}
    return evals, diags, diverged


def _run_configs(run: D4RLRun):
    if run.blocked:
        raise RuntimeError(f"{run.run_id} is blocked: {run.data_note}")
    return build_configs(run.algorithm, {**run.settings, "progress": True, "num_threads": 1}, {})


def execute_run(run: D4RLRun, logger=None, *, work_dir: Path) -> tuple[dict, None]:
    """Train and evaluate one run; its record (runs.execute writes it as runs/<run_id>.json).
    ``logger``: a live logger spec (impls.common.live_log.LoggerSpec), or None."""
    algo_cfg, run_cfg = _run_configs(run)
    os.environ.setdefault("CVP_PROGRESS_LINES", "60")   # one progress line a minute per run (several workers)
    data = loaders.load_or_forge(run.dataset)
    prepared = prepare(data, algo_cfg, divergence_q_factor=run_cfg.divergence_q_factor)   # once: training and record
    out = Path(work_dir) / f"{run.run_id}-{run.work_key}"
    campaign.unpark_run(run, work_dir, echo=lambda m: print(m, file=sys.stderr))   # a checkpoint another machine parked
    t0 = time.perf_counter()
    diverged, result = None, None
    try:
        result = train(run.algorithm, algo_cfg, run_cfg, data, out, echo=lambda m: print(m, file=sys.stderr),
                       label=run.run_id, logger=logger, prepared=prepared)
    except TrainingDiverged as err:          # a finding, not a failure: recorded with its diagnostics
        diverged = {"reason": str(err), "step": None}
    return _record(run, algo_cfg, run_cfg, data, prepared, out, diverged, result, time.perf_counter() - t0), None


def execute_seed_batch(batch: tuple, logger=None, *, work_dir: Path) -> list[tuple[dict, None]]:
    """Train the seeds of one jax run together (vmap: :func:`impls.common.training.train_seed_batch`)
    into the directories :func:`execute_run` would use, so either resumes the other; one record per
    seed, in the batch's order."""
    configs = [_run_configs(run) for run in batch]
    os.environ.setdefault("CVP_PROGRESS_LINES", "60")
    data = loaders.load_or_forge(batch[0].dataset)
    prepared = prepare(data, configs[0][0], divergence_q_factor=configs[0][1].divergence_q_factor)
    outs = [Path(work_dir) / f"{run.run_id}-{run.work_key}" for run in batch]
    t0 = time.perf_counter()
    results = train_seed_batch(batch[0].algorithm, configs[0][0], [rc for _, rc in configs], data, outs,
                               echo=lambda m: print(m, file=sys.stderr),
                               label=f"{batch[0].run_id.rsplit('__seed', 1)[0]} seeds {[r.seed for r in batch]}",
                               logger=logger, prepared=prepared)
    wall = time.perf_counter() - t0
    return [(_record(run, algo_cfg, rc, data, prepared, out, {"reason": None, "step": None} if res.diverged else None,
                     res, wall) | {"seed_batch": [r.run_id for r in batch]}, None)
            for run, (algo_cfg, rc), out, res in zip(batch, configs, outs, results)]


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _record(run: D4RLRun, algo_cfg, run_cfg, data, prepared, out: Path, diverged: dict | None, result,
            train_wall: float) -> dict:
    """A run's record from its training directory (metrics, evaluations, divergence); ``prepared``: the
    data as the run trained on it (the Q bound, the preprocessed rewards); ``result``: the training
    call's :class:`~impls.common.training.TrainResult` (None when it diverged: no rates)."""
    evals, diags, div_rec = _read_metrics(out / "metrics.jsonl")
    if diverged is not None:
        diverged["reason"] = diverged.get("reason") or (div_rec or {}).get("reason")
        diverged["step"] = (div_rec or {}).get("step") or (diags["step"][-1] if diags["step"] else None)
    scores = evals.get("normalized_score", [])
    rtg = returns_to_go(prepared.rewards, data.terminals, data.timeouts, algo_cfg.gamma)   # its max: supportable Q
    record = {"experiment": "d4rl", "profile": run.profile, "groups": list(run.groups),
              "algorithm": run.algorithm, "task": run.task, "seed": run.seed, "framework": run_cfg.framework,
              "label": run.label, "sweep": run.sweep, "config": dc.to_dict(algo_cfg), "run": dc.to_dict(run_cfg),
              "dataset": {"id": run.dataset["id"], "options": sources.options(run.dataset), "source": sources.dataset_kind(run.dataset["id"]),
                          "note": run.data_note, "n_transitions": len(data), "fingerprint": data.fingerprint(),
                          "provenance": data.provenance, "ref_min_score": data.ref_min_score,
                          "ref_max_score": data.ref_max_score, "ref_source": data.ref_source},
              "updates": int(diags["step"][-1]) if diverged and diags["step"] else int(run_cfg.steps),
              # this call's rate (None if it made no update: resumed at its end) and its wall time
              "updates_per_s": _finite(result.updates_per_s) if result else None, "train_wall_s": train_wall,
              # the loop's own rate (evaluation excluded) and where its time went: beside nox -s bench's rate
              "updates_per_s_excluding_eval": _finite(result.updates_per_s_excluding_eval) if result else None,
              # over every call that trained the run (a resumed run: all its segments; None: a segment's
              # checkpoint predates the record, or the run diverged)
              "resumed_from": result.resumed_from if result else None,
              "train_wall_s_all_calls": result.wall_s_all_calls if result else None,
              "updates_per_s_all_calls": result.updates_per_s_all_calls if result else None,
              "loop_time_s": result.time_s if result else None,
              "eval": evals, "diagnostics": diags,
              "final_score": float(scores[-1]) if scores else None, "diverged": diverged,
              "q_bound": float(prepared.q_bound),
              "supportable_q": float(rtg.max()),
              # mean Q at the data's actions (q1_mean) is compared with this: the data's mean discounted return-to-go
              "data_mean_return_to_go": float(prepared.mean_return_to_go),
              # the scale impls.common.stability derives its thresholds from: the rewards the critic
              # trains on (after any normalisation / RP), γ, the μ_Q it uses, the mean return-to-go
              "stability_scale": stability_scale(prepared, algo_cfg.gamma),
              "work_dir": str(out)}
    return record


# ----------------------------------------------------------------------------- driver

def _print_plan(planned: list[D4RLRun], summary: list[dict], echo) -> None:
    by_group: dict[str, list] = {}
    for r in planned:
        for g in r.groups:
            by_group.setdefault(g, []).append(r)
    echo(f"[d4rl] plan: {len(planned)} runs, {sum(int(r.settings['steps']) for r in planned):,} updates in all")
    for g, rs in by_group.items():
        echo(f"[d4rl]   {g}: {len(rs)} runs over {len({r.task for r in rs})} task(s), "
             f"{len({r.algorithm for r in rs})} algorithm(s), {len({r.seed for r in rs})} seed(s)")
    tasks = {}
    for r in planned:
        tasks.setdefault(r.task, r)
    for task, r in tasks.items():
        echo(f"[d4rl]   data {task}: {r.dataset['id'] if r.dataset else 'BLOCKED'} ({r.data_note})")
    counts = {s: sum(1 for x in summary if x["status"] == s) for s in ("done", "todo", "blocked")}
    echo(f"[d4rl] status: {counts['done']} done, {counts['todo']} to do, {counts['blocked']} blocked (no data)")


def run(out_dir: Path, smoke: bool = False, profile: str | None = None, executor: str = "local",
        workers: int = 2, address: str | None = None, max_runs: int | None = None,
        plan_only: bool = False, framework: str | None = None, vmap_seeds: bool = False, echo=None,
        logger: str | None = None, report_only: bool = False, only: list[str] | None = None,
        pin_cores: bool = False) -> None:
    """Plan, run (or resume) and report one profile of the D4RL reproduction. ``framework="jax"``
    trains the algorithms the jax trainer implements (CVP-SAC, naive SAC) with it; ``vmap_seeds``
    then trains each such run's seeds together in one process (vmap: the GPU path). ``logger``
    (tensorboard, wandb): live learning curves of every run, named by run id, in
    ``<out_dir>/tensorboard/`` (``tensorboard --logdir <out_dir>/tensorboard``) or ``<out_dir>/wandb/``.
    ``report_only``: write the plan and the report from the run files present, train nothing.
    ``only``: shell patterns of run ids; the planned runs to do that match none of them are not run
    this time (they stay to do; the plan and the report still cover the whole profile).
    ``pin_cores``: each local worker on a core of its own (:class:`impls.experiments.runs.LocalExecutor`)."""
    echo = echo or (lambda m: print(m, flush=True))
    name = "smoke" if smoke else (profile if profile not in (None, "default") else "quick")
    prof = load_profile(name)
    if framework not in (None, "torch", "jax"):
        raise ValueError(f"framework must be 'torch' or 'jax', got {framework!r}")
    if framework == "jax":
        prof["jax_where_supported"] = True
    if vmap_seeds and not prof.get("jax_where_supported"):
        raise ValueError("vmap over seeds is the jax trainer's: add --framework jax")
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    planned = plan(prof)
    summary = plan_summary(planned, runs_dir)
    _print_plan(planned, summary, echo)
    plan_file = out_dir / f"plan_{name}.json"   # one per profile: quick and sensitivity share the directory
    full = planned if name == "full" else plan(load_profile("full"), resolve_data=False)
    full_summary = plan_summary(full, runs_dir) if name == "full" else [
        {**s, "status": "todo"} for s in plan_summary(full, runs_dir)]
    plan_file.write_text(portable(json.dumps({"profile": name, "runs": summary}, indent=1)))
    ordered = execution_order(planned, prof)
    if only:
        ordered = runs.select(ordered, only, label="d4rl", profile=name, hint="--plan-only lists them all", echo=echo)
    if logger not in (None, "none"):
        check_available(logger)
    work = as_runs(ordered, vmap_seeds=vmap_seeds, logger=logger,
                   logdir=(out_dir / ("tensorboard" if logger == "tensorboard" else "wandb")).resolve())
    if vmap_seeds:
        batches = [r for r in work if r.members]
        echo(f"[d4rl] vmap over seeds: {sum(len(b.members) for b in batches)} jax runs train in {len(batches)} "
             "seed batches (one process each)")
    if plan_only:
        echo(f"[d4rl] --plan-only: wrote {plan_file}")
        return
    failures = [] if report_only else runs.execute_plan(
        work, runs_dir, runs.make_executor(executor, workers=workers, address=address, pin_cores=pin_cores),
        label="d4rl", max_runs=max_runs, echo=echo,
        on_written=lambda record: campaign.prune(out_dir, planned, echo))   # a finished run's parked copy goes
    summary = plan_summary(planned, runs_dir)
    failed = dict(failures)
    for s in summary:
        if s["run_id"] in failed:
            s["status"], s["reason"] = "failed", failed[s["run_id"]]
    plan_file.write_text(portable(json.dumps({"profile": name, "runs": summary}, indent=1)))
    report = d4rl_report.write(out_dir, prof, summary, full_summary, reps=int(prof.get("bootstrap_reps", stats.REPS)))
    echo(f"[d4rl] report: {report}")
    if failures:
        raise RuntimeError(f"{len(failures)} run(s) failed (the others are saved; rerun to resume): "
                           + "; ".join(f"{i}: {e}" for i, e in failures))
