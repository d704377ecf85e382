"""``cvp-tune-alpha``: App. H's rule as a tool -- the smallest α whose training is stable, chosen from
the training diagnostics alone (no simulator), by successive halving over a log ladder of α.

    cvp-tune-alpha hopper-medium                         # forged data if no D4RL/Minari copy is here
    cvp-tune-alpha halfcheetah-medium --alphas 1e-6 1e-5 1e-4 1e-3 1e-2 --first-steps 5000 --rounds 3
    cvp-tune-alpha hopper-medium --eval-episodes 10      # also score each run (validation only)

App. H: "the optimal regularisation strength should be as small as possible while still ensuring
stable training"; "the pattern of choosing the lowest α before training instability arises [was]
generally leading to good ground-truth evaluation performance". Stability is
:func:`impls.common.stability.verdict` on each run's metric stream, with thresholds derived from
the data (reward range, γ, μ_Q, return-to-go).

Successive halving (:func:`successive_halving`): round r trains every surviving α for
``first_steps · eta^r`` updates with ``seeds[r]`` seeds. An α is *stable* in a round iff every
seed's verdict is. The unstable ones drop out, and of the stable ones the smallest ⌈k / eta⌉ go on
(the rule wants the smallest stable α; a larger one only regularises more). If no α of a round is
stable, the next round tries the ladder's values above the largest one tried (if there are none,
the tool says that the ladder is too low). The answer is the smallest α stable in every seed of
the last round it reached, with every verdict as evidence.

The runs are the D4RL reproduction's (:mod:`impls.experiments.d4rl`: CVP-SAC with the task's
per-task settings, the planner, the executors, resumable run files): a profile is made for each
round in code, under ``<out>/<task>/runs``; a rerun reads finished runs instead of training them.
``--eval-episodes 0`` (the default) never touches the simulator; validation (the regret against the
best α in hindsight) passes a positive number and reads the scores the tool did not use.

Validation (``--validate-seeds N``, :func:`validate`): after the tuning, every α of the ladder (and
the paper's: Table 4's on D4RL, App. F's on the maze) trains at the last round's budget with N
seeds, and so does the adaptive α (``adaptive_alpha``: dual ascent from ``--adaptive-start``). The
regret of a way of choosing α is the best fixed α's mean score in hindsight minus the mean score of
the α it chose; ``<out>/README.md`` gathers every task's regret table (:func:`write_index`).

    cvp-tune-alpha maze/goal_directed --algorithm cvp_td3 --first-steps 750 --validate-seeds 3
    cvp-tune-alpha hopper-medium --eval-episodes 10 --validate-seeds 2
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from impls.common import stability
from impls.common.cli_text import plain
from impls.common.deep_configs import SACConfig
from impls.data.forge import DEFAULT_SIZE
from impls.experiments import d4rl_plan, gp, stats
from impls.experiments.d4rl_profiles import load_profile
from impls.experiments.runs import execute_plan, make_executor

#: the default ladder: Table 4's α span (1e-5 ... 1e-1) and one decade below
DEFAULT_ALPHAS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


@dataclass
class Round:
    steps: int
    alphas: list[float]
    seeds: list[int]
    verdicts: dict = field(default_factory=dict)     # alpha -> [(seed, Verdict, score or None)]

    def stable(self, alpha: float) -> bool:
        return all(t[1].stable for t in self.verdicts[alpha])

    def updates(self) -> int:
        """Updates this round trained (every α, every seed)."""
        return self.steps * sum(len(self.verdicts[a]) for a in self.alphas)


@dataclass
class Result:
    chosen: float | None
    rounds: list[Round]
    note: str


def successive_halving(alphas, evaluate: Callable[..., dict], *, rounds: int = 3,
                       eta: int = 2, first_steps: int = 5000, seeds=(1, 2, 2)) -> Result:
    """The smallest stable α of the ladder ``alphas``. ``evaluate(alphas, seeds, steps)`` trains
    each α with each seed for ``steps`` updates and returns {alpha: [(seed, Verdict, score,
    final α), ...]} (the score, ground truth, is only reported: None when not evaluated; the final
    α differs from the α only for an adaptive run; evaluators may leave it out)."""
    ladder = sorted(float(a) for a in alphas)
    if not ladder or any(a <= 0 for a in ladder):
        raise ValueError(f"the α ladder must be positive numbers, got {list(alphas)}")
    if rounds < 1 or eta < 2 or first_steps < 1:
        raise ValueError("need rounds >= 1, eta >= 2 and first_steps >= 1")
    seeds = list(seeds) + [list(seeds)[-1]] * max(0, rounds - len(seeds))
    alive, done, chosen, note = list(ladder), [], None, ""
    for r in range(rounds):
        rnd = Round(steps=int(first_steps * eta ** r), alphas=alive, seeds=list(range(int(seeds[r]))))
        rnd.verdicts = evaluate(rnd.alphas, rnd.seeds, rnd.steps)
        done.append(rnd)
        stable = [a for a in rnd.alphas if rnd.stable(a)]
        if stable:
            chosen = stable[0]
            alive = stable[:max(1, math.ceil(len(stable) / eta))]
            note = f"the smallest α stable in every seed of round {r + 1} ({rnd.steps} updates)"
        else:
            higher = [a for a in ladder if a > max(rnd.alphas)]
            if not higher:
                chosen = None
                note = (f"no α of the ladder was stable in round {r + 1} ({rnd.steps} updates): the ladder is too "
                        f"low; extend it above {max(ladder):g}")
                break
            alive = higher[:max(1, math.ceil(len(higher) / eta))]
            chosen, note = None, f"no α was stable in round {r + 1}; the last round tried {alive}"
    return Result(chosen, done, note)


def plan_cost(n_alphas: int, *, rounds: int = 3, eta: int = 2, first_steps: int = 5000, seeds=(1, 2, 2),
              validate_seeds: int = 0) -> dict:
    """What :func:`successive_halving` (and :func:`validate`) can train at most, before any verdict is
    known: per round the most α it can keep (round 1: the ladder; then ⌈round-before / eta⌉ when some α
    is stable, or up to ⌈(ladder - 1) / eta⌉ from above the tried ones when none is), times the round's
    seeds, at ``first_steps · eta^r`` updates each. Validation adds every α of the ladder, the paper's
    and the adaptive one with ``validate_seeds`` seeds at the last round's budget. Returns
    {"rounds": [(α, seeds, updates per run)], "runs", "updates"} (upper bounds)."""
    seeds = list(seeds) + [list(seeds)[-1]] * max(0, rounds - len(seeds))
    per_round, alive = [], int(n_alphas)
    for r in range(rounds):
        per_round.append((alive, int(seeds[r]), int(first_steps * eta ** r)))
        alive = math.ceil(alive / eta) if r == 0 else max(math.ceil(alive / eta), math.ceil((n_alphas - 1) / eta))
        alive = max(alive, 1)
    runs = sum(a * k for a, k, _ in per_round)
    updates = sum(a * k * n for a, k, n in per_round)
    if validate_seeds and per_round:
        extra = (int(n_alphas) + 2) * int(validate_seeds)      # the ladder, the paper's α, the adaptive α
        runs += extra
        updates += extra * per_round[-1][2]
    return {"rounds": per_round, "runs": runs, "updates": updates}


def cost_text(cost: dict) -> str:
    """:func:`plan_cost` in a sentence."""
    rounds = "; ".join(f"round {r + 1}: {a} α × {k} seed{'s' * (k != 1)} × {n:,} updates"
                       for r, (a, k, n) in enumerate(cost["rounds"]))
    return f"at most {cost['runs']} runs, {cost['updates']:,} updates ({rounds})"


# ----------------------------------------------------------------------------- the D4RL runner

def d4rl_evaluator(task: str, out_dir: Path, *, algorithm: str = "cvp_sac", data: str | None = None,
                   data_size: int | None = None, eval_episodes: int = 0, overrides: dict | None = None, executor: str = "local",
                   workers: int = 2, address: str | None = None, adaptive_lr: float | None = None, echo=print):
    """``evaluate`` for :func:`successive_halving` on a D4RL task: the reproduction's planner and
    executors; run files in ``out_dir/runs``. ``evaluate(..., adaptive=True)`` trains the adaptive α
    (``adaptive_alpha``) from each given α instead."""
    full = load_profile("full")
    if task not in full["datasets"]:
        raise ValueError(f"unknown D4RL task {task!r}; choose from {', '.join(sorted(full['datasets']))}")
    dataset = ({"id": data, **({"size": int(data_size)} if data_size else {})} if data is not None
               else full["datasets"][task])
    runs_dir = Path(out_dir) / "runs"

    def evaluate(alphas, seeds, steps, adaptive=False):
        # the budget is set by the group, so that it is in every run's id (label "alpha=...,steps=...");
        # the adaptive runs' setting is the group's too, so that it is in their label
        group = f"{'adaptive_' if adaptive else ''}steps{steps}"
        adaptive_settings = _adaptive_settings(adaptive, adaptive_lr)
        profile = {"profile": f"tune_alpha_{task}", "framework": "torch", "steps": 1,
                   "eval_every": steps, "eval_episodes": eval_episodes, "log_every": max(1, steps // 40),
                   "checkpoint_every": max(1, steps // 4), "seeds": seeds, "datasets": {task: dataset},
                   "overrides": {algorithm: dict(overrides or {})},
                   "groups": {group: {"tasks": [task], "algorithms": [algorithm], "steps": steps,
                                      "overrides": {algorithm: adaptive_settings},
                                      "sweep": {"alpha": list(alphas)}}}}
        planned = d4rl_plan.plan(profile)
        blocked = [r for r in planned if r.blocked]
        if blocked:
            raise RuntimeError(f"no data for {task}: {blocked[0].data_note}")
        failures = execute_plan(d4rl_plan.as_runs(planned), runs_dir,
                                make_executor(executor, workers=workers, address=address),
                                label="tune-alpha", echo=echo)
        if failures:
            raise RuntimeError(f"{len(failures)} run(s) failed (rerun to resume): {failures}")
        out = {}
        for r in planned:
            record = json.loads((runs_dir / f"{r.run_id}.json").read_text())
            out.setdefault(float(r.settings["alpha"]), []).append(
                (r.seed, record_verdict(record), record.get("final_score"), final_alpha(record)))
        return out

    return evaluate


def _adaptive_settings(adaptive: bool, adaptive_lr: float | None) -> dict:
    """The settings that make a run train the adaptive α (none for a fixed α)."""
    if not adaptive:
        return {}
    return {"adaptive_alpha": True, **({"adaptive_alpha_lr": adaptive_lr} if adaptive_lr else {})}


def maze_evaluator(dataset: str, out_dir: Path, *, algorithm: str = "cvp_sac", overrides: dict | None = None,
                   executor: str = "local", workers: int = 2, address: str | None = None,
                   adaptive_lr: float | None = None, echo=print):
    """``evaluate`` for :func:`successive_halving` on App. F's deep maze (``dataset``: goal_directed or
    all_directions): the GP experiment's deep runs (impls.experiments.gp, its maze config's deep
    settings) with α and the budget as a variant; the score (ground truth, reported only) is the
    share of the 75 starts that reach the goal times the share of steps in the data's support.
    ``evaluate(..., adaptive=True)`` trains the adaptive α (``adaptive_alpha``) from each given α."""
    from impls.data.gp_datasets import MAZE_DATASETS  # here, not at the top: gp_datasets loads gymnasium (`envs`)

    if dataset not in MAZE_DATASETS:
        raise ValueError(f"unknown maze dataset {dataset!r}; choose from {sorted(MAZE_DATASETS)}")
    maze = gp.load_config("maze", False)
    runs_dir = Path(out_dir) / "runs"

    def evaluate(alphas, seeds, steps, adaptive=False):
        adaptive_settings = _adaptive_settings(adaptive, adaptive_lr)
        kind = "tune_alpha_adaptive" + (f"_lr{adaptive_lr:g}" if adaptive_lr else "") if adaptive else "tune_alpha"
        variants = {f"{kind}_{a:g}_steps{steps}": {"algorithm": algorithm,
                                                   "overrides": {**(overrides or {}), **adaptive_settings, "alpha": a,
                                                                 "steps": steps, "log_every": max(1, steps // 40),
                                                                 "eval_every": steps, "checkpoint_every": steps}}
                    for a in alphas}
        cfg = {**maze, "deep": {**maze["deep"], "variants": {**maze["deep"].get("variants", {}), **variants}}}
        specs = [(a, gp.RunSpec("maze_deep", "torch", seed, {"algorithm": algorithm, "dataset": dataset,
                                                             "variant": name}))
                 for a, name in zip(alphas, variants) for seed in seeds]
        failures = execute_plan([gp.as_run(spec, cfg) for _, spec in specs], runs_dir,
                                make_executor(executor, workers=workers, address=address),
                                label="tune-alpha", echo=echo)
        if failures:
            raise RuntimeError(f"{len(failures)} run(s) failed (rerun to resume): {failures}")
        out = {}
        for a, spec in specs:
            record = json.loads((runs_dir / f"{spec.run_id}.json").read_text())
            score = 100.0 * record["reached_goal"] / record["n_starts"] * record["support_fraction_mean"]
            out.setdefault(float(a), []).append((spec.seed, record_verdict(record), score, final_alpha(record)))
        return out

    return evaluate


def final_alpha(record: dict) -> float | None:
    """The α a run ended with: the adaptive α's last logged value, else the config's α."""
    trace = [v for v in (record.get("diagnostics") or {}).get("cvp_alpha", []) if v is not None]
    if trace:
        return float(trace[-1])
    cfg = record.get("config") or (record.get("settings") or {})
    return float(cfg["alpha"]) if "alpha" in cfg else None


def paper_alpha(task: str, algorithm: str = "cvp_sac") -> float:
    """The paper's α for ``task``: Table 4's on a D4RL task (configs/deep/cvp_sac/<task>.yaml), App.
    F's on the maze (gp_maze.yaml, deep.per_algorithm)."""
    if task.startswith("maze/"):
        return float(gp.load_config("maze", False)["deep"]["per_algorithm"][algorithm]["alpha"])
    return float(d4rl_plan.task_defaults(algorithm, task).get("alpha", SACConfig().alpha))


