"""What a verdict at a tenth of the paper's budget means: the long profile's extra report sections.

A "no" after 100k of the paper's 1M updates can be a statement about learning speed rather than
about where training ends, and single evaluations are noisy at this budget (one seed-0 CQL run on
forged hopper-medium swung between 14.5 and 78.5 across consecutive evaluations). So beside each
score comparison of the claims this module reports (issue 34, item 6):

* the paper's statistic (the final evaluation) and the mean of each seed's **last five
  evaluations**, the verdict on each, and where they disagree (the claims are decided on the
  paper's statistic);
* the **trend** over the last 30% of updates: the least-squares slope, per 10k updates, of the
  difference of the two algorithms' mean learning curves (of the mean curve minus the threshold,
  for a threshold rule), with a 95% interval from resampling each side's seeds, and in words
  whether the gap is still closing;
* for a comparison whose interval straddles its threshold, **how many seeds** would make an
  interval of today's spread exclude it at today's mean difference;

and the **width check** (CVP-SAC and CQL at the paper's 3 x 256 over the first 20k updates, beside
the 3 x 128 runs) and the **calibrated projection** of the wall time left.

Every number comes from the run files (and ``calibration.json``); nothing is typed in.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from impls.experiments import calibration, campaign, d4rl_plan, plotting, stats
from impls.experiments.d4rl_report_claims import NAIVE_BELOW, OURS_ABOVE
from impls.experiments.d4rl_report_figures import color, curve, save
from impls.experiments.d4rl_report_runs import critic_widths, fmt, table1_runs

#: the trend is fitted over the last TREND_SHARE of the planned updates
TREND_SHARE = 0.30
#: the slope is reported per this many updates
TREND_PER = 10_000
#: the last LAST_K evaluations of a seed are averaged (the paper's statistic is the last one alone)
LAST_K = 5


# ----------------------------------------------------------------------------- per-seed statistics

def final_score(run: dict) -> float | None:
    value = run.get("final_score")
    return None if value is None else float(value)


def last_k_mean(run: dict, k: int = LAST_K) -> float | None:
    """Mean of the run's last ``k`` evaluations (fewer when it has fewer: a diverged run's last ones)."""
    _, scores = curve(run)
    return float(scores[-k:].mean()) if scores.size else None


def statistic(rs: list[dict], which: str) -> list[float]:
    fn = final_score if which == "final" else last_k_mean
    return [v for v in (fn(r) for r in rs) if v is not None]


# ----------------------------------------------------------------------------- verdicts

def interval(x: list[float], y: list[float] | None, reps: int, seed: int = stats.SEED):
    """95% bootstrap interval of mean(x) (y None) or of mean(x) - mean(y), seeds resampled (stats.py: the
    one statistics door, as the claims use); None when a side has < 2 seeds."""
    return stats.mean_interval(x, reps, seed) if y is None else stats.difference_interval(x, y, reps, seed)


def verdict(lo_hi, threshold: float, higher_is_yes: bool, difference: bool) -> str:
    """yes / no / not decided, by the claims' rules (d4rl_report_claims.score_outcome, comparison_outcome):
    a difference holds when its interval is at or above 0; a threshold rule when the interval is at
    or above it (``higher_is_yes``) or strictly below it; an interval across it decides nothing."""
    if lo_hi is None:
        return "not decided"
    lo, hi = lo_hi
    if difference:
        return "not decided" if lo < 0 < hi else ("yes" if lo >= 0 else "no")
    if lo < threshold < hi or (not higher_is_yes and hi == threshold) or (higher_is_yes and lo == threshold):
        return "not decided"
    holds = lo >= threshold if higher_is_yes else hi < threshold
    return "yes" if holds else "no"


def seeds_needed(x: list[float], y: list[float] | None, threshold: float) -> int | None:
    """Seeds per side for a 95% interval of today's spread to exclude ``threshold`` (:func:`stats.seeds_needed`)."""
    return stats.seeds_needed(x, y, threshold)


# ----------------------------------------------------------------------------- trends

def _mean_curve(rs: list[dict], steps: np.ndarray) -> np.ndarray:
    """Mean over seeds of the scores at ``steps`` (seeds that stopped earlier hold their last score:
    a diverged run keeps the score it ended with)."""
    rows = []
    for r in rs:
        s, v = curve(r)
        if not s.size:
            continue
        rows.append(np.interp(steps, s, v, right=v[-1]))
    return np.mean(rows, axis=0)


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    x0 = x - x.mean()
    return float((x0 * (y - y.mean())).sum() / (x0 * x0).sum())


