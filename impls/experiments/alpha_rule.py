"""App. H's α-selection rule applied to a finished Fig. 10 α ladder, at the ladder's own budget.

App. H: "the optimal regularisation strength should be as small as possible while still ensuring
stable training". ``cvp-tune-alpha`` (:mod:`impls.experiments.tune_alpha`) applies that rule at a
small budget (a few thousand updates) and measures its regret against the best fixed α in
hindsight (reports/tune_alpha/README.md). This module asks the same question of the long runs: given
the run files of a Fig. 10 ladder (several α × several seeds, e.g. CVP-SAC on halfcheetah-medium at
100k updates), which α would the rule pick from the diagnostics alone, which α scored best, and
what does the rule's pick cost -- so that the two budgets can be read side by side.

Nothing of the rule is re-implemented here:

* each run's stability verdict is :func:`tune_alpha.record_verdict` (impls/common/stability.py on
  the run's metric stream, a run the trainer stopped as diverged counted unstable);
* the pick is :func:`tune_alpha.successive_halving` run for one round over the finished runs (the
  smallest α stable in every seed; none if no α is);
* the best α in hindsight, the means and the words on where the rule fails are
  :class:`tune_alpha.Validation`'s ``best_alpha`` / ``mean`` and :func:`tune_alpha.rule_failures`;
* the intervals are :func:`stats.mean_ci` and :func:`stats.difference_of_means_ci` (95% percentile
  bootstrap over seeds).

:func:`rule_outcome` computes the numbers (a plain dict, testable); :func:`rule_section` formats
them as the markdown lines of a report section "App. H's rule at this budget".
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from impls.experiments import stats, tune_alpha

#: how many of a run's last evaluations the "late score" averages (a steadier read than the last one alone)
LAST_EVALS = 5


def _alpha_of(record: dict) -> float:
    """The run's fixed α: its sweep setting (a Fig. 10 run's label), else its config's."""
    sweep = record.get("sweep") or {}
    if "alpha" in sweep:
        return float(sweep["alpha"])
    cfg = record.get("config") or {}
    if "alpha" not in cfg:
        raise ValueError(f"run {record.get('run_id')}: no α in its sweep or config")
    return float(cfg["alpha"])


def _budget_of(record: dict) -> int:
    """The updates the run was planned for (a diverged run stopped earlier: its ``updates`` are fewer)."""
    return int((record.get("run") or {}).get("steps") or record.get("updates") or 0)


def _last_evals_mean(record: dict) -> tuple[float | None, int]:
    """The mean of the run's last LAST_EVALS normalised scores and how many it averaged (0: none)."""
    scores = [s for s in (record.get("eval") or {}).get("normalized_score", []) if s is not None]
    tail = scores[-LAST_EVALS:]
    return (float(sum(tail) / len(tail)) if tail else None), len(tail)


def _interval_or_none(scores: list[float]) -> list[float] | None:
    """stats.mean_ci's interval, or None with one seed (a one-seed bootstrap is the point itself)."""
    return list(stats.mean_ci(scores)[1:]) if len(scores) >= 2 else None


