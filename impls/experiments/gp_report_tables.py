"""The GP report's markdown tables and statements, every number from the run files.

The sensitivity tables (expert profile x actor input x actor initialisation, the lengthscale
sweep, naive TD3's variants, the deep rows' entropy study and their other variants); "with the
paper's settings we get X; it becomes Y when Z" for each claim that does not reproduce; the
compute of each profile; the choices the paper leaves open. Each function returns its lines.
"""

from __future__ import annotations

import numpy as np

from impls import resources
from impls.experiments.gp_report_claims import cvp_ok, naive_ok
from impls.experiments.gp_report_runs import (
    DEEP_LABELS,
    LOSS_GROWTH,
    Q_BOUND,
    counts_text,
    deep_main,
    deep_outcome,
    fmt_counts,
    init_cell_runs,
    n_seeds,
    paper_claim,
    per_seed,
    select_runs,
    sweep_runs,
    td3_groups,
    td3_summary,
    variant_text,
)

# --------------------------------------------------------------------------------- mountain car

ACTOR_INIT_LABELS = {"random": "random (mlp_init)", "bc": "BC warm start"}


def sensitivity_table(runs, mc) -> list[str]:
    """Starts reaching the goal at κ = 1 for each expert profile × actor initialisation × actor input
    (one entry per seed), with the action-sign agreement of the learned actor with the expert."""
    sens = mc["sensitivity"]
    inits = [i for i in mc.get("full", {}).get("actor_inits", ["random"])
             if any(init_cell_runs(runs, e, a, i) for e in sens["experts"] for a in sens["actor_inputs"])] or ["random"]
    head = "| expert | actor initialisation | " + " | ".join(f"{a} actor inputs" for a in sens["actor_inputs"]) + " |"
    lines = [head, "|---|---|" + "---|" * len(sens["actor_inputs"])]
    for expert in sens["experts"]:
        for actor_init in inits:
            cells = []
            for actor_input in sens["actor_inputs"]:
                rs = init_cell_runs(runs, expert, actor_input, actor_init)
                agree = ", ".join(f"{r['action_sign_agreement']:.2f}" for r in rs)
                cell = f"{fmt_counts(rs)} (action-sign agreement with the expert: {agree}"
                if actor_init == "bc" and rs:
                    cell += "; after the warm start, before Alg. 1: " + ", ".join(
                        f"{r['bc_action_sign_agreement']:.2f}" for r in rs)
                cells.append(cell + ")" if rs else "not run")
            lines.append(f"| {expert} | {ACTOR_INIT_LABELS[actor_init]} | " + " | ".join(cells) + " |")
    full = mc.get("full", {})
    lines.append("")
    lines.append(f"Each entry: starts reaching the goal (of {mc['n_eval_starts']}) for one actor seed, {mc['steps']} "
                 f"Alg. 1 steps, κ = 1, γ = {mc['gamma']} (seeds {sens['seeds']}, with --profile full "
                 f"{full.get('sensitivity_seeds', sens['seeds'])}, and the main and sweep seeds where they coincide). The action-sign "
                 "agreement is the fraction of the dataset's states where the learned actor pushes the same way as the "
                 "expert." + (f" BC warm start: the seed's mlp_init actor first fitted to the dataset's actions by "
                              f"{full['bc_steps']} full-batch Adam steps (learning rate {full['bc_lr']:g}) on the mean "
                              "squared error, then Alg. 1 as for the random start." if "bc" in inits else ""))
    return lines