def trend(ours: list[dict], other: list[dict] | None, threshold: float = 0.0, reps: int = stats.REPS,
          seed: int = stats.SEED) -> dict | None:
    """Slope per TREND_PER updates of (ours' mean curve - other's mean curve - threshold) over the last
    TREND_SHARE of the planned updates, with a 95% interval from resampling each side's seeds
    (:func:`stats.resampled_interval`; other None: of ours' mean curve - threshold). None with fewer
    than 3 evaluations in the window."""
    planned = max(int(r.get("run", {}).get("steps", r.get("updates", 0))) for r in ours + (other or []))
    start = (1 - TREND_SHARE) * planned
    grid = sorted({float(s) for r in ours for s in curve(r)[0] if s >= start})
    if other is not None:
        grid = [s for s in grid if any(s in curve(r)[0] for r in other)]
    if len(grid) < 3:
        return None
    steps = np.asarray(grid)

    def gap(a, b):
        g = _mean_curve(a, steps) - threshold
        return g - _mean_curve(b, steps) if b is not None else g

    def slope(a, b=None) -> float:
        return _slope(steps, gap(a, b)) * TREND_PER

    point = gap(ours, other)
    # one seed on a side: no interval (resampling one seed gives it back)
    interval = stats.resampled_interval(slope, [ours] if other is None else [ours, other], reps, seed)
    return {"slope": _slope(steps, point) * TREND_PER, "interval": interval, "from": int(steps[0]),
            "to": int(steps[-1]), "n_evals": len(steps), "gap_at_end": float(point[-1])}


def trend_words(t: dict | None, gap_now: float) -> str:
    """'the gap closes by 2.1 per 10k updates [0.4, 3.9]' and the like, for a gap (ours - other or
    ours - threshold) that is ``gap_now`` at the end."""
    if t is None:
        return "no trend (fewer than 3 evaluations in the last 30% of updates on both sides)"
    if t["interval"] is None:
        return (f"the gap moves by {t['slope']:+.1f} per {TREND_PER // 1000}k updates over updates "
                f"{t['from']:,}–{t['to']:,} (one seed on a side: no interval, no verdict on the trend)")
    lo, hi = t["interval"]
    rate = f"{abs(t['slope']):.1f} per {TREND_PER // 1000}k updates [{lo:.1f}, {hi:.1f}] over updates {t['from']:,}–{t['to']:,}"
    if lo <= 0 <= hi:
        return f"no clear trend: the gap moves by {t['slope']:+.1f} per {TREND_PER // 1000}k updates [{lo:.1f}, {hi:.1f}]"
    closing = (t["slope"] > 0) != (gap_now > 0)
    if closing:
        more = abs(gap_now) / abs(t["slope"]) * TREND_PER
        return (f"the gap is still closing, by {rate}; at that rate it would close after about {more:,.0f} more "
                "updates (a straight-line extrapolation)")
    return f"the gap is still widening, by {rate}"


# ----------------------------------------------------------------------------- the decisions table

def _iv(lo_hi) -> str:
    return "no interval" if lo_hi is None else f"[{lo_hi[0]:.1f}, {lo_hi[1]:.1f}]"


def comparisons(profile: dict, runs_of) -> list[dict]:
    """One row per score comparison of the profile's claims: (claim, task, what, ours' runs, the other's
    runs or None, threshold, whether yes means >= threshold). ``runs_of(algorithm, task)``: the runs."""
    rows = []
    for c in profile.get("claims", []):
        if c.get("rule") == "at_least":
            for task in c["tasks"]:
                rows.append({"claim": c["id"], "task": task, "what": f"{c['ours']} − {c['baseline']} ≥ 0",
                             "ours": runs_of(c["ours"], task), "other": runs_of(c["baseline"], task),
                             "threshold": 0.0, "higher_is_yes": True})
        elif c.get("rule") == "collapse":
            below, above = float(c.get("naive_below", NAIVE_BELOW)), float(c.get("ours_above", OURS_ABOVE))
            for task in c["tasks"]:
                rows.append({"claim": c["id"], "task": task, "what": f"{c['naive']} < {below:g}",
                             "ours": runs_of(c["naive"], task), "other": None, "threshold": below,
                             "higher_is_yes": False})
                rows.append({"claim": c["id"], "task": task, "what": f"{c['ours']} ≥ {above:g}",
                             "ours": runs_of(c["ours"], task), "other": None, "threshold": above,
                             "higher_is_yes": True})
    return rows


def decide_row(row: dict, reps: int) -> dict:
    """The row's verdict on the final evaluation and on the last-five mean, its trend and seeds needed."""
    ours, other, thr = row["ours"], row["other"], row["threshold"]
    out = {**row}
    for which in ("final", "last5"):
        x = statistic(ours, which)
        y = None if other is None else statistic(other, which)
        iv = interval(x, y, reps)
        gap = (np.mean(x) if x else math.nan) - ((np.mean(y) if y else math.nan) if other is not None else 0.0)
        out[which] = {"x": x, "y": y, "gap": float(gap), "interval": iv,
                      "verdict": verdict(iv, thr, row["higher_is_yes"], difference=other is not None),
                      "seeds_needed": seeds_needed(x, y, thr)}
    out["disagree"] = out["final"]["verdict"] != out["last5"]["verdict"]
    out["trend"] = trend(ours, other, 0.0 if other is not None else thr, reps=reps) if ours else None
    return out


