"""The D4RL reproduction's report (Section 6.2-6.3, Apps. G-I), generated from run files only.

``write(out_dir, profile, plan, full_plan)`` reads ``<out_dir>/runs/*.json`` (the run-file
contract of the D4RL planner) and ``impls/paper/*.csv`` (the paper's numbers, linked from ``reports/paper/``) and writes
``<out_dir>/<profile>.md`` with its figures ``<profile>_*.png`` next to it, and the directory's index
``README.md`` (the profile reports present). Nothing in the report is typed by hand.

README sections: header (profile, commits, runs done / planned and why the rest are not, compute),
claims (rules collapse / at_least / alpha_diagnostics / compare_settings, stated in the text),
Table 1 (paper | ours, bolded by the paper's rule), Tables 5-6 (App. I), rliable aggregate
statistics (``stats.py``), figures (learning curves, Fig. 3, Fig. 10, interval plot), the full
profile's projected wall time from the calibration runs, and one row per run file.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from impls import resources
from impls.common.provenance import machine_line, versions_line
from impls.experiments import claims, plotting, stats

REPO = Path(__file__).resolve().parents[2]
PAPER_DIR = resources.paper_dir()   # impls/paper/ (shipped in the wheel; reports/paper/ links to it)
GPU_BENCH = REPO / "reports" / "bench" / "gpu.json"
TUNE_ALPHA_DIR = REPO / "reports" / "tune_alpha"    # cvp-tune-alpha's committed validations (App. H's rule at 4k)

# Table 1's rows in the paper's order, with the paper's abbreviations.
TABLE1_TASKS = [f"{env}-{kind}" for kind in ("random", "medium", "medium-replay", "medium-expert", "expert")
                for env in ("halfcheetah", "hopper", "walker2d")]
_ABBREVIATIONS = {"random": "r", "medium": "m", "medium-replay": "m-r", "medium-expert": "m-e", "expert": "e"}
# Algorithm -> Table 1 column, in the paper's column order.
TABLE1_COLUMNS = {"bc": "BC", "sac": "SAC", "cql": "CQL", "td3_bc": "TD3+BC", "iql": "IQL",
                  "cvp_sac": "CVP-SAC (ours)"}
OURS = "cvp_sac"
TABLE1_GROUP = "table1"  # a group named table1, or table1_<anything>, makes Table 1 cells


def in_table1(groups) -> bool:
    return any(g == TABLE1_GROUP or g.startswith(TABLE1_GROUP + "_") for g in groups)
DEFAULT_LABEL = "default"
CALIBRATION_GROUP = "calibration"
# `collapse` thresholds when a claim does not set its own: well below any offline method of Table 1 on
# hopper-m / -m-r (lowest non-SAC: 16.6) and well above SAC's collapsed 0.8 and 7.4.
NAIVE_BELOW = 10.0
OURS_ABOVE = 20.0


def paper_task_name(task: str) -> str:
    """'hopper-medium-replay' -> 'hopper-m-r' (Table 1's row names)."""
    env, _, kind = task.partition("-")
    if kind not in _ABBREVIATIONS:
        raise ValueError(f"task {task!r}: not one of Table 1's dataset kinds {sorted(_ABBREVIATIONS)}")
    return f"{env}-{_ABBREVIATIONS[kind]}"


# ----------------------------------------------------------------------------- inputs

def load_runs(runs_dir: Path) -> dict[str, dict]:
    runs = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        record = json.loads(path.read_text())
        if "run_id" not in record:
            raise ValueError(f"{path}: not a run file (no run_id)")
        runs[record["run_id"]] = record
    return runs


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def parse_mean_std(cell: str) -> tuple[float, float | None]:
    """'72.2±20.0' -> (72.2, 20.0); '49.6' -> (49.6, None)."""
    mean, _, std = cell.strip().partition("±")
    return float(mean), (float(std) if std else None)


def paper_table1(paper_dir: Path = PAPER_DIR) -> dict[str, dict[str, tuple[float, float | None]]]:
    """{paper task name or 'Average': {algorithm: (mean, std)}} from table1_d4rl.csv."""
    rows = _read_csv(Path(paper_dir) / "table1_d4rl.csv")
    return {row["Task"]: {alg: parse_mean_std(row[col]) for alg, col in TABLE1_COLUMNS.items()} for row in rows}


# ----------------------------------------------------------------------------- run selection

def _setting(run: dict, key: str):
    """A run's value of a setting: swept first (it is what the plan varied), then its algorithm
    config, then its run config (steps, eval_every, ...)."""
    if key in run.get("sweep", {}):
        return run["sweep"][key]
    value = run.get("config", {}).get(key)
    return value if value is not None else run.get("run", {}).get(key)


def table1_runs(runs: dict, algorithm: str, task: str) -> list[dict]:
    """The default-label runs of (algorithm, task) in the table1 group, sorted by seed."""
    return sorted((r for r in runs.values() if r["algorithm"] == algorithm and r["task"] == task
                   and r.get("label") == DEFAULT_LABEL and in_table1(r.get("groups", []))),
                  key=lambda r: r["seed"])


def group_runs(runs: dict, group: str, task: str | None = None) -> list[dict]:
    return sorted((r for r in runs.values() if group in r.get("groups", []) and (task is None or r["task"] == task)),
                  key=lambda r: (r["algorithm"], r.get("label", ""), r["seed"]))


def _scores(rs: list[dict]) -> list[float]:
    return [float(r["final_score"]) for r in rs if r.get("final_score") is not None]


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1, as the paper's Table 1); std 0 for one value."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan, math.nan
    return float(values.mean()), (float(values.std(ddof=1)) if values.size > 1 else 0.0)


def _cell(text) -> str:
    """Free text (a divergence reason, the paper's words) made safe inside a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _fmt(x, digits=1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{digits}f}"


def _fmt_ms(values) -> str:
    if len(values) == 0:
        return "—"
    m, s = mean_std(values)
    return f"{m:.1f}±{s:.1f}"


def _fmt_updates(n) -> str:
    n = int(n)
    if n >= 1_000_000 and n % 1_000_000 == 0:
        return f"{n // 1_000_000}M"
    if n >= 1000 and n % 1000 == 0:
        return f"{n // 1000}k"
    return str(n)


def _planned_updates(r: dict) -> int:
    return int(r.get("run", {}).get("steps", r["updates"]))


def _widths(r: dict) -> str:
    """The critic's hidden layers, e.g. '3×256' (IQL/BC: their one ``hidden``)."""
    cfg = r.get("config", {})
    hidden = cfg.get("critic_hidden", cfg.get("hidden"))
    if not hidden:
        return ""
    hidden = list(hidden)
    return f"{len(hidden)}×{hidden[0]}" if len(set(hidden)) == 1 else "-".join(str(h) for h in hidden)


def describe_runs(rs: list[dict]) -> str:
    """The runs' budget: '2 seeds × 15k updates (1.5% of the paper's 1M), 3×128 networks, forged'
    (+ how many diverged or have no score)."""
    if not rs:
        return "—"
    planned = sorted({_planned_updates(r) for r in rs})
    sources = sorted({str(r.get("dataset", {}).get("source", "?")) for r in rs})
    widths = sorted({_widths(r) for r in rs} - {""})
    seeds = len({r["seed"] for r in rs})
    share = "/".join(f"{p / PAPER_UPDATES:.1%}".replace(".0%", "%") for p in planned)
    text = (f"{seeds} seed{'s' if seeds != 1 else ''} × {'/'.join(_fmt_updates(p) for p in planned)} updates "
            f"({share} of the paper's {_fmt_updates(PAPER_UPDATES)}), "
            + (f"{'/'.join(widths)} networks, " if widths else "") + '/'.join(sources))
    n_div = sum(1 for r in rs if r.get("diverged"))
    n_none = sum(1 for r in rs if r.get("final_score") is None)
    if n_div:
        text += f"; {n_div} diverged"
    if n_none:
        text += f"; {n_none} without a score"
    return text


def _q_ratio_max(run: dict) -> float | None:
    """max over training of q1_max / supportable_q (> 1: Q above any return the data supports)."""
    q = [v for v in run.get("diagnostics", {}).get("q1_max", []) if v is not None]
    sup = run.get("supportable_q")
    if not q or not sup:
        return None
    return float(np.max(q)) / float(sup)


def _last(run: dict, key: str):
    values = [v for v in run.get("diagnostics", {}).get(key, []) if v is not None]
    return float(values[-1]) if values else None


# ----------------------------------------------------------------------------- claims
# Three verdicts: "yes" (reproduced), "no" (not reproduced) and "not decided: <why>". A *score*
# comparison (a mean final score against a threshold, or two algorithms' means) is decided only at
# DECIDE_FRACTION of the paper's updates or more, and only when the seeds' 95% bootstrap interval
# of the mean (of the difference, for two algorithms) leaves the threshold on one side. A
# *mechanism* outcome -- a run diverged, its Q left or stayed within what the data supports -- is
# decided at any budget (it is what happened in the run) and the row says it was decided early.

#: Table 3: the paper's deep runs train for 1M updates
PAPER_UPDATES = 1_000_000
#: ours: a score claim run at less than this share of the paper's updates is not decided
DECIDE_FRACTION = 0.10
NOT_DECIDED = claims.NOT_DECIDED


def budget_reason(rs: list[dict]) -> str | None:
    """Why runs ``rs`` are too short for a score claim (under DECIDE_FRACTION of the paper's updates), or None."""
    if not rs:
        return "no runs"
    updates = min(_planned_updates(r) for r in rs)
    if updates < DECIDE_FRACTION * PAPER_UPDATES:
        return (f"{_fmt_updates(updates)} of the paper's {_fmt_updates(PAPER_UPDATES)} updates "
                f"({updates / PAPER_UPDATES:.1%} < {DECIDE_FRACTION:.0%})")
    return None


def score_outcome(rs: list[dict], threshold: float, below: bool) -> tuple[str, str]:
    """(state, why) of "the mean score is below (``below``) / at least ``threshold``": state "yes",
    "no" or NOT_DECIDED (too few updates, fewer than 2 scored seeds, or an interval across it)."""
    why = budget_reason(rs)
    if why:
        return NOT_DECIDED, why
    scores = _scores(rs)
    interval = stats.mean_interval(scores)
    if interval is None:
        return NOT_DECIDED, f"{len(scores)} scored seed{'s' if len(scores) != 1 else ''}: no interval"
    lo, hi = interval
    if lo < threshold < hi or (below and hi == threshold) or (not below and lo == threshold):
        return NOT_DECIDED, f"the seeds' 95% interval [{_fmt(lo)}, {_fmt(hi)}] contains {threshold:g}"
    holds = hi < threshold if below else lo >= threshold
    return ("yes" if holds else "no"), f"95% interval [{_fmt(lo)}, {_fmt(hi)}]"


def comparison_outcome(ours: list[dict], other: list[dict]) -> tuple[str, str]:
    """(state, why) of "mean(ours) >= mean(other)" with the interval of the difference."""
    why = budget_reason(ours + other)
    if why:
        return NOT_DECIDED, why
    interval = stats.difference_interval(_scores(ours), _scores(other))
    if interval is None:
        return NOT_DECIDED, "fewer than 2 scored seeds on a side: no interval"
    lo, hi = interval
    if lo < 0 < hi:
        return NOT_DECIDED, f"the difference's 95% interval [{_fmt(lo)}, {_fmt(hi)}] contains 0"
    return ("yes" if lo >= 0 else "no"), f"difference's 95% interval [{_fmt(lo)}, {_fmt(hi)}]"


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


def _claim_coverage(claim, plan, runs, match):
    planned = _planned_for(plan, match)
    have = [p for p in planned if p["run_id"] in runs]
    return planned, have


def _table1_missing(claim, plan, runs, algorithms) -> dict | None:
    """The claim's "not run" row while any planned Table 1 run (default label) of ``algorithms`` on
    its tasks has no run file, else None."""
    planned, have = _claim_coverage(claim, plan, runs, lambda p: p["algorithm"] in algorithms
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
        naive_mean, ours_mean = mean_std(_scores(rn))[0], mean_std(_scores(ro))[0]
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
        ratios_n = [_q_ratio_max(r) for r in rn]
        ratios_o = [_q_ratio_max(r) for r in ro]
        parts.append(
            f"{task}: {naive} {_fmt(naive_mean)} ({sum(1 for r in rn if r.get('diverged'))}/{len(rn)} diverged, "
            f"max Q/supportable {', '.join(_fmt(x, 2) for x in ratios_n)}), "
            f"{ours} {_fmt(ours_mean)} ({ours_diverged}/{len(ro)} diverged, "
            f"max Q/supportable {', '.join(_fmt(x, 2) for x in ratios_o)})")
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
        mo, mb = mean_std(_scores(ro))[0], mean_std(_scores(rb))[0]
        means.append((mo, mb))
        state, why = comparison_outcome(ro, rb)
        states.append((state, f"{task}: {why}"))
        parts.append(f"{task}: {ours} {_fmt_ms(_scores(ro))} vs {baseline} {_fmt_ms(_scores(rb))}")
    if over == "average":           # Table 1's average row: the mean over tasks of the per-task means
        avg_o, avg_b = (float(np.mean([m[i] for m in means])) for i in (0, 1))
        holds = not (math.isnan(avg_o) or math.isnan(avg_b)) and avg_o >= avg_b
        why = budget_reason(used)    # the average's interval: the probability of improvement below
        states = [(NOT_DECIDED, why) if why else ("yes" if holds else "no", "average")]
        parts.append(f"average over the {len(tasks)} tasks: {ours} {_fmt(avg_o)} vs {baseline} {_fmt(avg_b)} "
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


def _by_value(rs: list[dict], key: str) -> dict:
    groups = defaultdict(list)
    for r in rs:
        groups[_setting(r, key)].append(r)
    return dict(groups)


def _alpha_groups(rs: list[dict]) -> dict[float, list[dict]]:
    """Runs by their alpha as a float (a plan may write the swept value as "1e-06")."""
    groups = defaultdict(list)
    for r in rs:
        alpha = _setting(r, "alpha")
        if alpha is None:
            raise ValueError(f"run {r['run_id']}: no alpha in its sweep or config")
        groups[float(alpha)].append(r)
    return dict(groups)


def _exceeds_support(run) -> bool | None:
    q, sup = _last(run, "q1_max"), run.get("supportable_q")
    return None if q is None or sup is None else q > float(sup)


def alpha_diagnostics_parts(rs: list[dict]) -> dict:
    """The three Fig. 10 checks (App. H) on a sweep over alpha, each with its numbers."""
    by_alpha = _alpha_groups(rs)
    alphas = sorted(by_alpha)
    if len(alphas) != 3:
        raise ValueError(f"alpha_diagnostics: the group must sweep exactly 3 alpha values, found {alphas}")
    low, mid, high = (by_alpha[a] for a in alphas)
    score = {a: mean_std(_scores(by_alpha[a]))[0] for a in alphas}
    early = f"a mechanism outcome, decided at {_fmt_updates(min(_planned_updates(r) for r in rs))} updates"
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
                         f"last q1_max {_fmt(_last(r, 'q1_max'))} vs supportable {_fmt(r.get('supportable_q'))}, "
                         + (f"last mean Q1 {_fmt(_last(r, 'q1_mean'))} vs the data's mean return-to-go "
                            f"{_fmt(r['data_mean_return_to_go'])}, " if r.get("data_mean_return_to_go") is not None else "")
                         + (f"last max Q at pseudo actions {_fmt(_last(r, 'q_pseudo_max'))}, "
                            if _last(r, "q_pseudo_max") is not None else "")
                         + f"score {_fmt(r.get('final_score'))}" for r in group)
    def state_of(*states):
        verdict = combine(list(states))
        return verdict, "; ".join(why for _, why in states)

    return {
        "alphas": alphas, "scores": score,
        "checks": [
            (f"alpha={alphas[0]:g} diverges", *state_of(low_state), runs_text(low)),
            (f"alpha={alphas[2]:g} stable and scores lower than alpha={alphas[1]:g}",
             *state_of(stable_state, strictly),
             f"{runs_text(high)}; mean score {_fmt(score[alphas[2]])} vs {_fmt(score[alphas[1]])}"),
            (f"alpha={alphas[1]:g} in between (not diverged, score >= alpha={alphas[2]:g}'s)", *state_of(mid_state),
             f"{runs_text(mid)}; mean score {_fmt(score[alphas[1]])} vs {_fmt(score[alphas[2]])}"),
        ]}


def claim_alpha_diagnostics(claim, runs, plan) -> dict:
    task, group = claim["task"], claim["group"]
    planned, have = _claim_coverage(claim, plan, runs, lambda p: group in p.get("groups", []) and p["task"] == task)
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
    for value, group in sorted(_by_value(rs, key).items(), key=lambda kv: str(kv[0])):
        m, s = mean_std(_scores(group))
        coefs = [c for c in (_last(r, "entropy_coef") for r in group) if c is not None]
        rows.append({"value": value, "mean": m, "std": s, "seeds": len(group),
                     "entropy_coef": float(np.mean(coefs)) if coefs else None,
                     "diverged": sum(1 for r in group if r.get("diverged"))})
    return rows


def claim_compare_settings(claim, runs, plan) -> dict:
    task, group, key = claim["task"], claim["group"], claim["key"]
    planned, have = _claim_coverage(claim, plan, runs, lambda p: group in p.get("groups", []) and p["task"] == task)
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
    we_get = "; ".join(f"{key}={r['value']}: {_fmt(r['mean'])}±{_fmt(r['std'])}" for r in rows)
    details = [f"| {key} | final score (mean ± std) | seeds | last entropy_coef (mean over seeds) | diverged |",
               "|---|---|---|---|---|"]
    details += [f"| {r['value']} | {_fmt(r['mean'])} ± {_fmt(r['std'])} | {r['seeds']} | "
                f"{_fmt(r['entropy_coef'], 4)} | {r['diverged']} |" for r in rows]
    return {"id": claim["id"], "paper": claim.get("paper", ""), "we_get": we_get, "runs": describe_runs(rs),
            "reproduced": verdict, "details": details}


# ----------------------------------------------------------------------------- sensitivity

def sensitivity_rows(entry: dict, runs: dict) -> list[dict]:
    """One row per (algorithm, value of ``entry['key']``) over the study's group and its baseline
    group (the runs at the profile's own value), on ``entry['task']``: each seed's final score, the
    mean ± std, each seed's max q1_max / supportable_q, the last entropy coefficient, divergences."""
    task, key = entry["task"], entry["key"]
    study = group_runs(runs, entry["group"], task)
    algorithms = sorted({r["algorithm"] for r in study})
    base = [r for r in group_runs(runs, entry["baseline"], task) if r["algorithm"] in algorithms
            and r["run_id"] not in {x["run_id"] for x in study}]
    cells = defaultdict(list)
    for is_base, group in ((True, base), (False, study)):
        for r in group:
            cells[(r["algorithm"], str(_setting(r, key)), is_base)].append(r)
    rows = []
    for (algorithm, value, is_base), rs in sorted(cells.items(), key=lambda kv: (kv[0][0], not kv[0][2], kv[0][1])):
        rs = sorted(rs, key=lambda r: r["seed"])
        m, sd = mean_std(_scores(rs))
        coefs = [c for c in (_last(r, "entropy_coef") for r in rs) if c is not None]
        rows.append({"algorithm": algorithm, "value": value, "baseline": is_base, "seeds": [r["seed"] for r in rs],
                     "scores": [r.get("final_score") for r in rs], "mean": m, "std": sd,
                     "q_ratio": [_q_ratio_max(r) for r in rs], "updates": sorted({int(r["updates"]) for r in rs}),
                     "entropy_coef": float(np.mean(coefs)) if coefs else None,
                     "diverged": sum(1 for r in rs if r.get("diverged"))})
    return rows


def sensitivity_section(profile: dict, runs: dict, plan: list[dict]) -> list[str]:
    """The seeded sensitivity studies of the claims that do not reproduce (profile ``sensitivity``:
    a list of {id, claims, question, group, baseline, key, task}); measured, not decided."""
    entries = profile.get("sensitivity") or []
    if not entries:
        return []
    lines = ["", "## Sensitivity of the claims that do not reproduce", "",
             ("Each study changes one setting of the runs behind a claim, seeds paired with the baseline runs "
              "(the same seed draws the same batches and noise), and is reported as measured: what the claim's "
              "outcome depends on, not a tuned result. Baseline rows (marked *) are the claim's own runs."), ""]
    for entry in entries:
        def in_study(p, entry=entry):
            return entry["group"] in p.get("groups", []) and p["task"] == entry["task"]

        planned, have = _claim_coverage(entry, plan, runs, in_study)
        lines += [f"### `{entry['id']}` (claims {', '.join(entry.get('claims', [])) or '—'}): {_cell(entry.get('question', ''))}", ""]
        if not planned or len(have) < len(planned):
            lines += [f"Not run ({len(have)} of {len(planned)} runs).", ""]
            continue
        rows = sensitivity_rows(entry, runs)
        lines += [(f"Task {entry['task']}; group `{entry['group']}` against `{entry['baseline']}`; "
                   f"{describe_runs(group_runs(runs, entry['group'], entry['task']))}."), "",
                  (f"| algorithm | {entry['key']} | final score per seed | mean ± std | max Q / supportable per seed | "
                   "last entropy coef | updates | diverged |"), "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            per_seed = ", ".join(f"{sd}: {_fmt(x)}" for sd, x in zip(r["seeds"], r["scores"]))
            ratios = ", ".join(_fmt(x, 2) for x in r["q_ratio"])
            lines.append(f"| {r['algorithm']} | {r['value']}{' *' if r['baseline'] else ''} | {per_seed} | "
                         f"{_fmt(r['mean'])} ± {_fmt(r['std'])} | {ratios} | {_fmt(r['entropy_coef'], 3)} | "
                         f"{'/'.join(_fmt_updates(u) for u in r['updates'])} | {r['diverged']} |")
        lines.append("")
    return lines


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


# ----------------------------------------------------------------------------- Table 1

def bold_mask(means: dict[str, float], stds: dict[str, float | None]) -> dict[str, bool]:
    """Table 1's rule: bold the scores within one std of the method with the highest average.

    A score is bold when it is strictly above best mean - best std (the paper leaves ties at
    exactly that bound unbold: walker2d-m-e IQL 109.6 = 110.1 - 0.5, walker2d-e IQL 109.9 =
    110.2 - 0.3); the best itself is always bold. Missing scores (NaN) are never bold.
    """
    present = {k: v for k, v in means.items() if v is not None and not math.isnan(v)}
    if not present:
        return dict.fromkeys(means, False)
    best = max(present, key=present.get)
    bound = present[best] - (stds.get(best) or 0.0)
    return {k: (k == best or (k in present and present[k] > bound + 1e-9)) for k in means}


def table1_ours(runs: dict) -> dict[str, dict[str, list[dict]]]:
    """{task: {algorithm: runs}} for every Table 1 (algorithm, task) with runs."""
    out = defaultdict(dict)
    for task in TABLE1_TASKS:
        for alg in TABLE1_COLUMNS:
            rs = table1_runs(runs, alg, task)
            if rs:
                out[task][alg] = rs
    return dict(out)


def table1_markdown(runs: dict, paper_dir: Path = PAPER_DIR) -> list[str]:
    paper = paper_table1(paper_dir)
    ours = table1_ours(runs)
    lines = ["| Task | " + " | ".join(TABLE1_COLUMNS.values()) + " |", "|---" * (len(TABLE1_COLUMNS) + 1) + "|"]
    for task in TABLE1_TASKS:
        p = paper[paper_task_name(task)]
        p_bold = bold_mask({a: p[a][0] for a in TABLE1_COLUMNS}, {a: p[a][1] for a in TABLE1_COLUMNS})
        o_stats = {a: mean_std(_scores(ours.get(task, {}).get(a, []))) for a in TABLE1_COLUMNS}
        o_bold = bold_mask({a: o_stats[a][0] for a in TABLE1_COLUMNS}, {a: o_stats[a][1] for a in TABLE1_COLUMNS})
        cells = []
        for a in TABLE1_COLUMNS:
            paper_cell = f"{p[a][0]:.1f}±{p[a][1]:.1f}"
            paper_cell = f"**{paper_cell}**" if p_bold[a] else paper_cell
            rs = ours.get(task, {}).get(a, [])
            if _scores(rs):
                our_cell = f"{o_stats[a][0]:.1f}±{o_stats[a][1]:.1f}"
                our_cell = f"**{our_cell}**" if o_bold[a] else our_cell
                our_cell += f" ({describe_runs(rs)})"
            elif rs:
                our_cell = f"no score ({describe_runs(rs)})"
            else:
                our_cell = "—"
            cells.append(f"{paper_cell} \\| {our_cell}")
        lines.append(f"| {paper_task_name(task)} | " + " | ".join(cells) + " |")
    # Average row: the paper's over its 15 tasks; ours over the tasks every algorithm with runs ran.
    p_avg = paper["Average"]
    p_bold = bold_mask({a: p_avg[a][0] for a in TABLE1_COLUMNS}, dict.fromkeys(TABLE1_COLUMNS))
    ran = [a for a in TABLE1_COLUMNS if any(a in ours[t] for t in ours)]
    common = [t for t in TABLE1_TASKS if t in ours and all(_scores(ours[t].get(a, [])) for a in ran)]
    o_avg = {a: (float(np.mean([mean_std(_scores(ours[t][a]))[0] for t in common])) if a in ran and common else math.nan)
             for a in TABLE1_COLUMNS}
    o_bold = bold_mask(o_avg, dict.fromkeys(TABLE1_COLUMNS))
    cells = []
    for a in TABLE1_COLUMNS:
        paper_cell = f"**{p_avg[a][0]:.1f}**" if p_bold[a] else f"{p_avg[a][0]:.1f}"
        if math.isnan(o_avg[a]):
            our_cell = "—"
        else:
            our_cell = f"**{o_avg[a]:.1f}**" if o_bold[a] else f"{o_avg[a]:.1f}"
            our_cell += f" ({len(common)} task{'s' if len(common) != 1 else ''})"
        cells.append(f"{paper_cell} \\| {our_cell}")
    lines.append("| Average | " + " | ".join(cells) + " |")
    return lines


# ----------------------------------------------------------------------------- Tables 5 and 6

def comparison_table(runs: dict, csv_name: str, other: str, paper_dir: Path = PAPER_DIR) -> list[str]:
    """Table 5 (MCQ) or 6 (ATAC): CVP-SAC's score as a % of the other method's, paper's and ours."""
    rows = _read_csv(Path(paper_dir) / csv_name)
    pct_col = next(c for c in rows[0] if c.lower().startswith("percentage"))
    lines = [f"| Task | {other} (paper) | CVP (paper) | % (paper) | CVP (ours) | % (ours) |", "|---|---|---|---|---|---|"]
    ours_tasks, other_scores, our_scores = [], [], []
    for row in rows:
        if row["Task"] == "Average":
            continue
        rs = table1_runs(runs, OURS, row["Task"])
        sc = _scores(rs)
        if sc:
            m = mean_std(sc)[0]
            ours_tasks.append(row["Task"])
            other_scores.append(float(row[other]))
            our_scores.append(m)
            ours_cells = f"{m:.1f} ({describe_runs(rs)}) | {100 * m / float(row[other]):.1f}%"
        else:
            ours_cells = "— | —"
        lines.append(f"| {row['Task']} | {row[other]} | {row['CVP']} | {row[pct_col]} | {ours_cells} |")
    avg = next(r for r in rows if r["Task"] == "Average")
    if ours_tasks:
        # The paper's % is of the averages (Table 5: 76.9 / 79.2 = 97.0%), so ours is too, over the tasks we ran.
        ours_avg = f"{np.mean(our_scores):.1f} ({len(ours_tasks)} tasks) | {100 * np.mean(our_scores) / np.mean(other_scores):.1f}%"
    else:
        ours_avg = "— | —"
    lines.append(f"| Average | {avg[other]} | {avg['CVP']} | {avg[pct_col]} | {ours_avg} |")
    return lines


# ----------------------------------------------------------------------------- aggregate statistics

def score_matrix(runs: dict, algorithm: str, tasks: list[str]) -> np.ndarray | None:
    """(seeds, tasks) normalised score / 100 over the seeds scored on every task; None if there are none."""
    per_task = {t: {r["seed"]: r["final_score"] for r in table1_runs(runs, algorithm, t)
                    if r.get("final_score") is not None} for t in tasks}
    seeds = sorted(set.intersection(*(set(d) for d in per_task.values()))) if tasks else []
    if not seeds:
        return None
    return np.array([[per_task[t][s] / 100.0 for t in tasks] for s in seeds])


def aggregate_inputs(runs: dict) -> tuple[list[str], dict[str, np.ndarray]]:
    """Tasks every compared algorithm ran, and each algorithm's score matrix over them."""
    ours = table1_ours(runs)
    algorithms = [a for a in TABLE1_COLUMNS if any(a in ours[t] for t in ours)]
    tasks = [t for t in TABLE1_TASKS if t in ours and all(_scores(ours[t].get(a, [])) for a in algorithms)]
    matrices = {}
    for a in algorithms:
        m = score_matrix(runs, a, tasks)
        if m is not None:
            matrices[a] = m
    return tasks, matrices


def aggregate_section(runs: dict, out_dir: Path, reps: int, prefix: str = "") -> list[str]:
    tasks, matrices = aggregate_inputs(runs)
    lines = [(f"Score matrices: normalised final score / 100, runs × tasks, over the {len(tasks)} task(s) every "
              f"compared algorithm ran ({', '.join(tasks) or 'none'}); per algorithm, the seeds scored on all of "
              f"them. 95% stratified-bootstrap CIs (rliable, percentile method), {reps} replications, "
              f"random state np.random.RandomState({stats.SEED}) (and numpy's global generator seeded with "
              f"{stats.SEED}, which rliable's resampling uses). Optimality gap at gamma = 1 (expert)."), ""]
    if not matrices:
        return lines + ["No task where every algorithm with Table 1 runs has scores: nothing to aggregate."]
    available, why = stats.available()
    if not available:
        return lines + [f"rliable not installed: {why}"]
    estimates = stats.aggregate_metrics(matrices, reps=reps)
    lines += ["| algorithm | runs | " + " | ".join(stats.METRICS) + " |", "|---" * (len(stats.METRICS) + 2) + "|"]
    for a, est in estimates.items():
        lines.append(f"| {TABLE1_COLUMNS[a]} | {matrices[a].shape[0]} | " + " | ".join(
            f"{est[m][0]:.3f} [{est[m][1]:.3f}, {est[m][2]:.3f}]" for m in stats.METRICS) + " |")
    if OURS in matrices:
        lines += ["", f"Probability of improvement of {TABLE1_COLUMNS[OURS]} over each baseline (P(X > Y), averaged over tasks):", "",
                  "| baseline | P(CVP-SAC > baseline) [95% CI] |", "|---|---|"]
        for a in matrices:
            if a != OURS:
                p, lo, hi = stats.probability_of_improvement(matrices[OURS], matrices[a], reps=reps)
                lines.append(f"| {TABLE1_COLUMNS[a]} | {p:.2f} [{lo:.2f}, {hi:.2f}] |")
    figure = _interval_plot(estimates, out_dir / f"{prefix}rliable_intervals.png")
    lines += ["", f"![rliable interval estimates]({figure.name})"]
    return lines


# ----------------------------------------------------------------------------- figures

_plt = plotting.pyplot


def _save(fig, path: Path) -> Path:
    return plotting.save(fig, path, dpi=100)


def _color(algorithm: str):
    return {a: f"C{i}" for i, a in enumerate(TABLE1_COLUMNS)}.get(algorithm, "k")


def _interval_plot(estimates, path: Path) -> Path:
    plt = _plt()
    algorithms = list(estimates)
    fig, axes = plt.subplots(1, len(stats.METRICS), figsize=(3.2 * len(stats.METRICS), 0.5 * len(algorithms) + 1.2))
    for ax, metric in zip(axes, stats.METRICS):
        for i, a in enumerate(algorithms):
            point, lo, hi = estimates[a][metric]
            ax.barh(i, hi - lo, left=lo, height=0.6, color=_color(a), alpha=0.6)
            ax.plot([point, point], [i - 0.3, i + 0.3], color="k", lw=1.5)
        ax.set_yticks(range(len(algorithms)), [TABLE1_COLUMNS[a] for a in algorithms] if ax is axes[0] else [""] * len(algorithms))
        ax.set_title(metric)
        ax.set_xlabel("normalised score / 100")
    return _save(fig, path)


def _curve(run: dict) -> tuple[np.ndarray, np.ndarray]:
    ev = run.get("eval", {})
    steps, scores = ev.get("step", []), ev.get("normalized_score", [])
    pairs = [(s, v) for s, v in zip(steps, scores) if v is not None]
    return np.array([p[0] for p in pairs], dtype=float), np.array([p[1] for p in pairs], dtype=float)


def _mean_curve(curves):
    """Mean and std over seeds at each evaluation step, over the seeds evaluated there (diverged runs stop early)."""
    steps = sorted({s for x, _ in curves for s in x})
    mean, std = [], []
    for s in steps:
        vals = [y[x == s][0] for x, y in curves if np.any(x == s)]
        mean.append(np.mean(vals))
        std.append(np.std(vals, ddof=1) if len(vals) > 1 else 0.0)
    return np.array(steps), np.array(mean), np.array(std)


def learning_curves_figure(runs: dict, path: Path, paper_dir: Path = PAPER_DIR) -> Path | None:
    """Table 1 runs' normalised score against updates, one panel per task, each algorithm's mean ± std
    over seeds, and the paper's final Table 1 score of each algorithm (after 1M updates) as a dashed
    line of the same colour."""
    ours = table1_ours(runs)
    tasks = [t for t in TABLE1_TASKS if t in ours]
    if not tasks:
        return None
    paper = paper_table1(paper_dir)
    plt = _plt()
    cols = min(3, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.3 * rows), squeeze=False)
    for ax, task in zip(axes.flat, tasks):
        for a, rs in ours[task].items():
            curves = [c for c in (_curve(r) for r in rs) if c[0].size]
            if not curves:
                continue
            for x, y in curves:
                ax.plot(x, y, color=_color(a), alpha=0.25, lw=0.8)
            x, m, s = _mean_curve(curves)
            ax.plot(x, m, color=_color(a), lw=2, label=f"{TABLE1_COLUMNS[a]} ({len(curves)} seeds)")
            ax.fill_between(x, m - s, m + s, color=_color(a), alpha=0.15)
            ax.axhline(paper[paper_task_name(task)][a][0], color=_color(a), ls="--", lw=1)
        ax.plot([], [], color="grey", ls="--", lw=1, label="paper's final score (1M updates)")
        ax.set_title(task)
        ax.set_xlabel("updates")
        ax.set_ylabel("normalised score")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    return _save(fig, path)


def _is_rp(value) -> bool:
    return isinstance(value, str) and value.lower() == "rp"


def fig3_figure(runs: dict, path: Path) -> Path | None:
    """Fig. 3: final score vs alpha (log x) and vs mu_Q on halfcheetah-medium, RP runs as a horizontal line."""
    alpha_rs, mu_rs = group_runs(runs, "fig3_alpha"), group_runs(runs, "fig3_mu")
    if not alpha_rs and not mu_rs:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    rp = [r for r in mu_rs if _is_rp(_setting(r, "mu_q"))]
    rp_mean = mean_std(_scores(rp))[0] if _scores(rp) else None
    for ax, rs, key, log in ((axes[0], alpha_rs, "alpha", True), (axes[1], mu_rs, "mu_q", False)):
        points = sorted(((float(v), g) for v, g in _by_value(rs, key).items() if v is not None and not _is_rp(v)),
                        key=lambda p: p[0])
        if points:
            xs = [p[0] for p in points]
            ms = [mean_std(_scores(p[1])) for p in points]
            ax.errorbar(xs, [m[0] for m in ms], yerr=[m[1] for m in ms], marker="o", capsize=3, color="C5",
                        label=f"CVP-SAC (mean ± std, {max(len(p[1]) for p in points)} seeds)")
        if rp_mean is not None:
            ax.axhline(rp_mean, color="k", ls="--", label=f"RP ({len(_scores(rp))} seeds)")
        if log:
            ax.set_xscale("log")
        ax.set_xlabel("alpha" if key == "alpha" else "mu_Q")
        ax.set_ylabel("final normalised score")
        ax.set_title(f"Fig. 3: score vs {ax.get_xlabel()}")
        ax.legend(fontsize=8)
    return _save(fig, path)


def fig3_table(runs: dict) -> list[str]:
    lines = ["| sweep | value | final score (mean ± std) | runs (seeds × updates, data source) |", "|---|---|---|---|"]
    for group, key in (("fig3_alpha", "alpha"), ("fig3_mu", "mu_q")):
        for value, rs in sorted(_by_value(group_runs(runs, group), key).items(),
                                key=lambda kv: (_is_rp(kv[0]), kv[0] if not _is_rp(kv[0]) else 0)):
            lines.append(f"| {key} | {value} | {_fmt_ms(_scores(rs))} | {describe_runs(rs)} |")
    return lines


#: the Q diagnostics Fig. 10 draws (row 3), with their legends: mean Q at the batch's data actions, the
#: largest Q at them, at the actor's sampled actions, and at the pseudo actions (logged since issue 19)
Q_SERIES = {"q1_mean": "mean Q1 at data actions", "q1_max": "max Q1 at data actions (one batch)",
            "q_policy_max": "max min-Q at the actor's actions", "q_pseudo_max": "max Q1 at the pseudo actions"}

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


def fig10_figure(rs: list[dict], path: Path) -> Path:
    """Fig. 10 (App. H): columns = alpha (one exemplar seed each: the lowest), rows = diagnostics."""
    plt = _plt()
    by_alpha = _alpha_groups(rs)
    alphas = sorted(by_alpha)
    rows = ["qf_loss", "ood_loss", "q", "score"]
    fig, axes = plt.subplots(len(rows), len(alphas), figsize=(4.2 * len(alphas), 2.6 * len(rows)), squeeze=False)
    for j, alpha in enumerate(alphas):
        run = min(by_alpha[alpha], key=lambda r: r["seed"])
        d = run.get("diagnostics", {})
        x = np.asarray(d.get("step", []), dtype=float)

        def series(key, d=d):
            return np.array([np.nan if v is None else v for v in d.get(key, [])], dtype=float)

        for key in ("qf1_loss", "qf2_loss"):
            if key in d:
                axes[0, j].plot(x, series(key), label=key)
        for key in ("reg1_loss", "reg2_loss"):
            if key in d:
                axes[1, j].plot(x, series(key), label=key.replace("reg", "ood"))
        q_keys = [k for k in Q_SERIES if k in d]
        for k in q_keys:
            axes[2, j].plot(x, series(k), alpha=1.0 if k == "q1_mean" else 0.6, label=Q_SERIES[k])
        if run.get("data_mean_return_to_go") is not None:
            axes[2, j].axhline(run["data_mean_return_to_go"], color="C0", ls=":", label="data's mean return-to-go")
        if run.get("supportable_q") is not None:
            axes[2, j].axhline(run["supportable_q"], color="k", ls="--", label="supportable Q")
            q = np.concatenate([series(k) for k in q_keys] or [np.zeros(1)])
            if np.isfinite(q).any() and np.nanmax(np.abs(q)) > 10 * abs(float(run["supportable_q"])):
                axes[2, j].set_yscale("symlog")  # a diverging Q would flatten the supportable line
        sx, sy = _curve(run)
        axes[3, j].plot(sx, sy, marker="o", color="C5", label="normalised score")
        for i, name in enumerate(rows):
            ax = axes[i, j]
            if name in ("qf_loss", "ood_loss"):
                ys = [ln.get_ydata() for ln in ax.get_lines()]
                if ys and all(np.nanmin(y) > 0 for y in ys if np.isfinite(y).any()):
                    ax.set_yscale("log")  # losses span orders of magnitude when training diverges
            ax.set_xlabel("updates")
            ax.legend(fontsize=7)
        title = f"alpha = {alpha:g}, seed {run['seed']}"
        if run.get("diverged"):
            title += f" (diverged at {run['diverged'].get('step')})"
        axes[0, j].set_title(title)
    return _save(fig, path)


# ----------------------------------------------------------------------------- projection

def _calibration_machines(calib: list[dict]) -> list[str]:
    """Which machines the calibration rates come from; a warning when they are not all one kind (a rate
    measured with AMX units is several times one measured with AVX2 only)."""
    by_machine = defaultdict(list)
    for r in sorted(calib, key=lambda r: r["algorithm"]):
        by_machine[machine_line(r.get("machine"))].append(r["algorithm"])
    text = "Measured on: " + "; ".join(f"{m}: {', '.join(algs)}" for m, algs in sorted(by_machine.items())) + "."
    if len(by_machine) > 1:
        text += (" The rates come from different machines (or from files that do not record theirs), so the "
                 "algorithms' hours do not compare with one another and the total is a mixture; rerun the "
                 "calibration group on one machine for a projection of that machine.")
    return [text]


def projection_section(runs: dict, full_plan: list[dict] | None, gpu_bench: Path) -> list[str]:
    """Hours of updates of the full plan at the calibration rates (and at a GPU bench's, if one exists).

    The GPU bench file, when a session with a GPU writes one, is
    {"device": "...", "updates_per_s": {"<algorithm>": rate, ...}} (per run, the rate one run gets).
    """
    if full_plan is None:
        return ["No full plan was given: no projection."]
    calib = [r for r in runs.values() if CALIBRATION_GROUP in r.get("groups", []) and r.get("updates_per_s")]
    rate = {a: float(np.mean([r["updates_per_s"] for r in calib if r["algorithm"] == a]))
            for a in sorted({r["algorithm"] for r in calib})}
    steps_by_alg = defaultdict(list)
    for p in full_plan:
        steps_by_alg[p["algorithm"]].append(int(p["steps"]))
    lines = [(f"From the `{CALIBRATION_GROUP}` group's run files (updates/s per algorithm at the paper's widths, "
              f"mean over its runs) and the full plan's {len(full_plan)} runs. Update time only: evaluation "
              "is not included. Two at a time assumes each of the 2 cores keeps the rate measured for one run "
              "(one thread per run)."), "",
             "| algorithm | runs | updates | updates/s (calibration) | hours, one at a time | hours, 2 at a time |",
             "|---|---|---|---|---|---|"]
    total, missing = 0.0, []
    for a, steps in sorted(steps_by_alg.items()):
        if a not in rate:
            missing.append(a)
            lines.append(f"| {a} | {len(steps)} | {sum(steps)} | no calibration run | — | — |")
            continue
        hours = sum(steps) / rate[a] / 3600
        total += hours
        lines.append(f"| {a} | {len(steps)} | {sum(steps)} | {rate[a]:.2f} | {hours:.1f} | {hours / 2:.1f} |")
    lines.append(f"| **total** | {len(full_plan)} | {sum(sum(s) for s in steps_by_alg.values())} | | "
                 f"**{total:.1f}** ({total / 24:.1f} days) | **{total / 2:.1f}** ({total / 48:.1f} days) |")
    if missing:
        lines += ["", f"Not in the total (no calibration run file): {', '.join(missing)}."]
    lines += ["", *_calibration_machines(calib)]
    # How much of a run's wall time is not updates (evaluation, data loading), from the other run files.
    others = [r for r in runs.values() if CALIBRATION_GROUP not in r.get("groups", [])
              and r.get("updates_per_s") and r.get("updates") and r.get("wall_s")]
    if others:
        share = [max(0.0, r["wall_s"] - r["updates"] / r["updates_per_s"]) / r["wall_s"] for r in others]
        lines += ["", (f"In this profile's {len(others)} other runs, time outside updates (evaluation, setup: "
                   f"wall_s - updates / updates_per_s) was {100 * np.mean(share):.0f}% of wall time on average "
                   f"(range {100 * min(share):.0f}–{100 * max(share):.0f}%); the full profile evaluates at its own "
                   "frequency, so this share does not carry over directly.")]
    lines.append("")
    if Path(gpu_bench).exists():
        bench = json.loads(Path(gpu_bench).read_text())
        gpu_rate = bench.get("updates_per_s", {})
        lines += [f"GPU path (`{Path(gpu_bench).name}`: {bench.get('device', 'device not recorded')}):", "",
                  "| algorithm | updates/s (GPU) | hours |", "|---|---|---|"]
        gpu_total = 0.0
        for a, steps in sorted(steps_by_alg.items()):
            if a in gpu_rate:
                hours = sum(steps) / float(gpu_rate[a]) / 3600
                gpu_total += hours
                lines.append(f"| {a} | {float(gpu_rate[a]):.1f} | {hours:.1f} |")
            else:
                lines.append(f"| {a} | not measured | — |")
        lines.append(f"| **total** | | **{gpu_total:.1f}** |")
    else:
        lines.append(f"GPU: no `{Path(gpu_bench).name}` in reports/bench (no GPU was lent to measure one), "
                     "so there is no GPU projection.")
    return lines


# ----------------------------------------------------------------------------- README

def _portable(text: str) -> str:
    """``text`` with this checkout's and this user's paths written as the repository-relative path and
    ``~`` (a report must not depend on where the repository or the home directory lie)."""
    return text.replace(str(REPO) + "/", "").replace(str(Path.home()), "~")


def _header(profile: dict, plan: list[dict], runs: dict) -> list[str]:
    name = profile.get("profile", "?")
    commits = sorted({str(r.get("commit")) for r in runs.values()})
    versions = sorted({versions_line(r.get("versions")) for r in runs.values()})
    done = [p for p in plan if p.get("status") == "done"]
    lines = [f"# D4RL reproduction (Section 6.2–6.3, Apps. G–I): profile `{name}`", "",
             (f"Generated by `impls/experiments/d4rl_report.py` from the {len(runs)} run files in `runs/` and the "
              "paper's numbers in `reports/paper/*.csv`; no number here is typed by hand. Regenerate with "
              f"`nox -s reproduce -- d4rl --profile {name}` (finished runs are read, not rerun)."), "",
             f"- Runs done: **{len(done)} of {len(plan)}** planned.",
             f"- Commit(s) of the runs: {', '.join(commits) or '—'}.",
             f"- Versions: {'; '.join(versions) or '—'}.",
             (f"- Total compute (sum of wall_s): {sum(float(r.get('wall_s') or 0) for r in runs.values()) / 3600:.2f} h "
              f"({sum(float(r.get('wall_s') or 0) for r in runs.values()):.0f} s)."),
             (f"- Profile settings: {profile.get('steps', '?')} updates, eval every {profile.get('eval_every', '?')} "
              f"updates with {profile.get('eval_episodes', '?')} episodes, seeds {profile.get('seeds', '?')}, "
              f"overrides {profile.get('overrides', {})}.")]
    not_done = [p for p in plan if p.get("status") != "done"]
    no_file = [p for p in done if p["run_id"] not in runs]
    if not_done or no_file:
        lines += ["", "Runs not done:", "", "| run | status | reason |", "|---|---|---|"]
        lines += [f"| {p['run_id']} | {p.get('status')} | {_cell(_portable(p.get('reason') or '—'))} |" for p in not_done]
        lines += [f"| {p['run_id']} | done in the plan, but no run file | — |" for p in no_file]
    return lines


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
     f"{_fmt_updates(PAPER_UPDATES)} updates (Table 3) and when the seeds' 95% bootstrap interval of the mean (of the "
     "difference of means, for two algorithms) lies on one side of the threshold; one seed gives no interval. A "
     "mechanism outcome (a run diverged; its Q ended within or above what the data supports) is what happened in "
     "the run, so it is decided at any budget and the row says so; a run that has not diverged yet decides "
     "*diverges* only at the budget above. A claim is *no* when a decided part fails, else *not decided* when a "
     "part is."),
    ("- `compare_settings`: measured, not decided — the paper contradicts itself (Table 3 says SGD for the entropy "
     "coefficient, App. G says Adam); the column says which value scored higher and by how much."),
    "- A claim with planned runs missing says `not run (N of M runs)`.",
]


