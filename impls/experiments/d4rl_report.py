"""The D4RL reproduction's report (Section 6.2-6.3, Apps. G-I), generated from run files only.

``write(out_dir, profile, plan, full_plan)`` reads ``<out_dir>/runs/*.json`` (the run-file
contract of the D4RL planner) and ``impls/paper/*.csv`` (the paper's numbers, linked from ``reports/paper/``) and writes
``<out_dir>/<profile>.md`` with its figures ``<profile>_*.png`` next to it, and the directory's index
``README.md`` (the profile reports present). Nothing in the report is typed by hand.

README sections: header (profile, commits, runs done / planned and why the rest are not, compute),
claims (rules collapse / at_least / alpha_diagnostics / compare_settings, stated in the text),
Table 1 (paper | ours, bolded by the paper's rule), Tables 5-6 (App. I), rliable aggregate
statistics (``stats.py``), figures (learning curves, Fig. 3, Fig. 10, interval plot), the full
profile's projected wall time from the calibration runs, and one row per run file; a campaign
profile (``campaign: true``, the long one) adds where its claims stand at its budget, App. H's
rule on its Fig. 10 ladder, the width check and its calibrated projection
(:mod:`impls.experiments.d4rl_decisions`, :mod:`impls.experiments.alpha_rule`).

:func:`write` assembles the report from four modules, each importing only those listed above it:

* :mod:`impls.experiments.d4rl_report_runs` -- the run files and the paper's numbers: loading,
  selecting, the phrases shared by every section;
* :mod:`impls.experiments.d4rl_report_claims` -- the claim rules and the words that state them;
* :mod:`impls.experiments.d4rl_report_figures` -- the figures;
* :mod:`impls.experiments.d4rl_report_tables` -- the markdown tables, the projection among them.
"""

from __future__ import annotations

from pathlib import Path

from impls.common.provenance import REPO, portable, versions_line
from impls.experiments import alpha_rule, d4rl_decisions, d4rl_plan, d4rl_profiles, plotting, stats
from impls.experiments.d4rl_report_claims import BOUND_TEXT, RULES_TEXT, evaluate_claim
from impls.experiments.d4rl_report_figures import (
    fig3_caption,
    fig3_figure,
    fig10_caption,
    fig10_figure,
    interval_caption,
    learning_curves_caption,
    learning_curves_figure,
)
from impls.experiments.d4rl_report_runs import PAPER_DIR, cell_text, fmt, group_runs, load_runs, table1_runs
from impls.experiments.d4rl_report_tables import (
    aggregate_inputs,
    aggregate_section,
    comparison_table,
    fig3_table,
    projection_section,
    sensitivity_section,
    table1_markdown,
)

GPU_BENCH = REPO / "reports" / "bench" / "gpu.json"
TUNE_ALPHA_DIR = REPO / "reports" / "tune_alpha"    # cvp-tune-alpha's committed validations (App. H's rule at 4k)


def _all_calls_wall(r: dict) -> float | None:
    """A run's training wall time over every call that trained it, where its record knows it. A record
    from before ``train_wall_s_all_calls`` existed knows it when its one call made all the run's
    updates (that call's rate x its wall time covers them): it was never resumed."""
    if "train_wall_s_all_calls" in r:
        wall = r["train_wall_s_all_calls"]
        return None if wall is None else float(wall)
    rate, wall, updates = r.get("updates_per_s"), r.get("train_wall_s"), r.get("updates")
    if rate and wall and updates and rate * wall >= 0.95 * updates:
        return float(wall)
    return None


def _run_wall(r: dict) -> tuple[float, bool]:
    """(seconds, complete): every call's training time plus the finishing call's time outside
    training (``wall_s`` - ``train_wall_s``: loading the data, writing the record) where the record
    knows it; else the finishing call's ``wall_s``, a lower bound."""
    wall_s = float(r.get("wall_s") or 0)
    trained = _all_calls_wall(r)
    if trained is None:
        return wall_s, False
    return trained + max(0.0, wall_s - float(r.get("train_wall_s") or 0)), True