def decisions_section(profile: dict, runs_of, reps: int = stats.REPS) -> list[str]:
    rows = [decide_row(r, reps) for r in comparisons(profile, runs_of)]
    lines = [("Each score comparison of the claims above, on the paper's statistic (the final evaluation, which "
              f"decides) and on the mean of each seed's last {LAST_K} evaluations, with 95% bootstrap intervals over "
              "seeds; the trend is the least-squares slope of the gap (ours' mean curve minus the other's, or minus "
              f"the threshold) over the last {TREND_SHARE:.0%} of updates, per {TREND_PER // 1000}k updates, with a "
              "95% interval from resampling each side's seeds. *Seeds needed*: per side, for a 95% interval of "
              "today's spread to exclude the threshold at today's mean gap (shown where the final statistic is "
              "not decided)."), "",
             "| claim | task | comparison | seeds | final: gap [95%] | verdict | last 5: gap [95%] | verdict | trend of the gap | seeds needed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    if not rows:
        return ["No score comparisons in this profile's claims."]
    for r in rows:
        f, l5 = r["final"], r["last5"]
        if not f["x"] or (r["other"] is not None and not f["y"]):
            lines.append(f"| {r['claim']} | {r['task']} | {r['what']} | — | not run yet | | | | | |")
            continue
        n = f"{len(f['x'])}" + ("" if r["other"] is None else f" vs {len(f['y'])}")
        need = (str(f["seeds_needed"]) if f["verdict"] == "not decided" and f["seeds_needed"] else "—")
        flag = " (disagrees)" if r["disagree"] else ""
        gap_f = f["gap"] - (r["threshold"] if r["other"] is None else 0.0)
        gap_5 = l5["gap"] - (r["threshold"] if r["other"] is None else 0.0)
        lines.append(f"| {r['claim']} | {r['task']} | {r['what']} | {n} | {fmt(gap_f)} {_iv(_shift(f['interval'], r))} | "
                     f"{f['verdict']} | {fmt(gap_5)} {_iv(_shift(l5['interval'], r))} | {l5['verdict']}{flag} | "
                     f"{trend_words(r['trend'], gap_f)} | {need} |")
    disagree = [r for r in rows if r["disagree"]]
    lines += ["", (f"The two statistics disagree on {len(disagree)} of {len(rows)} comparisons"
                   + (": " + "; ".join(f"{r['claim']} on {r['task']} ({r['what']}): final {r['final']['verdict']}, "
                                       f"last five {r['last5']['verdict']}" for r in disagree) if disagree else "")
                   + ". Gaps for a threshold rule are the mean minus the threshold.")]
    return lines


def _shift(iv, row):
    """A threshold rule's interval of the mean, shown as an interval of (mean - threshold)."""
    if iv is None or row["other"] is not None:
        return iv
    return iv[0] - row["threshold"], iv[1] - row["threshold"]


# ----------------------------------------------------------------------------- the width check

def width_check_rows(runs: dict, group: str = "width_check") -> list[dict]:
    """For each algorithm of the width-check group: its 3 x 256 run(s) and the 3 x 128 Table 1 runs of
    the same algorithm, task and seeds, their scores at the width-check's evaluation steps."""
    wide = [r for r in runs.values() if group in r.get("groups", [])]
    out = []
    for r in sorted(wide, key=lambda r: (r["algorithm"], r["seed"])):
        narrow = [n for n in table1_runs(runs, r["algorithm"], r["task"]) if n["seed"] == r["seed"]]
        s_w, v_w = curve(r)
        row = {"algorithm": r["algorithm"], "task": r["task"], "seed": r["seed"], "wide": critic_widths(r),
               "steps": [int(s) for s in s_w], "wide_scores": [float(v) for v in v_w], "narrow": None}
        if narrow:
            s_n, v_n = curve(narrow[0])
            at = {int(s): float(v) for s, v in zip(s_n, v_n)}
            row["narrow"] = critic_widths(narrow[0])
            row["narrow_scores"] = [at.get(int(s)) for s in s_w]
        out.append(row)
    return out


def width_check_section(runs: dict, out_dir: Path, prefix: str) -> list[str]:
    rows = width_check_rows(runs)
    if not rows:
        return ["The width check has not run yet (CVP-SAC and CQL at 3 × 256, seed 0, 20k updates)."]
    lines = [("Normalised score at each evaluation of the width check, 3 × 256 (the paper's width) beside the "
             "3 × 128 run of the same algorithm, task and seed (— : that run has not reached the step yet)."), "",
             "| algorithm | seed | updates | 3×256 | 3×128 |", "|---|---|---|---|---|"]
    for r in rows:
        for k, s in enumerate(r["steps"]):
            narrow = r.get("narrow_scores", [None] * len(r["steps"]))[k]
            lines.append(f"| {r['algorithm']} | {r['seed']} | {s:,} | {r['wide_scores'][k]:.1f} | {fmt(narrow)} |")
    by_width: dict[str, dict[str, float]] = defaultdict(dict)
    for r in rows:
        if r["wide_scores"]:
            by_width["3×256"][r["algorithm"]] = r["wide_scores"][-1]
        narrow = [v for v in r.get("narrow_scores", []) if v is not None]
        if narrow and len(narrow) == len(r["steps"]):
            by_width["3×128"][r["algorithm"]] = narrow[-1]
    orders = {w: " > ".join(sorted(d, key=d.get, reverse=True)) for w, d in by_width.items() if len(d) >= 2}
    if len(orders) == 2:
        same = orders["3×256"] == orders["3×128"]
        lines += ["", (f"Order at the width check's last evaluation: 3×256 {orders['3×256']}; 3×128 {orders['3×128']}: "
                      f"the width {'does not change' if same else 'changes'} the order this early (one seed each).")]
    else:
        lines += ["", "Order: not yet comparable (both algorithms need both widths at the same step)."]
    fig = _width_figure(runs, rows, out_dir / f"{prefix}width_check.png")
    if fig:
        lines += [""] + plotting.markdown(fig, "width check", width_check_caption(runs, rows))
    return lines


def width_check_caption(runs: dict, rows: list[dict]) -> str:
    """What the width-check figure shows, from the run files it plots."""
    parts = []
    for alg in sorted({r["algorithm"] for r in rows}):
        wide = [r for r in rows if r["algorithm"] == alg]
        narrow = table1_runs(runs, alg, wide[0]["task"])
        parts.append(f"{alg}: {len(wide)} run(s) at 3 × 256 (seed(s) {', '.join(str(r['seed']) for r in wide)}, "
                     f"up to {max(r['steps'][-1] for r in wide):,} updates) beside {len(narrow)} Table 1 run(s) at "
                     "3 × 128, cut at the same horizon")
    return (f"Normalised score against updates on {rows[0]['task']}, one panel per algorithm: dashed, the "
            f"width check at the paper's 3 × 256; thin, the campaign's 3 × 128 runs. {'; '.join(parts)}. The paper "
            "trains at 3 × 256 only: this checks whether the narrower critics the campaign can afford change the "
            "algorithms' order, not a number of the paper's.")


def _width_figure(runs: dict, rows: list[dict], path: Path):
    plt = plotting.pyplot()
    algs = sorted({r["algorithm"] for r in rows})
    fig, axes = plt.subplots(1, len(algs), figsize=(5 * len(algs), 3.5), squeeze=False)
    wide = {(r["algorithm"], r["seed"]): r for r in runs.values() if "width_check" in r.get("groups", [])}
    for ax, alg in zip(axes[0], algs):
        horizon = max(s for (a, _), r in wide.items() if a == alg for s in curve(r)[0])
        for n in table1_runs(runs, alg, rows[0]["task"]):
            s, v = curve(n)
            keep = s <= horizon
            ax.plot(s[keep], v[keep], color=color(alg), alpha=0.35, lw=1, label=f"3×128 seed {n['seed']}")
        for (a, seed), r in sorted(wide.items()):
            if a == alg:
                s, v = curve(r)
                ax.plot(s, v, color=color(alg), lw=2.2, ls="--", label=f"3×256 seed {seed}")
        ax.set_title(f"{alg}: width check")
        ax.set_xlabel("updates")
        ax.set_ylabel("normalised score")
        ax.legend(fontsize=9)
    return save(fig, path)


# ----------------------------------------------------------------------------- the projection

def projection_section(out_dir: Path, profile: dict, plan: list[dict], runs: dict) -> list[str]:
    """Wall time left at the calibrated rates, with the campaign's state (done / parked / in progress)."""
    planned = d4rl_plan.plan(profile, resolve_data=False)
    status = campaign.status_rows(out_dir, planned, work_dirs=False)     # tracked state only: a stable report
    counts = defaultdict(int)
    for s in status:
        counts[s["state"]] += 1
    lines = [("Campaign: " + ", ".join(f"{n} {state}" for state, n in sorted(counts.items()))
              + f" of {len(status)} planned runs (`python -m impls.experiments.campaign status --profile "
              f"{profile.get('profile')}`)."), ""]
    lines += calibration.projection_lines(calibration.load(out_dir), planned,
                                          calibration.remaining_updates(planned, status),
                                          calibration.eval_seconds(list(runs.values())))
    return lines