def sweep_table(runs, mc) -> list[str]:
    """Starts reaching the goal per κ and actor-input scaling, every seed, next to the paper's single run."""
    paper = paper_claim("mc_sweep")["paper"]
    inputs = [mc["actor_input"]] + [a for a in mc.get("full", {}).get("sweep_actor_inputs", []) if a != mc["actor_input"]]
    lines = ["| κ | paper | " + " | ".join(f"ours, {a} inputs: per seed (mean, min-max)" for a in inputs) + " |",
             "|---|---|" + "---|" * len(inputs)]
    for kappa in mc["sweep_kappas"]:
        cells = []
        for actor_input in inputs:
            rs = sweep_runs(runs, mc, kappa, actor_input)
            counts = [r["reached_goal"] for r in rs]
            cells.append(f"{', '.join(map(str, counts))} ({np.mean(counts):.1f}, {min(counts)}-{max(counts)}; "
                         f"{len(counts)} seeds)" if rs else "not run")
        p = paper.get(f"{kappa:g}")
        lines.append(f"| {kappa:g} | {p if p is not None else '—'} | " + " | ".join(cells) + " |")
    lines += ["", (f"Counts of {mc['n_eval_starts']} starts, {mc['expert']} expert, random actor initialisation, "
              f"{mc['steps']} Alg. 1 steps; lengthscales (0.02κ, 0.008κ, 0.5) in environment units. "
              "See fig6_lengthscale_sweep.png for every seed.")]
    return lines


def td3_table(runs, mc) -> list[str]:
    groups = td3_groups(runs, mc)
    base = groups[0][2]
    if not base:
        return []
    lines = [("| setting changed | seeds × steps | critic loss first → min → last | largest rise after the minimum | "
             "mean abs Q at data actions, last | "
             "mean abs Q at policy actions, max | diverges | goal reached | App. D runs at the same step: loss last; "
             "abs Q at policy actions, max |"),
             "|---|---|---|---|---|---|---|---|---|"]
    for name, changed, rs in groups:
        if not rs:
            lines.append(f"| {changed} | not run | | | | | | | |")
            continue
        steps = rs[0]["params"]["steps"]
        ss = [td3_summary(r) for r in rs]
        ref = [td3_summary(r, upto=steps) for r in base] if name != "app_d" else []
        loss = "; ".join(f"{x['loss_first']:.2g} → {x['loss_min']:.2g} → {x['loss_last']:.2g}" for x in ss)
        ref_txt = ("; ".join(f"{x['loss_last']:.2g}" for x in ref) + "; " + per_seed([x["q_policy_max"] for x in ref])
                   if ref else "—")
        lines.append(f"| {changed} | {len(rs)} × {steps} | {loss} | {per_seed([x['loss_rise'] for x in ss], '{:.1f}×')} | "
                     f"{per_seed([x['q_data_last'] for x in ss])} | "
                     f"{per_seed([x['q_policy_max'] for x in ss])} | {', '.join('yes' if x['diverged'] else 'no' for x in ss)} | "
                     f"{fmt_counts(rs)} | {ref_txt} |")
    lines += ["", (f"One entry per seed (seeds in order). Largest rise: the critic loss's maximum after its minimum, "
              f"over that minimum (it falls first as the critic fits the data). Diverges: the critic loss ends {LOSS_GROWTH:g}× above its "
              f"minimum or rises {LOSS_GROWTH:g}× above its first value, or the mean abs Q at the actor's actions exceeds "
              f"{Q_BOUND:g}, the largest true value (rewards 0/1, the episode ends at the reward). Logged every 100 steps, "
              "full batch; the App. D runs' column reads their histories at the variant's last step.")]
    if any(not td3_summary(r)["q_policy_is_abs_mean"] for _, _, rs in groups for r in rs):
        lines.append("Runs made before mean abs Q was logged (" + ", ".join(
            f"seed {r['seed']}" for _, _, rs in groups for r in rs if not td3_summary(r)["q_policy_is_abs_mean"])
            + " of App. D's settings) show abs(mean Q) instead, a lower bound.")
    return lines


# -------------------------------------------------------------- "we get X; it becomes Y when Z"