# ----------------------------------------------------------------------------- validation: the regret

#: the regret table's rows
BEST, PAPER, TOOL, ADAPTIVE = ("best fixed α in hindsight", "the paper's α", "cvp-tune-alpha (App. H's rule)",
                               "adaptive α (dual ascent)")

@dataclass
class Validation:
    steps: int                    # the budget of each run: the tuning's last round's
    seeds: list[int]
    paper_alpha: float
    adaptive_start: float
    fixed: dict                   # alpha -> [(seed, Verdict, score, final α)]: every α of the ladder and the paper's
    adaptive: list                # [(seed, Verdict, score, final α)]: the adaptive α from adaptive_start
    tuning_updates: int           # what the tool trained, every round

    def mean(self, alpha: float) -> float:
        return _mean_score(self.fixed[alpha])

    def best_alpha(self) -> float:
        """The best fixed α in hindsight: the highest mean score over the seeds (ties: the smaller α)."""
        return max(sorted(self.fixed), key=lambda a: (self.mean(a), -a))


def _mean_score(trials) -> float:
    scores = [t[2] for t in trials]
    if any(sc is None for sc in scores):
        raise ValueError("a validation run has no score: validation needs the ground truth (--eval-episodes > 0)")
    return float(sum(scores) / len(scores))


