"""The D4RL reproduction (Section 6.2-6.3, Appendices G-I): Table 1, Tables 5-6, Figs. 3 and 10.

    python -m impls.experiments.reproduce d4rl [--profile smoke|quick|full] [--executor local|ray]
                                               [--address ADDR] [--workers N] [--max-runs N] [--plan-only]

A **profile** (``configs/d4rl/<profile>.yaml``, each value marked as the paper's or ours) says
which groups of runs to make -- Table 1's algorithms x tasks x seeds, the Fig. 3 and Fig. 10 α
and μ_Q sweeps, the entropy-optimiser comparison, a rate calibration -- with which data,
how many updates and how often to evaluate, and which claims the report decides.

A **run** is (algorithm, task, dataset, seed, settings): its settings are the per-task YAML
(``configs/deep/<algorithm>/<task>.yaml``: Table 4's α and μ_Q, CORL's per-task choices),
then the profile's overrides, then the group's, then the swept value. Runs with the same
settings are shared between groups. Each is trained by the one training loop
(:mod:`impls.common.training`: checkpoints, resume, divergence stop) in
``runs/_work/<run_id>-<key>/`` and summarised in ``runs/<run_id>.json`` (config, seed,
framework, commit, dataset provenance, wall time, learning curves, diagnostics, final
score); :mod:`impls.experiments.runs` plans, executes (local processes or Ray) and resumes
them, and :mod:`impls.experiments.d4rl_report` writes ``reports/d4rl/`` from the run files.

**Data.** A task's ``datasets`` entry lists where its data may come from, in order (a
Minari id, a D4RL id, a forged id); the first that is on this machine is used, else the first
that the forge can make (it is made in the worker, under a lock, on first use), else the
task's runs are *blocked* and the plan says how to get the data. The source is part of a
run's settings: data added later redoes the runs that used a stand-in.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from impls import resources
from impls.common.stability import returns_to_go  # each transition's discounted return-to-go
from impls.data import loaders, sources
from impls.experiments import runs

CONFIG_DIR = resources.config_dir()   # shipped in the wheel (impls.resources)
PROFILE_DIR = CONFIG_DIR / "d4rl"
TASK_CONFIG_DIR = CONFIG_DIR / "deep"
PROFILES = ("smoke", "quick", "sensitivity", "long", "full")
#: run-config keys a profile or group may set (everything else is an algorithm setting)
RUN_KEYS = ("steps", "eval_every", "eval_episodes", "log_every", "checkpoint_every", "framework",
            "divergence_stop", "divergence_q_factor")


def load_profile(name: str) -> dict:
    import yaml

    path = PROFILE_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown d4rl profile {name!r}; choose from "
                         f"{', '.join(sorted(p.stem for p in PROFILE_DIR.glob('*.yaml')))}")
    profile = yaml.safe_load(path.read_text())
    if profile.get("extends"):
        profile = _extend(load_profile(profile["extends"]), profile, path)
    profile["profile"] = name
    for key in ("groups", "datasets", "seeds", "steps"):
        if key not in profile:
            raise ValueError(f"{path}: missing required key {key!r}")
    return profile


#: profile keys whose entries an extending profile adds to (a mapping: by name; a list: appended)
MERGED_KEYS = ("groups", "datasets", "overrides", "claims", "sensitivity")


def _extend(base: dict, child: dict, path: Path) -> dict:
    """``extends: <profile>``: the base profile's every key, the child's top-level keys replacing
    them, except MERGED_KEYS, whose entries are added (a group or dataset the base already has is an
    error: an extension adds runs, it does not change the base's, so their run files stay shared)."""
    out = {**base, **{k: v for k, v in child.items() if k not in MERGED_KEYS and k != "extends"}}
    for key in MERGED_KEYS:
        mine, theirs = base.get(key), child.get(key)
        if theirs is None:
            continue
        if mine is None:
            out[key] = theirs
        elif isinstance(mine, list):
            out[key] = [*mine, *theirs]
        else:
            clash = sorted(set(mine) & set(theirs))
            if clash:
                raise ValueError(f"{path}: {key} {clash} already in profile {child['extends']!r}; an extending "
                                 "profile only adds entries (change the base profile instead)")
            out[key] = {**mine, **theirs}
    changed = [k for k in RUN_KEYS + ("seeds",) if k in child and child[k] != base.get(k)]
    if changed:
        raise ValueError(f"{path}: sets {changed}, which would change every run of profile {child['extends']!r}; "
                         "set them per group instead")
    return out


# ----------------------------------------------------------------------------- data
# A task's data source is resolved by impls.data.sources and loaded (or forged) by impls.data.loaders.


# ----------------------------------------------------------------------------- the plan

@dataclass(frozen=True)
class D4RLRun:
    """One run of the reproduction (picklable: it travels to the worker)."""

    algorithm: str
    task: str
    seed: int
    label: str                 # "default", or the settings that differ from the task's defaults
    settings: dict             # algorithm + run settings after every layer (what build_configs gets)
    sweep: dict                # the swept / group-overridden settings that made the label
    dataset: dict | None       # the data candidate used ({"id", options}); None when blocked
    data_note: str             # how the data was chosen, or why the run is blocked
    groups: tuple = ()
    profile: str = ""

    @property
    def run_id(self) -> str:
        return f"{self.algorithm}__{self.task}__{self.label}__seed{self.seed}"

    @property
    def blocked(self) -> bool:
        return self.dataset is None

    def _hash(self, settings: dict) -> str:
        from impls.common.deep_configs import fingerprint_dict  # settings added later, at their old value, left out

        blob = json.dumps({"algorithm": self.algorithm, "task": self.task, "seed": self.seed,
                           "settings": fingerprint_dict(settings),
                           "dataset": self.dataset}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @property
    def fingerprint(self) -> str:
        """Every setting the run reads (a change redoes it)."""
        return self._hash(self.settings)

    @property
    def work_key(self) -> str:
        """The settings that fix the training directory: all but the number of updates, so that a
        run given more updates continues from its checkpoint instead of starting over."""
        return self._hash({k: v for k, v in self.settings.items() if k != "steps"})


def _task_defaults(algorithm: str, task: str) -> dict:
    import yaml

    path = TASK_CONFIG_DIR / algorithm / f"{task}.yaml"
    return (yaml.safe_load(path.read_text()) or {}) if path.is_file() else {}


def _overrides_for(layer: dict | None, algorithm: str) -> dict:
    """A profile's or group's ``overrides``: {algorithm or family or "all": {setting: value}}."""
    from impls.common.deep_configs import family_of

    layer = layer or {}
    unknown = set(layer) - {"all", "sac", "td3", "iql", "bc"} - set(_algorithms())
    if unknown:
        raise ValueError(f"overrides keys must be 'all', a family (sac, td3, iql, bc) or an algorithm; got "
                         f"{sorted(unknown)}")
    out = {}
    for key in ("all", family_of(algorithm), algorithm):
        out.update(layer.get(key) or {})
    return out


def _framework_for(profile: dict, algorithm: str) -> dict:
    """``jax_where_supported: true`` (``--framework jax``): the algorithms the jax trainer implements
    train with it, the rest with torch."""
    from impls.jax_impl.deep.agents import JAX_ALGORITHMS  # a list only: no jax import

    return {"framework": "jax"} if profile.get("jax_where_supported") and algorithm in JAX_ALGORITHMS else {}


def _algorithms() -> list[str]:
    from impls.common.deep_configs import ALGORITHMS

    return list(ALGORITHMS)


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "-".join(_fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _resolved(algorithm: str, settings: dict, where: str) -> dict:
    """Every setting's value (algorithm and run config) after defaults and ``settings``; a bad
    setting is a ValueError that says ``where`` it came from."""
    from impls.common import deep_configs as dc
    from impls.common.deep_configs import build_configs

    try:
        algo_cfg, run_cfg = build_configs(algorithm, settings, {})
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    return {**dc.to_dict(run_cfg), **dc.to_dict(algo_cfg)}


def _same(a, b) -> bool:
    def norm(x):
        return list(x) if isinstance(x, tuple) else (float(x) if isinstance(x, int) and not isinstance(x, bool) else x)

    return json.dumps(norm(a), default=str) == json.dumps(norm(b), default=str)


def plan(profile: dict, resolve_data: bool = True) -> list[D4RLRun]:
    """Every run of a profile, shared between groups where the settings agree. With
    ``resolve_data=False`` the data is not looked up (a plan for projecting wall time)."""
    algorithms = _algorithms()
    run_defaults = {k: profile[k] for k in RUN_KEYS if k in profile}
    data_cache: dict[str, tuple[dict | None, str]] = {}
    planned: dict[str, D4RLRun] = {}
    for gname, group in profile["groups"].items():
        for key in ("tasks", "algorithms"):
            if not group.get(key):
                raise ValueError(f"profile {profile['profile']!r}, group {gname!r}: missing {key!r}")
        bad = [a for a in group["algorithms"] if a not in algorithms]
        if bad:
            raise ValueError(f"group {gname!r}: unknown algorithm(s) {bad}; choose from {algorithms}")
        sweep = group.get("sweep") or {}
        combos = [dict(zip(sweep, values)) for values in itertools.product(*sweep.values())] or [{}]
        seeds = group.get("seeds", profile["seeds"])
        for task in group["tasks"]:
            if task not in profile["datasets"]:
                raise ValueError(f"group {gname!r} uses task {task!r}, which has no entry under 'datasets'")
            if task not in data_cache:
                data_cache[task] = (sources.resolve(task, profile["datasets"][task]) if resolve_data
                                    else (sources.candidates(profile["datasets"][task])[0], "not resolved (projection)"))
            dataset, note = data_cache[task]
            for algorithm in group["algorithms"]:
                where = f"group {gname!r}, {algorithm} on {task}"
                base = {**run_defaults, **_task_defaults(algorithm, task),
                        **_overrides_for(profile.get("overrides"), algorithm), **_framework_for(profile, algorithm)}
                defaults = _resolved(algorithm, base, where)     # what the label compares against
                for combo in combos:
                    changed = {**_overrides_for(group.get("overrides"), algorithm),
                               **{k: v for k, v in group.items() if k in RUN_KEYS}, **combo}
                    # every setting's resolved value: the fingerprint sees a changed default too
                    settings = {k: v for k, v in _resolved(algorithm, {**base, **changed}, where).items()
                                if k not in ("progress", "num_threads", "seed")}
                    differs = {k: v for k, v in changed.items() if not _same(defaults.get(k), v)}
                    label = group.get("label") or (",".join(f"{k}={_fmt(v)}" for k, v in sorted(differs.items()))
                                                   if differs else "default")
                    for seed in seeds:
                        run = D4RLRun(algorithm, task, int(seed), label, {**settings, "seed": int(seed)}, differs,
                                      dataset, note, (gname,), profile["profile"])
                        old = planned.get(run.run_id)
                        if old is None:
                            planned[run.run_id] = run
                        elif old.fingerprint != run.fingerprint:
                            raise ValueError(f"groups {old.groups} and {gname!r} both make run {run.run_id} with "
                                             "different settings; give one group a 'label'")
                        elif gname not in old.groups:
                            planned[run.run_id] = D4RLRun(**{**old.__dict__, "groups": old.groups + (gname,)})
    return list(planned.values())


def _batchable(r: D4RLRun) -> bool:
    from impls.jax_impl.deep.agents import JAX_ALGORITHMS  # a list only: no jax import

    return r.settings.get("framework") == "jax" and r.algorithm in JAX_ALGORITHMS and not r.blocked


def seed_batches(planned: list[D4RLRun]) -> list[list[D4RLRun]]:
    """The jax runs that differ only in their seed, grouped (sorted by seed); every other run alone."""
    groups: dict[tuple, list[D4RLRun]] = {}
    for r in planned:
        key = ((r.algorithm, r.task, r.label, r.dataset["id"] if r.dataset else None,
                json.dumps({k: v for k, v in r.settings.items() if k != "seed"}, sort_keys=True, default=str))
               if _batchable(r) else ("single", r.run_id))
        groups.setdefault(key, []).append(r)
    return [sorted(g, key=lambda r: r.seed) for g in groups.values()]


def as_runs(planned: list[D4RLRun], vmap_seeds: bool = False, logger: str | None = None,
            logdir: str | Path | None = None) -> list[runs.Run]:
    """One runs.Run per planned run; with ``vmap_seeds``, the jax runs that differ only in their
    seed become one Run (its members the per-seed runs) trained by :func:`execute_seed_batch`.
    ``logger`` (tensorboard, wandb): each run's metrics also go to that live logger under
    ``logdir``, named by the run id (impls.common.live_log)."""
    from impls.common.live_log import LoggerSpec

    def spec(r: D4RLRun):
        return LoggerSpec(logger, None if logdir is None else str(logdir), r.run_id)

    live = logger not in (None, "none")
    out = []
    planned = [r for r in planned if not r.blocked]
    for group in (seed_batches(planned) if vmap_seeds else [[r] for r in planned]):
        cost = sum(float(r.settings["steps"]) * _relative_cost(r.algorithm) for r in group)
        if len(group) == 1:
            r = group[0]
            out.append(runs.Run(r.run_id, r.fingerprint, "impls.experiments.d4rl:execute_run",
                                (r, spec(r)) if live else (r,), cost=cost, arrays=False))
        else:
            first = group[0]
            batch_id = f"{first.algorithm}__{first.task}__{first.label}__seeds{'-'.join(str(r.seed) for r in group)}"
            out.append(runs.Run(batch_id, "+".join(r.fingerprint for r in group),
                                "impls.experiments.d4rl:execute_seed_batch",
                                (tuple(group), [spec(r) for r in group]) if live else (tuple(group),), cost=cost,
                                arrays=False, members=tuple((r.run_id, r.fingerprint) for r in group)))
    return out


def execution_order(planned: list[D4RLRun], profile: dict) -> list[D4RLRun]:
    """The order runs start in: those whose data is already here first (a forge waits for no one);
    then, with the profile's ``seed_major: true``, seed by seed (a session cut short leaves whole rows
    of seeds behind it); then the longest first, so that the workers stay busy to the end."""
    return sorted(planned, key=lambda r: (r.data_note != "present on this machine",
                                          r.seed if profile.get("seed_major") else 0,
                                          -float(r.settings["steps"]) * _relative_cost(r.algorithm)))


def _relative_cost(algorithm: str) -> float:
    """Rough cost of one update relative to CVP-SAC's (for the ETA only; measured on this machine)."""
    return {"cvp_sac": 1.0, "cql": 2.3, "sac": 0.25, "cvp_td3": 0.9, "td3": 0.15, "td3_bc": 0.15,
            "iql": 0.15, "bc": 0.05}.get(algorithm, 1.0)


def plan_summary(planned: list[D4RLRun], runs_dir: Path) -> list[dict]:
    """One dict per planned run, with its status (done / todo / failed / blocked) -- for the report."""
    out = []
    for r in planned:
        status, reason = "todo", None
        if r.blocked:
            status, reason = "blocked", r.data_note
        elif runs.is_done(runs.Run(r.run_id, r.fingerprint, "", arrays=False), runs_dir):
            status = "done"
        out.append({"run_id": r.run_id, "algorithm": r.algorithm, "task": r.task, "groups": list(r.groups),
                    "seed": r.seed, "steps": int(r.settings["steps"]), "label": r.label, "status": status,
                    "reason": reason, "eval_every": int(r.settings.get("eval_every", 0)),
                    "eval_episodes": int(r.settings.get("eval_episodes", 0))})
    return out


# ----------------------------------------------------------------------------- one run (worker)

def stability_scale(prepared, gamma: float) -> dict:
    """A run file's ``stability_scale`` (impls.common.stability.DataScale's fields) for the prepared
    data (its mean return-to-go is the one ``prepare`` computed)."""
    return {"r_min": float(prepared.rewards.min()), "r_max": float(prepared.rewards.max()), "gamma": float(gamma),
            "mu_q": float(prepared.mu_q), "mean_return_to_go": float(prepared.mean_return_to_go)}


def supportable_q(rewards, terminals, timeouts, gamma: float) -> float:
    """The largest discounted return of any trajectory suffix in the data: what a critic of the
    data's own behaviour can support. Its limits: a policy that stitches pieces of trajectories
    can be worth more, and the trainer's q1_max is the largest Q over one batch of data pairs."""
    return float(returns_to_go(rewards, terminals, timeouts, gamma).max())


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
    from impls.common.deep_configs import build_configs

    if run.blocked:
        raise RuntimeError(f"{run.run_id} is blocked: {run.data_note}")
    return build_configs(run.algorithm, {**run.settings, "progress": True, "num_threads": 1}, {})


def execute_run(run: D4RLRun, logger=None, *, work_dir: Path) -> tuple[dict, None]:
    """Train and evaluate one run; its record (runs.execute writes it as runs/<run_id>.json).
    ``logger``: a live logger spec (impls.common.live_log.LoggerSpec), or None."""
    from impls.common.preprocess import prepare
    from impls.common.training import TrainingDiverged, train

    algo_cfg, run_cfg = _run_configs(run)
    os.environ.setdefault("CVP_PROGRESS_LINES", "60")   # one progress line a minute per run (several workers)
    data = loaders.load_or_forge(run.dataset)
    prepared = prepare(data, algo_cfg, divergence_q_factor=run_cfg.divergence_q_factor)   # once: training and record
    out = Path(work_dir) / f"{run.run_id}-{run.work_key}"
    from impls.experiments import campaign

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
    from impls.common.preprocess import prepare
    from impls.common.training import train_seed_batch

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


def _record(run: D4RLRun, algo_cfg, run_cfg, data, prepared, out: Path, diverged: dict | None, result,
            train_wall: float) -> dict:
    """A run's record from its training directory (metrics, evaluations, divergence); ``prepared``: the
    data as the run trained on it (the Q bound, the preprocessed rewards); ``result``: the training
    call's :class:`~impls.common.training.TrainResult` (None when it diverged: no rates)."""
    from impls.common import deep_configs as dc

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
              "updates_per_s": result.updates_per_s if result else None, "train_wall_s": train_wall,
              # the loop's own rate (evaluation excluded) and where its time went: beside nox -s bench's rate
              "updates_per_s_excluding_eval": result.updates_per_s_excluding_eval if result else None,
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
    from impls.experiments import campaign, d4rl_report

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
    plan_file.write_text(d4rl_report._portable(json.dumps({"profile": name, "runs": summary}, indent=1)))
    ordered = execution_order(planned, prof)
    if only:
        ordered = runs.select(ordered, only, label="d4rl", profile=name, hint="--plan-only lists them all", echo=echo)
    if logger not in (None, "none"):
        from impls.common.live_log import check_available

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
    plan_file.write_text(d4rl_report._portable(json.dumps({"profile": name, "runs": summary}, indent=1)))
    from impls.experiments import stats

    report = d4rl_report.write(out_dir, prof, summary, full_summary, reps=int(prof.get("bootstrap_reps", stats.REPS)))
    echo(f"[d4rl] report: {report}")
    if failures:
        raise RuntimeError(f"{len(failures)} run(s) failed (the others are saved; rerun to resume): "
                           + "; ".join(f"{i}: {e}" for i, e in failures))