def sensitivity_statements(runs, mc) -> list[str]:
    """For each mountain-car claim that does not reproduce with the paper's settings, what we get and what
    changes it -- every number from the run files."""
    out = []
    sens = mc["sensitivity"]
    literal = init_cell_runs(runs, mc["expert"], "raw", "random")
    if literal:
        cells = []
        for expert in sens["experts"]:
            for actor_input in sens["actor_inputs"]:
                for actor_init in mc.get("full", {}).get("actor_inits", ["random"]):
                    if (expert, actor_input, actor_init) == (mc["expert"], "raw", "random"):
                        continue
                    rs = init_cell_runs(runs, expert, actor_input, actor_init)
                    if rs:
                        what = [f"the expert is {expert}" if expert != mc["expert"] else None,
                                f"the actor's inputs are {actor_input}" if actor_input != "raw" else None,
                                "the actor starts from the BC warm start" if actor_init == "bc" else None]
                        cells.append(f"  - {counts_text(rs)} when {' and '.join(w for w in what if w)}")
        out.append(f"- **CVP reaches the goal from all 15 starts (paper: 15/15).** With the paper's settings (raw "
                   f"actor inputs, a randomly initialised actor; our {mc['expert']} expert stands in for the paper's "
                   f"SB3 agent) we get {counts_text(literal)}. It becomes:")
        out += cells

    def edges(actor_input):
        parts = []
        for kappa in (0.2, 6.0):
            c = [r["reached_goal"] for r in sweep_runs(runs, mc, kappa, actor_input)]
            parts.append(f"at κ = {kappa:g} {np.mean(c):.1f}/15 on average (per seed {', '.join(map(str, c))}; "
                         f"{n_seeds(len(c))})" if c else f"at κ = {kappa:g} not run")
        return " and ".join(parts)

    paper = paper_claim("mc_sweep")["paper"]
    out.append(f"- **The sweep's edges (paper: {paper['0.2']}/15 at κ = 0.2 and {paper['6']}/15 at κ = 6, one run "
               f"each).** With the paper's settings (raw actor inputs, random initialisation) we get {edges('raw')}; it "
               f"becomes {edges(mc['actor_input'])} when the actor's inputs are {mc['actor_input']} (our configuration)."
               + _all_or_nothing(runs, mc))
    groups = td3_groups(runs, mc)
    base = groups[0][2]
    if base:
        ss = [td3_summary(r) for r in base]
        text = (f"- **Naive TD3's losses diverge (paper: yes).** With the paper's settings (App. D; "
                f"{n_seeds(len(base))} × {base[0]['params']['steps']} steps) we get critic losses "
                + "; ".join(f"{x['loss_first']:.2g} → {x['loss_last']:.2g} (minimum {x['loss_min']:.2g}, then rising "
                            f"at most {x['loss_rise']:.1f}×)" for x in ss)
                + f", a mean abs Q at the actor's actions of at most {per_seed([x['q_policy_max'] for x in ss])}, "
                f"diverging in {sum(x['diverged'] for x in ss)} of {len(ss)} seeds. It becomes:")
        out.append(text)
        for _name, changed, rs in groups[1:]:
            if not rs:
                continue
            steps = rs[0]["params"]["steps"]
            vs = [td3_summary(r) for r in rs]
            ref = [td3_summary(r, upto=steps) for r in base]
            out.append(f"  - critic loss at the end {per_seed([x['loss_last'] for x in vs], '{:.2g}')} (rising at most "
                       f"{per_seed([x['loss_rise'] for x in vs], '{:.1f}×')} after its minimum), mean abs Q at the "
                       f"actor's actions at most {per_seed([x['q_policy_max'] for x in vs], '{:.2g}')}, diverging in "
                       f"{sum(x['diverged'] for x in vs)} of {len(vs)} seeds, when {changed} ({n_seeds(len(rs))} × "
                       f"{steps} steps; App. D's runs at step {steps}: loss {per_seed([x['loss_last'] for x in ref], '{:.2g}')}, "
                       f"abs Q at most {per_seed([x['q_policy_max'] for x in ref], '{:.2g}')})")
        n = mc["n_eval_starts"]
        if not all(r["reached_goal"] < n for r in base):      # the paper's "fails" does not hold in every seed
            out.append(f"- **Naive TD3 fails to reach the goal (paper: {paper_claim('mc_td3_success')['paper']}).** With "
                       f"the paper's settings (App. D, {base[0]['params']['steps']} steps) we get {counts_text(base)}. "
                       "It becomes (after the variant's steps, shorter than App. D's):")
            out += [f"  - {counts_text(rs)} when {changed} ({rs[0]['params']['steps']} steps)"
                    for name, changed, rs in groups[1:] if rs]
    return out