def validate(result: Result, evaluate, *, ladder, seeds, paper_alpha: float, adaptive_start: float) -> Validation:
    """Every α of ``ladder`` and ``paper_alpha`` fixed, and the adaptive α from ``adaptive_start``, each
    with ``seeds`` at the last round's budget (the tool's last-round runs are shared, not retrained)."""
    if not result.rounds:
        raise ValueError("nothing to validate: the tuning ran no round")
    steps = result.rounds[-1].steps
    alphas = sorted({float(a) for a in ladder} | {float(paper_alpha)})
    fixed = evaluate(alphas, list(seeds), steps)
    adaptive = evaluate([float(adaptive_start)], list(seeds), steps, adaptive=True)[float(adaptive_start)]
    return Validation(steps, list(seeds), float(paper_alpha), float(adaptive_start), fixed, adaptive,
                      sum(r.updates() for r in result.rounds))


def regret_rows(result: Result, val: Validation) -> list[dict]:
    """The regret table: each way of choosing α, its α, its per-seed scores, mean and regret."""
    best = val.best_alpha()
    best_mean = val.mean(best)

    best_scores = [t[2] for t in val.fixed[best]]

    def row(method, alpha_text, trials):
        mean = _mean_score(trials)
        scores = [t[2] for t in trials]
        # 95% percentile-bootstrap CIs over seeds (stats.py); the best α's own regret is 0 by definition
        regret_ci = None if method == BEST else list(stats.difference_of_means_ci(best_scores, scores)[1:])
        return {"method": method, "alpha": alpha_text, "scores": scores, "mean": mean,
                "mean_ci": list(stats.mean_ci(scores)[1:]), "regret": best_mean - mean, "regret_ci": regret_ci}

    rows = [row(BEST, f"{best:g}", val.fixed[best]), row(PAPER, f"{val.paper_alpha:g}", val.fixed[val.paper_alpha])]
    if result.chosen is not None:
        rows.append(row(TOOL, f"{result.chosen:g}", val.fixed[result.chosen]))
    else:
        rows.append({"method": TOOL, "alpha": "none chosen", "scores": [], "mean": None, "mean_ci": None,
                     "regret": None, "regret_ci": None})
    finals = ", ".join("—" if t[3] is None else f"{t[3]:.2g}" for t in val.adaptive)
    rows.append(row(ADAPTIVE, f"{val.adaptive_start:g} → {finals}", val.adaptive))
    return rows


