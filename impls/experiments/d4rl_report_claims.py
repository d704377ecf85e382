"""The D4RL claims' rules: each claim of a profile decided from the run files.

A claim names its rule (``collapse``, ``at_least``, ``alpha_diagnostics``, ``compare_settings``),
its tasks, algorithms or group and its thresholds; each rule here is registered with the claims
engine (:mod:`impls.experiments.claims`) when this module is imported, and :func:`evaluate_claim`
decides one claim's row. Also the words the report states the rules in (:data:`RULES_TEXT`,
:data:`BOUND_TEXT`).
"""

from __future__ import annotations

import math

import numpy as np

from impls.experiments import claims, stats
from impls.experiments.d4rl_report_runs import (
    DEFAULT_LABEL,
    PAPER_UPDATES,
    alpha_groups,
    by_value,
    describe_runs,
    final_scores,
    fmt,
    fmt_ms,
    fmt_updates,
    group_runs,
    in_table1,
    last_logged,
    mean_std,
    planned_updates,
    q_ratio_max,
    score_matrix,
    table1_runs,
)

# Three verdicts: "yes" (reproduced), "no" (not reproduced) and "not decided: <why>". A *score*
# comparison (a mean final score against a threshold, or two algorithms' means) is decided only at
# DECIDE_FRACTION of the paper's updates (PAPER_UPDATES) or more, and only when the seeds' 95%
# bootstrap interval of the mean (of the difference, for two algorithms) leaves the threshold on one
# side. A *mechanism* outcome -- a run diverged, its Q left or stayed within what the data supports --
# is decided at any budget (it is what happened in the run) and the row says it was decided early.

# `collapse` thresholds when a claim does not set its own: well below any offline method of Table 1 on
# hopper-m / -m-r (lowest non-SAC: 16.6) and well above SAC's collapsed 0.8 and 7.4.
NAIVE_BELOW = 10.0
OURS_ABOVE = 20.0
#: ours: a score claim run at less than this share of the paper's updates is not decided
DECIDE_FRACTION = 0.10
NOT_DECIDED = claims.NOT_DECIDED


def budget_reason(rs: list[dict]) -> str | None:
    """Why runs ``rs`` are too short for a score claim (under DECIDE_FRACTION of the paper's updates), or None."""
    if not rs:
        return "no runs"
    updates = min(planned_updates(r) for r in rs)
    if updates < DECIDE_FRACTION * PAPER_UPDATES:
        return (f"{fmt_updates(updates)} of the paper's {fmt_updates(PAPER_UPDATES)} updates "
                f"({updates / PAPER_UPDATES:.1%} < {DECIDE_FRACTION:.0%})")
    return None


def score_outcome(rs: list[dict], threshold: float, below: bool) -> tuple[str, str]:
    """(state, why) of "the mean score is below (``below``) / at least ``threshold``": state "yes",
    "no" or NOT_DECIDED (too few updates, fewer than 2 scored seeds, or an interval across it)."""
    why = budget_reason(rs)
    if why:
        return NOT_DECIDED, why
    scores = final_scores(rs)
    interval = stats.mean_interval(scores)
    if interval is None:
        return NOT_DECIDED, f"{len(scores)} scored seed{'s' if len(scores) != 1 else ''}: no interval"
    lo, hi = interval
    if lo < threshold < hi or (below and hi == threshold) or (not below and lo == threshold):
        return NOT_DECIDED, f"the seeds' 95% interval [{fmt(lo)}, {fmt(hi)}] contains {threshold:g}"
    holds = hi < threshold if below else lo >= threshold
    return ("yes" if holds else "no"), f"95% interval [{fmt(lo)}, {fmt(hi)}]"


def comparison_outcome(ours: list[dict], other: list[dict]) -> tuple[str, str]:
    """(state, why) of "mean(ours) >= mean(other)" with the interval of the difference."""
    why = budget_reason(ours + other)
    if why:
        return NOT_DECIDED, why
    interval = stats.difference_interval(final_scores(ours), final_scores(other))
    if interval is None:
        return NOT_DECIDED, "fewer than 2 scored seeds on a side: no interval"
    lo, hi = interval
    if lo < 0 < hi:
        return NOT_DECIDED, f"the difference's 95% interval [{fmt(lo)}, {fmt(hi)}] contains 0"
    return ("yes" if lo >= 0 else "no"), f"difference's 95% interval [{fmt(lo)}, {fmt(hi)}]"