def rule_outcome(records: list[dict], *, planned: list[tuple[float, int]] | None = None) -> dict:
    """What App. H's rule makes of a finished α ladder: per α its runs and verdicts, the α the rule
    picks, the best α by mean final score and the pick's regret.

    ``records``: d4rl run files (as in reports/d4rl*/runs/*.json) of one algorithm on one task, a
    fixed α each. ``planned``: the (α, seed) pairs the ladder should have; default: every α seen ×
    every seed seen, so a seed missing from one α is reported as not run. Runs of ``planned``
    without a record are listed in ``missing``; the pick then reads only the runs present
    (``complete`` False).

    Returns {"task", "algorithm", "budgets" (sorted updates planned per run), "planned", "missing"
    [(α, seed)], "complete", "alphas" {α: {"seeds", "scores" (final, per seed), "mean", "mean_ci"
    (None with one seed), "last_evals" [(mean of the last five, how many)], "stable" (seeds stable),
    "stable_all", "reasons" (per seed: the failed checks, stability.Verdict.reasons), "value_fits",
    "over_regularised", "diverged" (per seed), "diverged_step" (the step the trainer stopped it at,
    None if it did not or did not say), "unscored" (seeds without a score)}}, "pick", "pick_note", "best", "regret", "regret_ci" (None when the pick
    is the best or either side has one seed), "picks_best" (None when it cannot say), "failures"
    (tune_alpha.rule_failures' words, None when the pick has no score)}.
    """
    if not records:
        raise ValueError("no run records: nothing for App. H's rule to read")
    tasks = {r.get("task") for r in records}
    algorithms = {r.get("algorithm") for r in records}
    if len(tasks) != 1 or len(algorithms) != 1:
        raise ValueError(f"the records must be one algorithm on one task (one ladder), got tasks {sorted(map(str, tasks))} "
                         f"and algorithms {sorted(map(str, algorithms))}")
    by_alpha: dict[float, list[dict]] = {}
    for r in records:
        by_alpha.setdefault(_alpha_of(r), []).append(r)
    for a, runs in by_alpha.items():
        seeds = [int(r["seed"]) for r in runs]
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"α {a:g}: seed(s) {sorted(s for s in set(seeds) if seeds.count(s) > 1)} appear twice")
        runs.sort(key=lambda r: int(r["seed"]))

    if planned is None:
        seen_seeds = sorted({int(r["seed"]) for r in records})
        planned = [(a, s) for a in sorted(by_alpha) for s in seen_seeds]
    planned = sorted({(float(a), int(s)) for a, s in planned})
    present = {(a, int(r["seed"])) for a, runs in by_alpha.items() for r in runs}
    missing = [p for p in planned if p not in present]

    # every run's verdict: stability.verdict on its diagnostics; a diverged run is unstable (tune_alpha.record_verdict)
    trials = {a: [(int(r["seed"]), tune_alpha.record_verdict(r), r.get("final_score"), None) for r in runs]
              for a, runs in by_alpha.items()}
    budgets = sorted({_budget_of(r) for r in records})

    # App. H's rule, as cvp-tune-alpha applies it: one round of successive halving over the finished runs
    # (their verdicts replayed, nothing trained) -> the smallest α stable in every seed, or none
    result = tune_alpha.successive_halving(sorted(trials), lambda alphas, seeds, steps: trials, rounds=1,
                                           first_steps=max(1, budgets[-1]), seeds=(1,))
    if result.chosen is not None:
        note = "the smallest α stable in every seed"
    else:   # successive_halving's own words, less its round number: with one round there is no higher α to try
        note = f"no α of the ladder is stable in every seed: the ladder is too low; extend it above {max(trials):g}"

    alphas = {}
    for a in sorted(trials):
        rows, runs = trials[a], by_alpha[a]
        scores = [float(t[2]) for t in rows if t[2] is not None]
        alphas[a] = {"seeds": [t[0] for t in rows],
                     "scores": [None if t[2] is None else float(t[2]) for t in rows],
                     "mean": float(sum(scores) / len(scores)) if scores else None,
                     "mean_ci": _interval_or_none(scores),
                     "last_evals": [_last_evals_mean(r) for r in runs],
                     "stable": sum(t[1].stable for t in rows),
                     "stable_all": result.rounds[0].stable(a),
                     "reasons": [t[1].reasons for t in rows],
                     "value_fits": [t[1].value_fit for t in rows],
                     "over_regularised": [t[1].over_regularised for t in rows],
                     "diverged": [bool(r.get("diverged")) for r in runs],
                     "diverged_step": [(r.get("diverged") or {}).get("step") for r in runs],
                     "unscored": [t[0] for t in rows if t[2] is None]}

    # the best α in hindsight and the means: tune_alpha.Validation over the α whose every run has a score
    # (paper_alpha, adaptive_start and the adaptive runs are not read by best_alpha, mean or rule_failures)
    scored = {a: rows for a, rows in trials.items() if all(t[2] is not None for t in rows)}
    out = {"task": tasks.pop(), "algorithm": algorithms.pop(), "budgets": budgets, "planned": planned,
           "missing": missing, "complete": not missing, "alphas": alphas, "pick": result.chosen,
           "pick_note": note, "best": None, "regret": None, "regret_ci": None, "picks_best": None,
           "failures": None}
    if not scored:
        return out
    val = tune_alpha.Validation(steps=budgets[-1], seeds=sorted({s for _, s in present}), paper_alpha=math.nan,
                                adaptive_start=math.nan, fixed=scored, adaptive=[], tuning_updates=0)
    best = val.best_alpha()
    out["best"] = best
    if result.chosen is None or result.chosen not in scored:
        return out
    pick = result.chosen
    out["picks_best"] = pick == best
    out["regret"] = val.mean(best) - val.mean(pick)
    best_scores, pick_scores = alphas[best]["scores"], alphas[pick]["scores"]
    if pick != best and len(best_scores) >= 2 and len(pick_scores) >= 2:
        # the regret's 95% interval as in tune_alpha.regret_rows: the best α's and the pick's seeds resampled apart
        out["regret_ci"] = list(stats.difference_of_means_ci(best_scores, pick_scores)[1:])
    out["failures"] = tune_alpha.rule_failures(result, val)
    return out


# ----------------------------------------------------------------------------- the report section

def _num(x: float | None, fmt: str = ".1f") -> str:
    return "—" if x is None else format(x, fmt)


def _ci(ci) -> str:
    return "" if ci is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]"


def _yes_no(flag: bool | None) -> str:
    return "—" if flag is None else ("yes" if flag else "no")