def regret_markdown(result: Result, val: Validation) -> str:
    rows = regret_rows(result, val)
    one_run = val.steps
    lines = [f"## Regret: {len(val.seeds)} seeds × {val.steps} updates each", "",
             ("Regret = the best fixed α's mean score in hindsight minus the method's mean score (the scores are "
              "the ground truth the tool never reads). Brackets: 95% percentile-bootstrap intervals over seeds "
              f"({stats.REPS} replications, seed {stats.SEED}; the regret's resamples the best α's seeds and the "
              f"method's independently). With {len(val.seeds)} seeds they are coarse (two seeds: an interval spans "
              "them), and the best α in hindsight is picked on the same scores, so its lead is biased upward."), "",
             "| method | α | score per seed | mean [95% CI] | regret [95% CI] |", "|---|---|---|---|---|"]
    for r in rows:
        per = ", ".join(f"{sc:.1f}" for sc in r["scores"]) or "—"
        mean = "—" if r["mean"] is None else f"{r['mean']:.1f} {_bracket(r.get('mean_ci'))}"
        regret = "—" if r["regret"] is None else f"{r['regret']:.1f} {_bracket(r.get('regret_ci'))}".rstrip()
        lines.append(f"| {r['method']} | {r['alpha']} | {per} | {mean} | {regret} |")
    lines += ["", (f"Cost of tuning: {val.tuning_updates:,} updates, {val.tuning_updates / one_run:.1f}× one run of "
                   f"{one_run:,} updates."), "", "Every fixed α (the ladder and the paper's):", "",
              ("| α | stable (every seed) | value fit per seed: (mean Q − μ_Q) / (data's return-to-go − μ_Q) "
               "| score per seed | mean |"), "|---|---|---|---|---|"]
    for a in sorted(val.fixed):
        trials = val.fixed[a]
        stable = ", ".join("yes" if t[1].stable else "no" for t in trials)
        fits = ", ".join("—" if t[1].value_fit is None else f"{t[1].value_fit:.2f}" for t in trials)
        lines.append(f"| {a:g} | {stable} | {fits} | {', '.join(f'{t[2]:.1f}' for t in trials)} "
                     f"| {val.mean(a):.1f} |")
    lines += ["", "Where the rule fails: " + rule_failures(result, val), ""]
    return "\n".join(lines)