def wall_cell(r: dict) -> str:
    seconds, complete = _run_wall(r)
    return fmt(seconds, 0) if complete else "≥ " + fmt(seconds, 0)


def total_compute_line(runs: dict) -> str:
    """The compute the run files account for: each run's every training call where its record knows
    them, else the wall time of the call that finished it (a lower bound for a resumed run)."""
    walls = [_run_wall(r) for r in runs.values()]
    total = sum(seconds for seconds, _ in walls)
    partial = sum(not complete for _, complete in walls)
    why = (f"; {partial} of the {len(runs)} run files count only the call that finished them (resumed runs written "
           "before run files recorded every call's time, or diverged): a lower bound") if partial else ""
    return f"- Total compute (sum of each run's wall time): {total / 3600:.2f} h ({total:.0f} s){why}."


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
             total_compute_line(runs),
             (f"- Profile settings: {profile.get('steps', '?')} updates, eval every {profile.get('eval_every', '?')} "
              f"updates with {profile.get('eval_episodes', '?')} episodes, seeds {profile.get('seeds', '?')}, "
              f"overrides {profile.get('overrides', {})}.")]
    not_done = [p for p in plan if p.get("status") != "done"]
    no_file = [p for p in done if p["run_id"] not in runs]
    if not_done or no_file:
        lines += ["", "Runs not done:", "", "| run | status | reason |", "|---|---|---|"]
        lines += [f"| {p['run_id']} | {p.get('status')} | {cell_text(portable(p.get('reason') or '—'))} |" for p in not_done]
        lines += [f"| {p['run_id']} | done in the plan, but no run file | — |" for p in no_file]
    return lines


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
    lines += [f"| {c['id']} | {cell_text(c['paper'])} | {cell_text(c['we_get'])} | {c['runs']} | {c['reproduced']} |" for c in claims]
    for c in claims:
        if c["details"]:
            lines += ["", f"`{c['id']}`:", ""] + c["details"]

    campaign = bool(profile.get("campaign"))     # the long profile: a verdict at a fraction of the budget
    if campaign:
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

    lines += ["", "## Aggregate statistics (rliable)", ""] + _with_interval_caption(
        aggregate_section(runs, out_dir, reps, prefix), runs, reps)

    # every figure: the image, then its caption (what is plotted, from which runs, paper vs ours)
    lines += ["", "## Figures", ""]
    figure = learning_curves_figure(runs, out_dir / f"{prefix}learning_curves.png", paper_dir)
    lines += (plotting.markdown(figure, "learning curves", learning_curves_caption(runs, paper_dir)) if figure
              else ["Learning curves: no Table 1 runs."])
    figure = fig3_figure(runs, out_dir / f"{prefix}fig3_alpha_mu.png")
    if figure is None:
        lines += ["", "Fig. 3: the fig3 groups did not run in this profile."]
    else:
        lines += [""] + plotting.markdown(figure, "Fig. 3", fig3_caption(runs)) + [""] + fig3_table(runs)
    fig10_claims = [c for c in profile.get("claims", []) if c.get("rule") == "alpha_diagnostics"]
    for claim in fig10_claims:
        rs = group_runs(runs, claim["group"], claim["task"])
        if rs:
            figure = fig10_figure(rs, out_dir / f"{prefix}fig10_{claim['group']}.png")
            lines += [""] + plotting.markdown(figure, "Fig. 10", fig10_caption(rs, claim)) + ["", BOUND_TEXT]
        else:
            lines.append(f"\nFig. 10 (`{claim['group']}`): not run.")
        if campaign:                 # App. H's rule on this budget's ladder, beside cvp-tune-alpha's 4k-update one
            planned = [(float(r.settings["alpha"]), r.seed) for r in d4rl_plan.plan(profile, resolve_data=False)
                       if claim["group"] in r.groups]
            section = (alpha_rule.rule_section(rs, tune_alpha_dir=TUNE_ALPHA_DIR, planned=planned) if rs else
                       ["## App. H's rule at this budget", "", f"Not run: 0 of {len(planned)} runs."])
            lines += [""] + [portable(x) for x in section]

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
               "recorded before it have none). A run resumed from a checkpoint: these are its last call's (— where "
               "that call resumed at the end and made no update); wall (s) is every call's, where its checkpoints "
               "recorded them (`train_wall_s_all_calls`), else the last call's, marked ≥."), "",
              ("| run | groups | final score | updates | updates/s | updates/s without evaluation | in updates (%) | "
               "wall (s) | diverged |"), "|---|---|---|---|---|---|---|---|---|"]
    for run_id, r in sorted(runs.items()):
        div = cell_text(f"{r['diverged'].get('reason', '')} at {r['diverged'].get('step')}") if r.get("diverged") else "no"
        phases = r.get("loop_time_s") or {}
        no_eval = phases.get("total", 0.0) - phases.get("eval", 0.0)
        in_updates = 100 * phases["updates"] / no_eval if phases and no_eval > 0 else None
        lines.append(f"| {run_id} | {', '.join(r.get('groups', []))} | {fmt(r.get('final_score'))} | {r.get('updates')} | "
                     f"{fmt(r.get('updates_per_s'), 2)} | {fmt(r.get('updates_per_s_excluding_eval'), 2)} | "
                     f"{fmt(in_updates, 1)} | {wall_cell(r)} | {div} |")

    report = report_path(out_dir, name)
    report.write_text("\n".join(lines) + "\n")
    write_index(out_dir)
    return report