def combine(states: list[tuple[str, str]]) -> str:
    """A claim's verdict from its parts' (state, why): "no" if a decided part fails, else
    not decided (with the reasons) if any part is, else "yes"."""
    if any(state == "no" for state, _ in states):
        return "no"
    undecided = [why for state, why in states if state == NOT_DECIDED]
    if undecided:
        return f"{NOT_DECIDED}: " + "; ".join(dict.fromkeys(undecided))
    return "yes"


def _planned_for(plan: list[dict], match) -> list[dict]:
    return [p for p in plan if match(p)]


def _missing_row(claim, n_have, n_planned) -> dict:
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": "—", "runs": "—",
            "reproduced": f"not run ({n_have} of {n_planned} runs)", "details": []}


def claim_coverage(claim, plan, runs, match):
    planned = _planned_for(plan, match)
    have = [p for p in planned if p["run_id"] in runs]
    return planned, have


def _table1_missing(claim, plan, runs, algorithms) -> dict | None:
    """The claim's "not run" row while any planned Table 1 run (default label) of ``algorithms`` on
    its tasks has no run file, else None."""
    planned, have = claim_coverage(claim, plan, runs, lambda p: p["algorithm"] in algorithms
                                    and p["task"] in claim["tasks"] and in_table1(p.get("groups", []))
                                    and p.get("label", DEFAULT_LABEL) == DEFAULT_LABEL)
    if len(have) < len(planned) or not planned:
        return _missing_row(claim, len(have), len(planned))
    return None


def claim_collapse(claim, runs, plan) -> dict:
    tasks, naive, ours = claim["tasks"], claim["naive"], claim["ours"]
    naive_below = float(claim.get("naive_below", NAIVE_BELOW))
    ours_above = float(claim.get("ours_above", OURS_ABOVE))
    missing = _table1_missing(claim, plan, runs, (naive, ours))
    if missing:
        return missing
    parts, states, used = [], [], []
    for task in tasks:
        rn, ro = table1_runs(runs, naive, task), table1_runs(runs, ours, task)
        used += rn + ro
        naive_mean, ours_mean = mean_std(final_scores(rn))[0], mean_std(final_scores(ro))[0]
        naive_all_diverged = bool(rn) and all(r.get("diverged") for r in rn)
        ours_diverged = sum(1 for r in ro if r.get("diverged"))
        if not rn or not ro:
            states.append(("no", "no runs"))
            parts.append(f"{task}: no runs of {' or '.join(a for a, r in ((naive, rn), (ours, ro)) if not r)}")
            continue
        # naive collapses: every seed diverged (a mechanism: decided at any budget), or its mean score < naive_below
        if naive_all_diverged:
            states.append(("yes", f"{task}: every {naive} seed diverged (a mechanism outcome: decided early)"))
        else:
            state, why = score_outcome(rn, naive_below, below=True)
            states.append((state, f"{task}: {naive} < {naive_below:g}: {why}"))
        # ours holds: no seed diverged (mechanism) and its mean score >= ours_above
        if ours_diverged:
            states.append(("no", f"{task}: {ours_diverged} {ours} seed(s) diverged"))
        else:
            state, why = score_outcome(ro, ours_above, below=False)
            states.append((state, f"{task}: {ours} >= {ours_above:g}: {why}"))
        ratios_n = [q_ratio_max(r) for r in rn]
        ratios_o = [q_ratio_max(r) for r in ro]
        parts.append(
            f"{task}: {naive} {fmt(naive_mean)} ({sum(1 for r in rn if r.get('diverged'))}/{len(rn)} diverged, "
            f"max Q/supportable {', '.join(fmt(x, 2) for x in ratios_n)}), "
            f"{ours} {fmt(ours_mean)} ({ours_diverged}/{len(ro)} diverged, "
            f"max Q/supportable {', '.join(fmt(x, 2) for x in ratios_o)})")
    parts.append(f"thresholds: {naive} < {naive_below:g}, {ours} >= {ours_above:g}")
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": "; ".join(parts),
            "runs": describe_runs(used), "reproduced": combine(states), "details": []}