def _bracket(ci) -> str:
    return "" if ci is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]"


def rule_failures(result: Result, val: Validation) -> str:
    """The findings against App. H's rule, in words, from the validation runs."""
    best = val.best_alpha()
    notes = []
    if result.chosen is None:
        notes.append("it chose no α")
    elif result.chosen != best:
        gap = val.mean(best) - val.mean(result.chosen)
        notes.append(f"it chose {result.chosen:g} (mean {val.mean(result.chosen):.1f}); the best fixed α is {best:g} "
                     f"(mean {val.mean(best):.1f}), a regret of {gap:.1f}")
    unstable_better = [a for a in sorted(val.fixed) if not all(t[1].stable for t in val.fixed[a])
                       and result.chosen is not None and val.mean(a) > val.mean(result.chosen)]
    if unstable_better:
        notes.append("α judged unstable at this budget score higher than the chosen one: "
                     + ", ".join(f"{a:g} ({val.mean(a):.1f})" for a in unstable_better))
    stable_worse = [a for a in sorted(val.fixed) if all(t[1].stable for t in val.fixed[a])
                    and result.chosen is not None and a < result.chosen]
    if stable_worse:
        notes.append("smaller α than the chosen one are stable at the validation budget (the tuning's shorter or "
                     "fewer-seed rounds ruled them out): " + ", ".join(f"{a:g}" for a in stable_worse))
    every = [t for trials in val.fixed.values() for t in trials]
    if (all(t[1].stable for t in every) and result.chosen is not None and result.chosen != best
            and result.chosen == min(val.fixed)):
        notes.append(f"every α of the ladder is stable in every seed at {val.steps:,} updates, so the rule cannot "
                     "separate them and answers with the ladder's smallest (App. H's instability had not arisen at "
                     "this budget)")
    text = ("; ".join(notes) + ".") if notes else "nowhere on this task: its α is the best fixed α in hindsight."
    fits = [t[1].value_fit for t in every if t[1].value_fit is not None]
    if fits and all(t[1].over_regularised for t in every):
        text += (f" The over-regularised flag fires for every α, the smallest included (value fits "
                 f"{min(fits):.2f}–{max(fits):.2f} of the data's return-to-go): at this budget the critics have not "
                 "reached the data's values whatever α is, so the flag reads the budget, not the prior.")
    return text