def _tune_alpha_row(tune_alpha_dir: Path, task: str, algorithm: str) -> dict | None:
    """The cvp-tune-alpha validation of ``task`` from its committed result.json (None if there is none):
    its budget, seeds, ladder, the rule's α and regret, and the best fixed α (tune_alpha.regret_rows' rows)."""
    path = Path(tune_alpha_dir) / task.replace("/", "_") / "result.json"
    if not path.is_file():
        return None
    res = json.loads(path.read_text())
    val = res.get("validation")
    if not val or res.get("algorithm", "cvp_sac") != algorithm:
        return None
    by = {r["method"]: r for r in val["rows"]}
    return {"path": path, "steps": val["steps"], "seeds": val["seeds"], "ladder": sorted(float(a) for a in val["fixed"]),
            "tool": by[tune_alpha.TOOL], "best": by[tune_alpha.BEST]}


def rule_section(records: list[dict], *, tune_alpha_dir: Path | None, planned: list[tuple[float, int]] | None = None,
                 tune_alpha_link: str = "../tune_alpha", heading: str = "##") -> list[str]:
    """The markdown lines of the section "App. H's rule at this budget" for a finished α ladder
    (:func:`rule_outcome`'s numbers): a table per α, the rule's pick, the best α, the pick's regret
    in words, and beside it the cvp-tune-alpha regret of the same task at its own small budget, read
    from ``tune_alpha_dir``/<task>/result.json (linked as ``tune_alpha_link``, relative to the report's
    directory). ``records`` may be empty or partial: the section then says what has not run."""
    title = f"{heading} App. H's rule at this budget"
    if not records:
        n = len(planned or [])
        return [title, "", f"Not run: {n} of {n} runs of the α ladder; nothing for the rule to read yet." if n
                else "Not run: no run of the α ladder is here yet.", ""]
    o = rule_outcome(records, planned=planned)
    budget = " / ".join(f"{b:,}" for b in o["budgets"]) + " updates"
    lines = [title, "",
             (f"App. H: \"the optimal regularisation strength should be as small as possible while still ensuring stable "
              f"training\". The rule as `cvp-tune-alpha` applies it (impls/experiments/tune_alpha.py): each run's "
              f"stability verdict from its diagnostics alone (impls/common/stability.py; a run stopped as diverged is "
              f"unstable), and the pick is the smallest α stable in every seed. Here it reads the {o['algorithm']} "
              f"runs on {o['task']} at {budget} each; the normalised scores (ground truth the rule never reads) "
              f"only judge the pick. Brackets: 95% percentile-bootstrap intervals over seeds ({stats.REPS} "
              f"replications, seed {stats.SEED})."), ""]
    if o["missing"]:
        lines += [f"Not run: {len(o['missing'])} of {len(o['planned'])} runs ("
                  + ", ".join(f"α {a:g} seed {s}" for a, s in o["missing"])
                  + "); what follows reads the runs present, so the pick is provisional.", ""]
    lines += [("| α | seeds | final score per seed | mean final [95% CI] | mean of the last five evaluations per seed "
               "| stable (seeds) | value fit per seed | over-regularised | diverged |"),
              "|---|---|---|---|---|---|---|---|---|"]
    for a in sorted({a for a, _ in o["planned"]} | set(o["alphas"])):
        if a not in o["alphas"]:                      # an α none of whose runs is here
            lines.append(f"| {a:g} | — | not run | — | — | — | — | — | — |")
            continue
        row = o["alphas"][a]
        n = len(row["seeds"])
        per = ", ".join(_num(s) for s in row["scores"])
        if row["mean"] is None:
            mean = "— (no score)"
        elif row["mean_ci"] is None:
            mean = f"{row['mean']:.1f} (one seed: no interval)" if n == 1 else f"{row['mean']:.1f}"
        else:
            mean = f"{row['mean']:.1f} {_ci(row['mean_ci'])}"
        if row["unscored"]:
            mean += f"; no score for seed(s) {row['unscored']}"
        late = ", ".join(_num(m) + ("" if k == LAST_EVALS else f" ({k} evals)") for m, k in row["last_evals"])
        fits = ", ".join(_num(f, ".2f") for f in row["value_fits"])
        over = ", ".join(_yes_no(f) for f in row["over_regularised"])
        div = ", ".join(("yes, at step " + (f"{step:,}" if step is not None else "?")) if d else "no"
                        for d, step in zip(row["diverged"], row["diverged_step"]))
        lines.append(f"| {a:g} | {', '.join(map(str, row['seeds']))} | {per} | {mean} | {late} "
                     f"| {row['stable']} of {n} | {fits} | {over} | {div} |")
    lines.append("")
    unstable = [(a, seed, why) for a, row in o["alphas"].items() for seed, why in zip(row["seeds"], row["reasons"]) if why]
    if unstable:
        lines += ["Why the unstable runs are unstable (the checks they fail):", ""]
        lines += [f"- α {a:g}, seed {seed}: " + "; ".join(why) for a, seed, why in unstable]
        lines.append("")
    lines.append("Value fit: (last mean Q at the data's actions − μ_Q) / (data's mean return-to-go − μ_Q); the "
                 "over-regularised flag fires on a stable run whose fit is below 0.5 (— on an unstable run).")
    lines.append("")

    pick, best = o["pick"], o["best"]
    lines.append(f"- **The rule's pick**: α = {pick:g} ({o['pick_note']})." if pick is not None
                 else f"- **The rule's pick**: none ({o['pick_note']}).")
    if best is not None:
        lines.append(f"- **The best α by mean final score**: α = {best:g} (mean {o['alphas'][best]['mean']:.1f}).")
    else:
        lines.append("- **The best α by mean final score**: none (no α has a score in every seed).")
    if o["regret"] is not None:
        if o["picks_best"]:
            lines.append("- **Regret of the pick**: 0 (the pick is the best α).")
        else:
            if o["regret_ci"] is not None:
                ci = f" {_ci(o['regret_ci'])}"
            else:
                ci = " (one seed on a side: no interval)"
            lines.append(f"- **Regret of the pick**: {o['alphas'][best]['mean']:.1f} − {o['alphas'][pick]['mean']:.1f} "
                         f"= {o['regret']:.1f}{ci}.")
    lines.append("")

    at = f"At {budget}"
    if pick is None:
        words = f"{at} the rule picks no α: no α of the ladder is stable in every seed."
    elif o["picks_best"] is None:
        words = f"{at} the rule picks α = {pick:g}, but it cannot be judged: the pick or every α lacks a score."
    elif o["picks_best"]:
        words = f"{at} the rule picks the best α of the ladder (α = {pick:g})."
    else:
        words = (f"{at} the rule does not pick the best α: it picks α = {pick:g}, and α = {best:g} scores "
                 f"{o['regret']:.1f} more on average")
        ci = o["regret_ci"]
        if ci is not None and ci[0] <= 0.0 <= ci[1]:
            words += " (the interval includes 0: with these seeds the gap is not resolved)"
        words += "."
    if not o["complete"]:
        words += " Provisional: not every planned run is here."
    lines += [words, ""]
    if o["failures"] is not None:
        lines += ["Where the rule fails (tune_alpha.rule_failures, on these runs): " + o["failures"], ""]

    # the same rule at cvp-tune-alpha's budget, from its committed result.json, never retyped
    link = f"{tune_alpha_link}/README.md"
    lines.append(f"The regret table at cvp-tune-alpha's own (small) budget is in [{link}]({link}).")
    tuned = _tune_alpha_row(tune_alpha_dir, o["task"], o["algorithm"]) if tune_alpha_dir is not None else None
    if tuned is None:
        where = "" if tune_alpha_dir is None else f" under {tune_alpha_dir}"
        lines += [(f"No cvp-tune-alpha validation of {o['task']} ({o['algorithm']}) is recorded{where}, so the "
                   "two budgets cannot stand side by side here."), ""]
        return lines
    task_dir = o["task"].replace("/", "_")
    src = f"{tune_alpha_link}/{task_dir}/result.json"
    tool, tbest = tuned["tool"], tuned["best"]
    tool_regret = "—" if tool["regret"] is None else f"{tool['regret']:.1f} {_ci(tool.get('regret_ci'))}".rstrip()
    here_regret = "—" if o["regret"] is None else f"{o['regret']:.1f} {_ci(o['regret_ci'])}".rstrip()
    here_best = "—" if best is None else f"{best:g} ({o['alphas'][best]['mean']:.1f})"
    n_seeds = len({s for _, s in o["planned"]})
    lines += ["", "The two budgets side by side:", "",
              "| budget | seeds | ladder | the rule's α | best fixed α (mean) | regret of the rule's α [95% CI] | source |",
              "|---|---|---|---|---|---|---|",
              (f"| {tuned['steps']:,} updates (cvp-tune-alpha validation) | {len(tuned['seeds'])} "
               f"| {', '.join(f'{a:g}' for a in tuned['ladder'])} | {tool['alpha']} | {tbest['alpha']} "
               f"({tbest['mean']:.1f}) | {tool_regret} | [{src}]({src}) |"),
              (f"| {budget} (this report) | {n_seeds} | {', '.join(f'{a:g}' for a in o['alphas'])} "
               f"| {'none' if pick is None else f'{pick:g}'} | {here_best} | {here_regret} | the run files above |"),
              ""]
    if tuned["ladder"] != list(o["alphas"]):
        lines += ["The ladders differ, so each row's best fixed α is the best of its own ladder.", ""]
    return lines