def claim_at_least(claim, runs, plan, reps) -> dict:
    tasks, ours, baseline = claim["tasks"], claim["ours"], claim["baseline"]
    missing = _table1_missing(claim, plan, runs, (ours, baseline))
    if missing:
        return missing
    over = claim.get("over", "every_task")
    if over not in ("every_task", "average"):
        raise ValueError(f"claim {claim['id']!r}: 'over' must be every_task or average, got {over!r}")
    parts, states, used, means = [], [], [], []
    for task in tasks:
        ro, rb = table1_runs(runs, ours, task), table1_runs(runs, baseline, task)
        used += ro + rb
        mo, mb = mean_std(final_scores(ro))[0], mean_std(final_scores(rb))[0]
        means.append((mo, mb))
        state, why = comparison_outcome(ro, rb)
        states.append((state, f"{task}: {why}"))
        parts.append(f"{task}: {ours} {fmt_ms(final_scores(ro))} vs {baseline} {fmt_ms(final_scores(rb))}")
    if over == "average":           # Table 1's average row: the mean over tasks of the per-task means
        avg_o, avg_b = (float(np.mean([m[i] for m in means])) for i in (0, 1))
        holds = not (math.isnan(avg_o) or math.isnan(avg_b)) and avg_o >= avg_b
        why = budget_reason(used)    # the average's interval: the probability of improvement below
        states = [(NOT_DECIDED, why) if why else ("yes" if holds else "no", "average")]
        parts.append(f"average over the {len(tasks)} tasks: {ours} {fmt(avg_o)} vs {baseline} {fmt(avg_b)} "
                     f"(higher on {sum(1 for mo, mb in means if mo >= mb)} of {len(tasks)} tasks)")
    x, y = score_matrix(runs, ours, tasks), score_matrix(runs, baseline, tasks)
    if x is None or y is None:
        parts.append("probability of improvement: no complete seeds × tasks matrix")
    else:
        try:
            p, lo, hi = stats.probability_of_improvement(x, y, reps=reps)
            parts.append(f"P({ours} > {baseline}) = {p:.2f} [{lo:.2f}, {hi:.2f}]")
        except ImportError as error:
            parts.append(f"probability of improvement: rliable not installed ({error})")
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": "; ".join(parts),
            "runs": describe_runs(used), "reproduced": combine(states), "details": []}


def _exceeds_support(run) -> bool | None:
    q, sup = last_logged(run, "q1_max"), run.get("supportable_q")
    return None if q is None or sup is None else q > float(sup)


def alpha_diagnostics_parts(rs: list[dict]) -> dict:
    """The three Fig. 10 checks (App. H) on a sweep over alpha, each with its numbers."""
    by_alpha = alpha_groups(rs)
    alphas = sorted(by_alpha)
    if len(alphas) != 3:
        raise ValueError(f"alpha_diagnostics: the group must sweep exactly 3 alpha values, found {alphas}")
    low, mid, high = (by_alpha[a] for a in alphas)
    score = {a: mean_std(final_scores(by_alpha[a]))[0] for a in alphas}
    early = f"a mechanism outcome, decided at {fmt_updates(min(planned_updates(r) for r in rs))} updates"
    # Lowest alpha "diverges" (mechanism): every seed stopped diverged or ended with Q above what the
    # data supports; if not, a longer run still could, so a short one does not decide it.
    if all(bool(r.get("diverged")) or bool(_exceeds_support(r)) for r in low):
        low_state = ("yes", early)
    else:
        why = budget_reason(low)
        low_state = (NOT_DECIDED, f"not diverged within {why}") if why else ("no", "not diverged")
    # Highest alpha "stable" (mechanism: no seed diverged, every last q1_max within support) and it
    # scores less than the middle (a score comparison).
    high_stable = all(not r.get("diverged") and _exceeds_support(r) is False for r in high)
    stable_state = ("yes", early) if high_stable else ("no", early)
    order_state = comparison_outcome(mid, high)            # mean(mid) >= mean(high)
    strictly = order_state if order_state[0] != "yes" or score[alphas[1]] > score[alphas[2]] else ("no", "equal means")
    # Middle alpha "in between": no seed diverged (mechanism), scores at least the highest alpha's.
    mid_state = ("no", "a seed diverged") if any(r.get("diverged") for r in mid) else order_state

    def runs_text(group):
        return "; ".join(f"seed {r['seed']}: {'diverged at ' + str(r['diverged'].get('step')) if r.get('diverged') else 'not diverged'}, "
                         f"last q1_max {fmt(last_logged(r, 'q1_max'))} vs supportable {fmt(r.get('supportable_q'))}, "
                         + (f"last mean Q1 {fmt(last_logged(r, 'q1_mean'))} vs the data's mean return-to-go "
                            f"{fmt(r['data_mean_return_to_go'])}, " if r.get("data_mean_return_to_go") is not None else "")
                         + (f"last max Q at pseudo actions {fmt(last_logged(r, 'q_pseudo_max'))}, "
                            if last_logged(r, "q_pseudo_max") is not None else "")
                         + f"score {fmt(r.get('final_score'))}" for r in group)
    def state_of(*states):
        verdict = combine(list(states))
        return verdict, "; ".join(why for _, why in states)

    return {
        "alphas": alphas, "scores": score,
        "checks": [
            (f"alpha={alphas[0]:g} diverges", *state_of(low_state), runs_text(low)),
            (f"alpha={alphas[2]:g} stable and scores lower than alpha={alphas[1]:g}",
             *state_of(stable_state, strictly),
             f"{runs_text(high)}; mean score {fmt(score[alphas[2]])} vs {fmt(score[alphas[1]])}"),
            (f"alpha={alphas[1]:g} in between (not diverged, score >= alpha={alphas[2]:g}'s)", *state_of(mid_state),
             f"{runs_text(mid)}; mean score {fmt(score[alphas[1]])} vs {fmt(score[alphas[2]])}"),
        ]}