def _all_or_nothing(runs, mc) -> str:
    """A note when every sweep run reaches the goal from all starts or from none (the paper's edge
    counts, 11 and 13, lie in between)."""
    inputs = {mc["actor_input"], *mc.get("full", {}).get("sweep_actor_inputs", [])}
    counts = {r["reached_goal"] for a in inputs for k in mc["sweep_kappas"] for r in sweep_runs(runs, mc, k, a)}
    n = mc["n_eval_starts"]
    if counts and counts <= {0, n}:
        return (f" Every sweep run we have reaches the goal from all {n} starts or from none: the outcome is "
                "all-or-nothing per actor seed, so a count like the paper's 11 or 13 does not occur here.")
    return ""


# ------------------------------------------------------------------------------- deep maze rows

def _entropy_variants(maze) -> dict[str, dict]:
    return {name: v for name, v in maze.get("deep", {}).get("variants", {}).items() if "_ent_" in name}


def _entropy_cells(maze) -> list[tuple[str, str]]:
    """(cell key, description): the backbone's automatic tuning first, then each entropy variant's setting."""
    study = maze["deep"]["entropy_study"]
    cells, seen = [("", study["baseline"])], set()
    for name in _entropy_variants(maze):
        key = name.split("_ent_", 1)[1]
        if key not in seen:
            seen.add(key)
            cells.append((key, variant_text(maze, name)))
    return cells


def _entropy_runs(runs, maze, algorithm, key) -> list[dict]:
    if not key:
        return deep_main(runs, algorithm)
    return select_runs(runs, kind="maze_deep", algorithm=algorithm, variant=f"{algorithm}_ent_{key}")


def _coef(r) -> str:
    return f", coefficient at the end {r['entropy_coef_last']:.3g}" if "entropy_coef_last" in r else ""


def entropy_table(runs, maze) -> list[str]:
    """The SAC rows' entropy study: reach / share in support / action at (2.5, 1.1) / coefficient per seed."""
    study = maze.get("deep", {}).get("entropy_study")
    if not study:
        return []
    algs = study["algorithms"]
    lines = ["| entropy setting | " + " | ".join(f"{DEEP_LABELS[a][1]}: per seed" for a in algs) + " |",
             "|---|" + "---|" * len(algs)]
    for key, text in _entropy_cells(maze):
        cells = []
        for alg in algs:
            rs = _entropy_runs(runs, maze, alg, key)
            cells.append("; ".join(deep_outcome(r) + _coef(r) for r in rs) + f" ({n_seeds(len(rs))})" if rs else "not run")
        lines.append(f"| {text} | " + " | ".join(cells) + " |")
    return lines


def deep_sensitivity_statements(runs, maze) -> list[str]:
    """"With the paper's stated settings we get X; it becomes Y when Z" for each deep row that does not
    reproduce with them, over the entropy study's cells (SAC rows) and the other variants."""
    deep = maze.get("deep", {})
    if not deep:
        return []
    out = []
    study = deep.get("entropy_study", {})
    for algorithm, (fig, label) in DEEP_LABELS.items():
        base = deep_main(runs, algorithm)
        if not base:
            continue
        cvp = algorithm.startswith("cvp")
        ok = cvp_ok(base) if cvp else naive_ok(base)
        want = "reaches the goal from all 75 starts inside the support" if cvp else "leaves the support or misses the goal"
        head = (f"- **Fig. {fig}, {label} {want} (paper: {'yes' if cvp else 'yes, it fails'}).** With the paper's stated "
                f"settings we get " + "; ".join(deep_outcome(r, probe=False) for r in base) + f" ({n_seeds(len(base))})"
                + (" -- reproduced." if ok else "."))
        changes = []
        if algorithm in study.get("algorithms", []):
            for key, text in _entropy_cells(maze)[1:]:
                rs = _entropy_runs(runs, maze, algorithm, key)
                if rs:
                    changes.append("  - " + "; ".join(deep_outcome(r, probe=False) for r in rs)
                                   + f" ({n_seeds(len(rs))}) when {text}")
        for name, v in deep.get("variants", {}).items():
            if v["algorithm"] != algorithm or "_ent_" in name:
                continue
            rs = select_runs(runs, kind="maze_deep", algorithm=algorithm, variant=name)
            if rs:
                changes.append("  - " + "; ".join(deep_outcome(r, probe=False) for r in rs)
                               + f" ({n_seeds(len(rs))}, {rs[0]['steps']} updates) when {variant_text(maze, name)}")
        out.append(head + (" It becomes:" if changes else ""))
        out += changes
    return out


