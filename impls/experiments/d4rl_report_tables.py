"""The D4RL report's markdown tables, every number from the run files and the paper's CSVs.

Table 1 (paper | ours, bolded by the paper's rule), Tables 5 and 6 (App. I), the rliable
aggregate statistics (:mod:`impls.experiments.stats`; their interval plot from
:mod:`impls.experiments.d4rl_report_figures`), the seeded sensitivity studies, Fig. 3's numbers
and the full profile's projected wall time from the calibration runs. Each function returns its
lines.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from impls.common.provenance import machine_line
from impls.experiments import stats
from impls.experiments.d4rl_report_claims import claim_coverage
from impls.experiments.d4rl_report_figures import interval_plot
from impls.experiments.d4rl_report_runs import (
    CALIBRATION_GROUP,
    OURS,
    PAPER_DIR,
    TABLE1_COLUMNS,
    TABLE1_TASKS,
    by_value,
    cell_text,
    describe_runs,
    final_scores,
    fmt,
    fmt_ms,
    fmt_updates,
    group_runs,
    is_rp,
    last_logged,
    mean_std,
    paper_table1,
    paper_task_name,
    q_ratio_max,
    read_csv,
    score_matrix,
    setting,
    table1_ours,
    table1_runs,
)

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


def table1_markdown(runs: dict, paper_dir: Path = PAPER_DIR) -> list[str]:
    paper = paper_table1(paper_dir)
    ours = table1_ours(runs)
    lines = ["| Task | " + " | ".join(TABLE1_COLUMNS.values()) + " |", "|---" * (len(TABLE1_COLUMNS) + 1) + "|"]
    for task in TABLE1_TASKS:
        p = paper[paper_task_name(task)]
        p_bold = bold_mask({a: p[a][0] for a in TABLE1_COLUMNS}, {a: p[a][1] for a in TABLE1_COLUMNS})
        o_stats = {a: mean_std(final_scores(ours.get(task, {}).get(a, []))) for a in TABLE1_COLUMNS}
        o_bold = bold_mask({a: o_stats[a][0] for a in TABLE1_COLUMNS}, {a: o_stats[a][1] for a in TABLE1_COLUMNS})
        cells = []
        for a in TABLE1_COLUMNS:
            paper_cell = f"{p[a][0]:.1f}±{p[a][1]:.1f}"
            paper_cell = f"**{paper_cell}**" if p_bold[a] else paper_cell
            rs = ours.get(task, {}).get(a, [])
            if final_scores(rs):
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
    common = [t for t in TABLE1_TASKS if t in ours and all(final_scores(ours[t].get(a, [])) for a in ran)]
    o_avg = {a: (float(np.mean([mean_std(final_scores(ours[t][a]))[0] for t in common])) if a in ran and common else math.nan)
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
    rows = read_csv(Path(paper_dir) / csv_name)
    pct_col = next(c for c in rows[0] if c.lower().startswith("percentage"))
    lines = [f"| Task | {other} (paper) | CVP (paper) | % (paper) | CVP (ours) | % (ours) |", "|---|---|---|---|---|---|"]
    ours_tasks, other_scores, our_scores = [], [], []
    for row in rows:
        if row["Task"] == "Average":
            continue
        rs = table1_runs(runs, OURS, row["Task"])
        sc = final_scores(rs)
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


def aggregate_inputs(runs: dict) -> tuple[list[str], dict[str, np.ndarray]]:
    """Tasks every compared algorithm ran, and each algorithm's score matrix over them."""
    ours = table1_ours(runs)
    algorithms = [a for a in TABLE1_COLUMNS if any(a in ours[t] for t in ours)]
    tasks = [t for t in TABLE1_TASKS if t in ours and all(final_scores(ours[t].get(a, [])) for a in algorithms)]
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
    figure = interval_plot(estimates, out_dir / f"{prefix}rliable_intervals.png")
    lines += ["", f"![rliable interval estimates]({figure.name})"]
    return lines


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
            cells[(r["algorithm"], str(setting(r, key)), is_base)].append(r)
    rows = []
    for (algorithm, value, is_base), rs in sorted(cells.items(), key=lambda kv: (kv[0][0], not kv[0][2], kv[0][1])):
        rs = sorted(rs, key=lambda r: r["seed"])
        m, sd = mean_std(final_scores(rs))
        coefs = [c for c in (last_logged(r, "entropy_coef") for r in rs) if c is not None]
        rows.append({"algorithm": algorithm, "value": value, "baseline": is_base, "seeds": [r["seed"] for r in rs],
                     "scores": [r.get("final_score") for r in rs], "mean": m, "std": sd,
                     "q_ratio": [q_ratio_max(r) for r in rs], "updates": sorted({int(r["updates"]) for r in rs}),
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

        planned, have = claim_coverage(entry, plan, runs, in_study)
        lines += [f"### `{entry['id']}` (claims {', '.join(entry.get('claims', [])) or '—'}): {cell_text(entry.get('question', ''))}", ""]
        if not planned or len(have) < len(planned):
            lines += [f"Not run ({len(have)} of {len(planned)} runs).", ""]
            continue
        rows = sensitivity_rows(entry, runs)
        lines += [(f"Task {entry['task']}; group `{entry['group']}` against `{entry['baseline']}`; "
                   f"{describe_runs(group_runs(runs, entry['group'], entry['task']))}."), "",
                  (f"| algorithm | {entry['key']} | final score per seed | mean ± std | max Q / supportable per seed | "
                   "last entropy coef | updates | diverged |"), "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            per_seed = ", ".join(f"{sd}: {fmt(x)}" for sd, x in zip(r["seeds"], r["scores"]))
            ratios = ", ".join(fmt(x, 2) for x in r["q_ratio"])
            lines.append(f"| {r['algorithm']} | {r['value']}{' *' if r['baseline'] else ''} | {per_seed} | "
                         f"{fmt(r['mean'])} ± {fmt(r['std'])} | {ratios} | {fmt(r['entropy_coef'], 3)} | "
                         f"{'/'.join(fmt_updates(u) for u in r['updates'])} | {r['diverged']} |")
        lines.append("")
    return lines


# ----------------------------------------------------------------------------- Fig. 3's numbers

def fig3_table(runs: dict) -> list[str]:
    lines = ["| sweep | value | final score (mean ± std) | runs (seeds × updates, data source) |", "|---|---|---|---|"]
    for group, key in (("fig3_alpha", "alpha"), ("fig3_mu", "mu_q")):
        for value, rs in sorted(by_value(group_runs(runs, group), key).items(),
                                key=lambda kv: (is_rp(kv[0]), kv[0] if not is_rp(kv[0]) else 0)):
            lines.append(f"| {key} | {value} | {fmt_ms(final_scores(rs))} | {describe_runs(rs)} |")
    return lines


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