def claim_alpha_diagnostics(claim, runs, plan) -> dict:
    task, group = claim["task"], claim["group"]
    planned, have = claim_coverage(claim, plan, runs, lambda p: group in p.get("groups", []) and p["task"] == task)
    if len(have) < len(planned) or not planned:
        return _missing_row(claim, len(have), len(planned))
    rs = group_runs(runs, group, task)
    parts = alpha_diagnostics_parts(rs)
    # each check's state is a verdict ("yes", "no" or "not decided: why"); the claim's combines them
    verdict = combine([(NOT_DECIDED, f"{name}: {state.split(': ', 1)[1]}") if state.startswith(NOT_DECIDED)
                       else (state, name) for name, state, _why, _numbers in parts["checks"]])
    we_get = "; ".join(f"{name}: {state.split(':')[0]} ({why}; {numbers})"
                       for name, state, why, numbers in parts["checks"])
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": we_get, "runs": describe_runs(rs),
            "reproduced": verdict, "details": []}


def compare_settings_table(rs: list[dict], key: str) -> list[dict]:
    rows = []
    for value, group in sorted(by_value(rs, key).items(), key=lambda kv: str(kv[0])):
        m, s = mean_std(final_scores(group))
        coefs = [c for c in (last_logged(r, "entropy_coef") for r in group) if c is not None]
        rows.append({"value": value, "mean": m, "std": s, "seeds": len(group),
                     "entropy_coef": float(np.mean(coefs)) if coefs else None,
                     "diverged": sum(1 for r in group if r.get("diverged"))})
    return rows


def claim_compare_settings(claim, runs, plan) -> dict:
    task, group, key = claim["task"], claim["group"], claim["key"]
    planned, have = claim_coverage(claim, plan, runs, lambda p: group in p.get("groups", []) and p["task"] == task)
    if len(have) < len(planned) or not planned:
        return _missing_row(claim, len(have), len(planned))
    rs = group_runs(runs, group, task)
    rows = compare_settings_table(rs, key)
    scored = [r for r in rows if not math.isnan(r["mean"])]
    if len(scored) >= 2:
        best, second = sorted(scored, key=lambda r: r["mean"], reverse=True)[:2]
        verdict = f"measured: {key}={best['value']} scored higher by {best['mean'] - second['mean']:.1f}"
    else:
        verdict = "measured: fewer than two scored settings"
    we_get = "; ".join(f"{key}={r['value']}: {fmt(r['mean'])}±{fmt(r['std'])}" for r in rows)
    details = [f"| {key} | final score (mean ± std) | seeds | last entropy_coef (mean over seeds) | diverged |",
               "|---|---|---|---|---|"]
    details += [f"| {r['value']} | {fmt(r['mean'])} ± {fmt(r['std'])} | {r['seeds']} | "
                f"{fmt(r['entropy_coef'], 4)} | {r['diverged']} |" for r in rows]
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": we_get, "runs": describe_runs(rs),
            "reproduced": verdict, "details": details}


# The D4RL rules of the claims engine (impls.experiments.claims): each decides one claim of a profile.

