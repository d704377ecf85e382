"""The D4RL reproduction's plan: every run of a profile, its settings, fingerprint and status.

A **run** is (algorithm, task, dataset, seed, settings): its settings are the per-task YAML
(``configs/deep/<algorithm>/<task>.yaml``: Table 4's α and μ_Q, CORL's per-task choices),
then the profile's overrides, then the group's, then the swept value. Runs with the same
settings are shared between groups. :func:`plan` makes them from a profile
(:mod:`impls.experiments.d4rl_profiles`); :func:`as_runs` hands them to the runner
(:mod:`impls.experiments.runs`) as calls of the worker :func:`impls.experiments.d4rl.execute_run`,
named by string (the worker is resolved in its process), and :func:`plan_summary` says which are
done for the report.

**Data.** A task's ``datasets`` entry lists where its data may come from, in order (a
Minari id, a D4RL id, a forged id); the first that is on this machine is used, else the first
that the forge can make (it is made in the worker, under a lock, on first use), else the
task's runs are *blocked* and the plan says how to get the data. The source is part of a
run's settings: data added later redoes the runs that used a stand-in.

The layer over the profiles and under everything that reads a plan: the campaign
(:mod:`impls.experiments.campaign`), the calibration, the report and the driver
(:mod:`impls.experiments.d4rl`, which hands these names on).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

from impls.common import deep_configs as dc
from impls.common.deep_configs import ALGORITHMS, JAX_ALGORITHMS, build_configs, family_of, fingerprint_dict
from impls.common.live_log import LoggerSpec
from impls.data import sources
from impls.experiments import runs
from impls.experiments.d4rl_profiles import RUN_KEYS, TASK_CONFIG_DIR

# A task's data source is resolved by impls.data.sources here, and loaded (or forged) by
# impls.data.loaders in the worker.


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
        # fingerprint_dict: settings added later, at their old value, are left out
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


def task_defaults(algorithm: str, task: str) -> dict:
    """The per-task YAML's settings of ``algorithm`` on ``task`` ({} when it has none)."""
    import yaml  # here, not at the top: pyyaml is the optional `reports` extra

    path = TASK_CONFIG_DIR / algorithm / f"{task}.yaml"
    return (yaml.safe_load(path.read_text()) or {}) if path.is_file() else {}


def _overrides_for(layer: dict | None, algorithm: str) -> dict:
    """A profile's or group's ``overrides``: {algorithm or family or "all": {setting: value}}."""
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

    return {"framework": "jax"} if profile.get("jax_where_supported") and algorithm in JAX_ALGORITHMS else {}


def _algorithms() -> list[str]:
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
                base = {**run_defaults, **task_defaults(algorithm, task),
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
    seed become one Run (its members the per-seed runs) trained by
    :func:`impls.experiments.d4rl.execute_seed_batch` (the workers are named by string: the runner
    imports them in the worker process). ``logger`` (tensorboard, wandb): each run's metrics also go
    to that live logger under ``logdir``, named by the run id (impls.common.live_log)."""

    def spec(r: D4RLRun):
        return LoggerSpec(logger, None if logdir is None else str(logdir), r.run_id)

    live = logger not in (None, "none")
    out = []
    planned = [r for r in planned if not r.blocked]
    for group in (seed_batches(planned) if vmap_seeds else [[r] for r in planned]):
        cost = sum(float(r.settings["steps"]) * relative_cost(r.algorithm) for r in group)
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
                                          -float(r.settings["steps"]) * relative_cost(r.algorithm)))


def relative_cost(algorithm: str) -> float:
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