def validation_json(result: Result, val: Validation) -> dict:
    return {"steps": val.steps, "seeds": val.seeds, "paper_alpha": val.paper_alpha,
            "adaptive_start": val.adaptive_start, "tuning_updates": val.tuning_updates,
            "best_alpha": val.best_alpha(), "rows": regret_rows(result, val),
            "fixed": {f"{a:g}": [{"seed": t[0], "stable": t[1].stable, "summary": t[1].summary(),
                                  "value_fit": t[1].value_fit, "score": t[2]}
                                 for t in val.fixed[a]] for a in sorted(val.fixed)},
            "adaptive": [{"seed": t[0], "stable": t[1].stable, "summary": t[1].summary(),
                          "value_fit": t[1].value_fit, "score": t[2], "final_alpha": t[3]} for t in val.adaptive],
            "failures": rule_failures(result, val)}


def write_index(root: Path) -> Path:
    """``root/README.md``: every task's regret table, from the ``result.json`` files under ``root``."""
    root = Path(root)
    lines = ["# cvp-tune-alpha: the regret of choosing α", "",
             ("Generated by `impls/experiments/tune_alpha.py` (write_index) from the `*/result.json` files below. "
              "Regret: the best fixed α's mean score in hindsight minus the method's (scores: D4RL normalised score; "
              "maze: 100 × share of starts reaching the goal × share of steps in the data's support), with its 95% "
              "bootstrap interval over seeds in brackets."), "",
             ("| task | seeds × updates | best fixed α (mean) | paper's α: regret | tool's α: regret "
              "| adaptive α: regret | cost of tuning | where the rule fails |"), "|---|---|---|---|---|---|---|---|"]
    found = 0
    for path in sorted(root.glob("*/result.json")):
        res = json.loads(path.read_text())
        val = res.get("validation")
        if not val:
            continue
        found += 1
        by = {r["method"]: r for r in val["rows"]}
        cells = ["—" if by[m]["regret"] is None
                 else f"{by[m]['alpha']}: {by[m]['regret']:.1f} {_bracket(by[m].get('regret_ci'))}".rstrip()
                 for m in (PAPER, TOOL, ADAPTIVE)]
        best = by[BEST]
        lines.append(f"| {res['task']} ({res.get('algorithm', 'cvp_sac')}) | {len(val['seeds'])} × {val['steps']:,} "
                     f"| {best['alpha']} ({best['mean']:.1f}) | {' | '.join(cells)} "
                     f"| {val['tuning_updates'] / val['steps']:.1f}× one run | {val['failures']} |")
    if not found:
        lines.append("| no validated task yet (`cvp-tune-alpha TASK --validate-seeds N`) | | | | | | | |")
    out = root / "README.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def record_verdict(record: dict) -> stability.Verdict:
    """The stability verdict of one run file (D4RL or deep maze): its ``diagnostics`` stream and
    its ``stability_scale``."""
    if "stability_scale" not in record or "diagnostics" not in record:
        raise ValueError(f"run {record.get('run_id')}: no 'stability_scale' or 'diagnostics' (made before the "
                         "stability verdict existed); delete the run file to redo it")
    v = stability.verdict(record["diagnostics"], stability.DataScale(**record["stability_scale"]))
    if record.get("diverged"):                 # the trainer stopped it: unstable whatever the stream shows
        v = replace(v, stable=False, over_regularised=None,
                    checks=[*v.checks, ("not stopped as diverged", False,
                                        f"stopped at {record['diverged'].get('step')}")])
    return v