def write(out_dir: Path, profile: dict, plan: list[dict], full_plan: list[dict] | None = None, *,
          reps: int = stats.REPS, paper_dir: Path = PAPER_DIR, gpu_bench: Path = GPU_BENCH) -> Path:
    out_dir = Path(out_dir)
    # the plan says which runs belong to this profile and to which groups (a run's groups can grow
    # without redoing it); run files of other profiles or with stale settings stay out
    done = {p["run_id"]: p for p in plan if p["status"] == "done"}
    runs = {k: {**r, "groups": list(done[k]["groups"])} for k, r in load_runs(out_dir / "runs").items() if k in done}
    name = profile.get("profile", "report")
    prefix = f"{name}_"
    lines = _header(profile, plan, runs)

    claims = [evaluate_claim(c, runs, plan, reps=reps) for c in profile.get("claims", [])]
    lines += ["", "## Claims", ""] + RULES_TEXT + ["",
              "| claim | paper says | we get | runs (seeds × updates, data source) | reproduced |", "|---|---|---|---|---|"]
    lines += [f"| {c['id']} | {_cell(c['paper'])} | {_cell(c['we_get'])} | {c['runs']} | {c['reproduced']} |" for c in claims]
    for c in claims:
        if c["details"]:
            lines += ["", f"`{c['id']}`:", ""] + c["details"]

    campaign = bool(profile.get("campaign"))     # the long profile: a verdict at a fraction of the budget
    if campaign:
        from impls.experiments import d4rl_decisions

        lines += ["", "## Where the claims stand at this budget", ""]
        lines += d4rl_decisions.decisions_section(profile, lambda a, t: table1_runs(runs, a, t), reps=reps)

    lines += sensitivity_section(profile, runs, plan)

    lines += ["", "## Table 1", "",
              ("Each cell: paper | ours (mean ± sample std of the final normalised score over seeds; seeds × updates, "
               "data source). Bold by the paper's rule (within one std of the best average of the row: strictly above "
               "best mean − best std), applied separately to the paper's numbers and to ours. Our average row is over "
               "the tasks every algorithm with runs ran. Applied to the paper's numbers the rule reproduces the printed "
               "bolding except TD3+BC on hopper-m-e, which the printed table leaves plain."), ""]
    lines += table1_markdown(runs, paper_dir)

    lines += ["", "## Tables 5 and 6 (App. I)", "", ("% = CVP-SAC's score as a percentage of MCQ's (Table 5) or ATAC's "
               "(Table 6); ours from our CVP-SAC Table 1 mean. Average row: % of the averages, ours over the tasks we ran."),
              "", "### Table 5: MCQ", ""]
    lines += comparison_table(runs, "table5_mcq.csv", "MCQ", paper_dir)
    lines += ["", "### Table 6: ATAC", ""] + comparison_table(runs, "table6_atac.csv", "ATAC", paper_dir)

    lines += ["", "## Aggregate statistics (rliable)", ""] + aggregate_section(runs, out_dir, reps, prefix)

    lines += ["", "## Figures", ""]
    figure = learning_curves_figure(runs, out_dir / f"{prefix}learning_curves.png", paper_dir)
    lines.append(f"Learning curves (normalised score vs updates; mean ± std over seeds, each seed faint; dashed: the paper's final Table 1 score, after 1M updates):\n\n![learning curves]({figure.name})"
                 if figure else "Learning curves: no Table 1 runs.")
    figure = fig3_figure(runs, out_dir / f"{prefix}fig3_alpha_mu.png")
    lines.append("" if figure is None else f"\nFig. 3 (final score vs alpha and vs mu_Q; RP runs as the dashed line):\n\n![Fig. 3]({figure.name})")
    if figure is None:
        lines.append("Fig. 3: the fig3 groups did not run in this profile.")
    else:
        lines += [""] + fig3_table(runs)
    fig10_claims = [c for c in profile.get("claims", []) if c.get("rule") == "alpha_diagnostics"]
    for claim in fig10_claims:
        rs = group_runs(runs, claim["group"], claim["task"])
        if rs:
            figure = fig10_figure(rs, out_dir / f"{prefix}fig10_{claim['group']}.png")
            lines.append(f"\nFig. 10 (`{claim['group']}`, {claim['task']}: rows qf1/qf2 loss, CVP (ood) loss, Q "
                         f"diagnostics with the data's mean return-to-go and supportable Q, normalised score; columns "
                         f"alpha):\n\n![Fig. 10]({figure.name})\n\n{BOUND_TEXT}")
        else:
            lines.append(f"\nFig. 10 (`{claim['group']}`): not run.")
        if campaign:                 # App. H's rule on this budget's ladder, beside cvp-tune-alpha's 4k-update one
            from impls.experiments import alpha_rule, d4rl

            planned = [(float(r.settings["alpha"]), r.seed) for r in d4rl.plan(profile, resolve_data=False)
                       if claim["group"] in r.groups]
            section = (alpha_rule.rule_section(rs, tune_alpha_dir=TUNE_ALPHA_DIR, planned=planned) if rs else
                       ["## App. H's rule at this budget", "", f"Not run: 0 of {len(planned)} runs."])
            lines += [""] + [_portable(x) for x in section]

    if campaign:
        lines += ["", "## Width check", ""] + d4rl_decisions.width_check_section(runs, out_dir, prefix)
        lines += ["", "## Projected wall time of this campaign", ""]
        lines += d4rl_decisions.projection_section(out_dir, profile, plan, runs)
    else:
        lines += ["", "## Projected wall time of the full profile", ""] + projection_section(runs, full_plan, gpu_bench)

    lines += ["", "## Every run", "",
              ("updates/s: the training call's updates over its wall time; without evaluation: over its wall time "
               "less the evaluation episodes, and the share of that time in the update steps themselves (the rest: "
               "logging, checkpoints, the loop's bookkeeping), from the loop's phase clock (`loop_time_s`; runs "
               "recorded before it have none)."), "",
              ("| run | groups | final score | updates | updates/s | updates/s without evaluation | in updates (%) | "
               "wall (s) | diverged |"), "|---|---|---|---|---|---|---|---|---|"]
    for run_id, r in sorted(runs.items()):
        div = _cell(f"{r['diverged'].get('reason', '')} at {r['diverged'].get('step')}") if r.get("diverged") else "no"
        phases = r.get("loop_time_s") or {}
        no_eval = phases.get("total", 0.0) - phases.get("eval", 0.0)
        in_updates = 100 * phases["updates"] / no_eval if phases and no_eval > 0 else None
        lines.append(f"| {run_id} | {', '.join(r.get('groups', []))} | {_fmt(r.get('final_score'))} | {r.get('updates')} | "
                     f"{_fmt(r.get('updates_per_s'), 2)} | {_fmt(r.get('updates_per_s_excluding_eval'), 2)} | "
                     f"{_fmt(in_updates, 1)} | {_fmt(r.get('wall_s'), 0)} | {div} |")

    report = report_path(out_dir, name)
    report.write_text("\n".join(lines) + "\n")
    write_index(out_dir)
    return report