def _with_interval_caption(lines: list[str], runs: dict, reps: int) -> list[str]:
    """The aggregate section's lines with the interval plot's caption beside its image."""
    out = []
    for line in lines:
        if line.startswith("![rliable interval estimates]("):
            tasks, matrices = aggregate_inputs(runs)
            out += plotting.markdown(Path(line.split("](", 1)[1].rstrip(")")), "rliable interval estimates",
                                     interval_caption(tasks, matrices, reps))
        else:
            out.append(line)
    return out


def report_path(out_dir: Path, profile_name: str) -> Path:
    """A profile's report: ``<out_dir>/<profile>.md`` (several profiles share a directory and its
    run files -- quick and sensitivity -- so each writes its own file and figures, ``<profile>_*.png``)."""
    return Path(out_dir) / f"{profile_name}.md"


def write_index(out_dir: Path) -> Path:
    """``<out_dir>/README.md``: the profile reports present in the directory, each with its
    profile's description (the first line of its YAML's header comment)."""
    out_dir = Path(out_dir)      # d4rl_profiles' names read at the call: a test may point PROFILE_DIR elsewhere
    present = [p for p in d4rl_profiles.PROFILES if report_path(out_dir, p).exists()]
    lines = ["# D4RL reproduction (Section 6.2–6.3, Apps. G–I): reports by profile", "",
             ("Each profile of `nox -s reproduce -- d4rl --profile NAME` writes its own report here, generated from "
              "the run files in `runs/` (profiles that share this directory share its run files); this index is "
              "generated from the reports present."), "", "| profile | report | the profile |", "|---|---|---|"]
    for name in present:
        header = [line.lstrip("# ").strip() for line in (d4rl_profiles.PROFILE_DIR / f"{name}.yaml").read_text().splitlines()
                  if line.startswith("#")]
        lines.append(f"| `{name}` | [{name}.md]({name}.md) | {cell_text(header[0] if header else '')} |")
    if not present:
        lines.append("| — | no profile report yet | — |")
    index = out_dir / "README.md"
    index.write_text("\n".join(lines) + "\n")
    return index