# ----------------------------------------------------------------------------- report and CLI

def markdown(task: str, result: Result, command: str) -> str:
    lines = [f"# cvp-tune-alpha: {task}", "",
             f"**Chosen α: {result.chosen:g}** -- {result.note}." if result.chosen is not None
             else f"**No α chosen** -- {result.note}.", "",
             (f"Generated by `{command}` (impls/experiments/tune_alpha.py) from the run files in `runs/`. Rule: "
              "App. H's smallest α whose training is stable, by successive halving; stability from the diagnostics "
              "alone (impls/common/stability.py: finite; every Q statistic within q_max = max|r|/(1-γ) + |μ_Q|; not "
              "heading out of it at twice the run; the Bellman loss below q_max²)."), ""]
    for i, rnd in enumerate(result.rounds):
        lines += [f"## Round {i + 1}: {rnd.steps} updates, seeds {rnd.seeds}", "",
                  "| α | stable in every seed | per seed | score (validation only) |", "|---|---|---|---|"]
        for a in rnd.alphas:
            per = "; ".join(f"seed {t[0]}: {t[1].summary()}" for t in rnd.verdicts[a])
            scores = ", ".join("—" if t[2] is None else f"{t[2]:.1f}" for t in rnd.verdicts[a])
            lines.append(f"| {a:g} | {'yes' if rnd.stable(a) else 'no'} | {per} | {scores} |")
        lines.append("")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    default_cost = cost_text(plan_cost(len(DEFAULT_ALPHAS)))
    epilog = textwrap.fill(f"Cost with the defaults: {default_cost}; --eval-episodes adds that many episodes at each "
                           "run's end, --validate-seeds N adds at most (ladder + 2) × N runs at the last round's "
                           "budget. The tool prints its plan's cost before it trains; finished runs are read, not "
                           "retrained.", width=100)
    p = argparse.ArgumentParser(prog="cvp-tune-alpha", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog)
    p.add_argument("task", help="a D4RL task, e.g. hopper-medium (its data: the full profile's sources), or "
                   "maze/goal_directed, maze/all_directions (App. F's deep maze)")
    p.add_argument("--algorithm", default="cvp_sac", choices=["cvp_sac", "cvp_td3"],
                   help="the CVP agent (cvp_td3: the maze only); default: %(default)s")
    p.add_argument("--alphas", type=float, nargs="+", default=list(DEFAULT_ALPHAS), metavar="ALPHA",
                   help="the ladder of α to choose from (default: " + " ".join(f"{a:g}" for a in DEFAULT_ALPHAS)
                   + ", Table 4's span and one decade below)")
    p.add_argument("--rounds", type=int, default=3,
                   help="rounds of successive halving (default: %(default)s)")
    p.add_argument("--eta", type=int, default=2,
                   help="each round keeps 1/eta of the stable α and trains eta times longer (default: %(default)s)")
    p.add_argument("--first-steps", type=int, default=5000,
                   help="updates per run in round 1 (x eta each round; default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 2], metavar="N",
                   help="seeds per round (the last repeats; default: 1 2 2)")
    p.add_argument("--data", help="a data source id (e.g. forged/hopper-medium-v0; default: the full profile's)")
    p.add_argument("--data-size", type=int, metavar="N",
                   help=f"transitions of a forged --data source (default: the forge's, {DEFAULT_SIZE})")
    p.add_argument("--eval-episodes", type=int, default=0,
                   help="score each run too (validation; 0: no simulator); default: %(default)s")
    p.add_argument("--width", type=int, help="hidden width of actor and critics (default: the paper's 256; "
                   "on the maze the deep rows' default)")
    p.add_argument("--validate-seeds", type=int, default=0,
                   help="validation: train every α of the ladder, the paper's α and the adaptive α with this many "
                   "seeds at the last round's budget and write the regret table (needs the ground truth: on D4RL "
                   "tasks --eval-episodes > 0); default: %(default)s, no validation")
    p.add_argument("--adaptive-start", type=float,
                   help="validation: the adaptive α's starting value (default: the geometric mean of the ladder's "
                   "ends, so that it knows nothing the tool does not)")
    p.add_argument("--adaptive-lr", type=float, help="validation: the adaptive α's dual step (adaptive_alpha_lr; "
                   "default: the agents' 1e-3)")
    p.add_argument("--executor", choices=["local", "ray", "inline"], default="local",
                   help="where the runs train: local worker processes, a Ray instance or cluster, or this process "
                        "(default: %(default)s)")
    p.add_argument("--address", help="with --executor ray: the Ray cluster's address (default: start a local Ray)")
    p.add_argument("--workers", type=int, default=2,
                   help="local worker processes, runs trained at once (default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("reports/tune_alpha"),
                   help="report root: OUT/<task>/README.md, result.json and the run files in OUT/<task>/runs "
                        "(default: %(default)s)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    overrides = ({"actor_hidden": [args.width] * 3, "critic_hidden": [args.width] * 3} if args.width else {})
    out_dir = args.out / args.task.replace("/", "_")
    command = "cvp-tune-alpha " + " ".join(sys.argv[1:] if argv is None else argv)
    validation = None
    try:
        if args.validate_seeds < 0:
            raise ValueError(f"--validate-seeds must be >= 0, got {args.validate_seeds}")
        if args.task.startswith("maze/"):
            evaluate = maze_evaluator(args.task.split("/", 1)[1], out_dir, algorithm=args.algorithm,
                                      overrides=overrides, executor=args.executor, workers=args.workers,
                                      address=args.address, adaptive_lr=args.adaptive_lr)
        elif args.algorithm != "cvp_sac":
            raise ValueError("on D4RL tasks the tuner trains cvp_sac (the paper's D4RL agent)")
        else:
            if args.validate_seeds and args.eval_episodes <= 0:
                raise ValueError("--validate-seeds needs the ground truth on a D4RL task: pass --eval-episodes N "
                                 "(e.g. 10); the tool's own choice still reads the diagnostics only")
            evaluate = d4rl_evaluator(args.task, out_dir, data=args.data, data_size=args.data_size,
                                      eval_episodes=args.eval_episodes, overrides=overrides,
                                      executor=args.executor, workers=args.workers, address=args.address,
                                      adaptive_lr=args.adaptive_lr)
        cost = plan_cost(len(args.alphas), rounds=args.rounds, eta=args.eta, first_steps=args.first_steps,
                         seeds=args.seeds, validate_seeds=args.validate_seeds)
        print(f"cvp-tune-alpha: {args.task}: the plan trains {cost_text(cost)}; runs already in "
              f"{out_dir / 'runs'} are read, not retrained", file=sys.stderr, flush=True)
        result = successive_halving(args.alphas, evaluate, rounds=args.rounds, eta=args.eta,
                                    first_steps=args.first_steps, seeds=args.seeds)
        if args.validate_seeds:
            start = args.adaptive_start or math.sqrt(min(args.alphas) * max(args.alphas))
            validation = validate(result, evaluate, ladder=args.alphas, seeds=range(args.validate_seeds),
                                  paper_alpha=paper_alpha(args.task, args.algorithm), adaptive_start=start)
    except (ValueError, RuntimeError) as err:
        print(f"cvp-tune-alpha: error: {err}", file=sys.stderr)
        return 2
    out_dir.mkdir(parents=True, exist_ok=True)
    report = markdown(args.task, result, command) + ("\n" + regret_markdown(result, validation) if validation else "")
    (out_dir / "README.md").write_text(report + "\n")
    (out_dir / "result.json").write_text(json.dumps(
        {"task": args.task, "algorithm": args.algorithm, "chosen": result.chosen, "note": result.note,
         "command": command,
         "rounds": [{"steps": r.steps, "seeds": r.seeds, "alphas": r.alphas,
                     "verdicts": {f"{a:g}": [{"seed": t[0], "stable": t[1].stable, "summary": t[1].summary(),
                                             "score": t[2]} for t in r.verdicts[a]]
                                  for a in r.alphas}} for r in result.rounds],
         **({"validation": validation_json(result, validation)} if validation else {})}, indent=1))
    index = write_index(args.out)
    print(f"cvp-tune-alpha: {args.task}: chosen α {result.chosen} ({result.note}); report {out_dir / 'README.md'}"
          + (f"; regret table {index}" if validation else ""))
    return 0 if result.chosen is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