def report_path(out_dir: Path, profile_name: str) -> Path:
    """A profile's report: ``<out_dir>/<profile>.md`` (several profiles share a directory and its
    run files -- quick and sensitivity -- so each writes its own file and figures, ``<profile>_*.png``)."""
    return Path(out_dir) / f"{profile_name}.md"


def write_index(out_dir: Path) -> Path:
    """``<out_dir>/README.md``: the profile reports present in the directory, each with its
    profile's description (the first line of its YAML's header comment)."""
    from impls.experiments.d4rl import PROFILE_DIR, PROFILES

    out_dir = Path(out_dir)
    present = [p for p in PROFILES if report_path(out_dir, p).exists()]
    lines = ["# D4RL reproduction (Section 6.2–6.3, Apps. G–I): reports by profile", "",
             ("Each profile of `nox -s reproduce -- d4rl --profile NAME` writes its own report here, generated from "
              "the run files in `runs/` (profiles that share this directory share its run files); this index is "
              "generated from the reports present."), "", "| profile | report | the profile |", "|---|---|---|"]
    for name in present:
        header = [line.lstrip("# ").strip() for line in (PROFILE_DIR / f"{name}.yaml").read_text().splitlines()
                  if line.startswith("#")]
        lines.append(f"| `{name}` | [{name}.md]({name}.md) | {_cell(header[0] if header else '')} |")
    if not present:
        lines.append("| — | no profile report yet | — |")
    index = out_dir / "README.md"
    index.write_text("\n".join(lines) + "\n")
    return index