def _as_rows(decide):
    def rule_function(claim, evidence):
        out = decide(claim, evidence)
        return [{"claim": claim["id"], **out}]
    return rule_function


claims.rule("collapse")(_as_rows(lambda c, ev: claim_collapse(c, ev.runs, ev.plan)))
claims.rule("at_least")(_as_rows(lambda c, ev: claim_at_least(c, ev.runs, ev.plan, ev.reps or stats.REPS)))
claims.rule("alpha_diagnostics")(_as_rows(lambda c, ev: claim_alpha_diagnostics(c, ev.runs, ev.plan)))
claims.rule("compare_settings")(_as_rows(lambda c, ev: claim_compare_settings(c, ev.runs, ev.plan)))


def evaluate_claim(claim: dict, runs: dict, plan: list[dict], reps: int = stats.REPS) -> dict:
    """One profile claim's row, decided by the claims engine (its rule, by name)."""
    return claims.evaluate(claim, claims.Evidence(runs=runs, plan=plan, reps=reps))[0]


# ----------------------------------------------------------------------------- the rules in words

#: what the report says about the supportable-Q bound and the diagnostics beside it
BOUND_TEXT = ("Overestimation diagnostics: *supportable Q* is the largest discounted return of any trajectory "
              "suffix in the data. It is not an upper bound on a good policy's value -- a policy that stitches "
              "pieces of trajectories can be worth more -- and the trainer's q1_max is the largest Q over the data "
              "pairs of one batch of 256, so 'Q above supportable' is a symptom, not a proof, of overestimation. "
              "Beside it: mean Q1 at the data's actions against the data's mean discounted return-to-go (what the "
              "behaviour policy's values average to; the learned policy's may be higher, but not by orders of "
              "magnitude), and the largest Q at the actor's sampled actions and at Alg. 2's pseudo actions (the "
              "2|B|n out-of-data pairs of each update), where a critic's extrapolation shows first. Runs made before "
              "these were logged show the first two only.")

#: how the report states the rules above (the claims section's preamble)
RULES_TEXT = [
    "Decision rules (scores: mean final normalised score over seeds; Table 1 runs are the default-label runs of the `table1` group and of any `table1_<name>` group):",
    "",
    (f"- `collapse`: on every task, the naive algorithm's mean < `naive_below` (default {NAIVE_BELOW:g}) or all its "
     f"seeds diverged, and ours' mean >= `ours_above` (default {OURS_ABOVE:g}) with no seed diverged. Also shown: each run's max over "
     "training of q1_max / supportable_q (the highest discounted return of any trajectory suffix in the data; > 1 "
     "means Q above anything the data supports)."),
    "- " + BOUND_TEXT,
    ("- `at_least`: on every task (`over: every_task`, the default), or on the average over the tasks as "
     "Table 1's average row (`over: average`), ours' mean >= the baseline's; also the probability of improvement "
     "(rliable, 95% stratified-bootstrap CI) over the tasks."),
    ("- `alpha_diagnostics` (Fig. 10, App. H), on a sweep over 3 alpha values: the lowest *diverges* (every seed "
     "diverged, or its last q1_max > supportable_q); the highest is *stable* (no seed diverged, last q1_max <= "
     "supportable_q) and its mean score < the middle's; the middle is *in between* (no seed diverged, mean score "
     ">= the highest's). Reproduced iff all three hold."),
    (f"- Three verdicts: **yes**, **no**, **not decided** (with why). A score comparison (a mean against a "
     f"threshold, or two means) is decided only with runs of at least {DECIDE_FRACTION:.0%} of the paper's "
     f"{fmt_updates(PAPER_UPDATES)} updates (Table 3) and when the seeds' 95% bootstrap interval of the mean (of the "
     "difference of means, for two algorithms) lies on one side of the threshold; one seed gives no interval. A "
     "mechanism outcome (a run diverged; its Q ended within or above what the data supports) is what happened in "
     "the run, so it is decided at any budget and the row says so; a run that has not diverged yet decides "
     "*diverges* only at the budget above. A claim is *no* when a decided part fails, else *not decided* when a "
     "part is."),
    ("- `compare_settings`: measured, not decided — the paper contradicts itself (Table 3 says SGD for the entropy "
     "coefficient, App. G says Adam); the column says which value scored higher and by how much."),
    "- A claim with planned runs missing says `not run (N of M runs)`.",
]