def deep_sensitivity_table(runs, maze) -> list[str]:
    """The deep maze rows under the variants of gp_maze.yaml's deep.variants other than the entropy study's
    (one entry per seed)."""
    variants = {n: v for n, v in maze.get("deep", {}).get("variants", {}).items() if "_ent_" not in n}
    if not variants:
        return []
    lines = ["| agent | setting changed | outcome per seed | updates |", "|---|---|---|---|"]
    for alg in DEEP_LABELS:
        base = deep_main(runs, alg)
        if base:
            lines.append(f"| {DEEP_LABELS[alg][1]} | none (the row above) | "
                         + "; ".join(deep_outcome(r) for r in base) + f" | {base[0]['steps']} |")
        for name, v in variants.items():
            if v["algorithm"] != alg:
                continue
            rs = select_runs(runs, kind="maze_deep", algorithm=alg, variant=name)
            changed = ", ".join(f"{k} = {val}" for k, val in v.get("overrides", {}).items())
            lines.append(f"| {DEEP_LABELS[alg][1]} | {changed} | " + ("; ".join(deep_outcome(r) for r in rs) or "not run")
                         + f" | {rs[0]['steps'] if rs else '—'} |")
    return lines


# ------------------------------------------------ compute and the choices the paper leaves open

def profile_wall_times(runs, plans: dict) -> list[str]:
    """Σ wall time of the run files each profile needs (one worker's compute; run() uses two).
    ``plans``: profile -> the experiment's plan, [(spec, config), ...] (gp.plan's)."""
    lines = []
    default_ids = {s.run_id for s, _ in plans["default"]}
    for profile in ("default", "full"):
        ids = [s.run_id for s, _ in plans[profile]]
        have = [runs[i] for i in ids if i in runs]
        total = sum(r["wall_s"] for r in have)
        line = (f"- `--profile {profile}`: {len(ids)} runs ({len(ids) - len(have)} without a run file), "
                f"Σ wall time {total:.0f} s = {total / 60:.1f} min of one worker's compute")
        if profile == "full":
            extra = [runs[i] for i in ids if i in runs and i not in default_ids]
            for task, prefix in (("mountain car", "mc_"), ("maze", "maze_")):
                mine = [r for r in extra if r["kind"].startswith(prefix)]
                line += (f"; the {len(mine)} {task} runs the default profile does not have: "
                         f"{sum(r['wall_s'] for r in mine) / 60:.1f} min")
        lines.append(line + ".")
    lines.append("- Wall times are per run as recorded in its file (train + evaluation) on the machine that made it; "
                 "`run()` runs two workers by default, so its elapsed time is roughly half of Σ when both are free.")
    return lines


def our_choices(config_name: str) -> list[str]:
    """The settings a config marks as ours (the paper leaves them open), from its YAML comments."""
    out = []
    for line in resources.config_dir(f"gp_{config_name}.yaml").read_text().splitlines():
        code, _, comment = line.partition("#")
        if "ours" in comment and ":" in code and code.strip():
            key, value = code.split(":", 1)
            out.append(f"- `{key.strip()}: {value.strip()}` -- {comment.split('ours', 1)[1].lstrip(': ').strip() or 'our choice'}")
        elif not code.strip() and comment and out:  # a comment continuing the previous line
            out[-1] += " " + comment.strip()
    return out


def maze_dataset_choices() -> list[str]:
    """The named maze datasets' definitions (impls.data.gp_datasets.MAZE_DATASETS, the one place for them)."""
    # here, not at the top: impls.data.gp_datasets imports impls.envs, which registers its environments with
    # gymnasium (the optional, heavy `envs` extra)
    from impls.data.gp_datasets import MAZE_DATASETS

    return [f"- dataset `maze/{name}` (impls.data.gp_datasets.MAZE_DATASETS): kind {d['kind']}"
            + (f", goal-square action `{d['goal_action']}` -- ours (the paper leaves the 25 goal-square states' action "
               "open; see maze_dataset's docstring)" if d["goal_action"] else "") for name, d in MAZE_DATASETS.items()]
