"""The D4RL report's figures, each drawn from the run files (matplotlib, headless).

The learning curves of Table 1's runs beside the paper's final scores, Fig. 3 (score against α
and μ_Q), Fig. 10 (App. H's diagnostics over training, one column per α) and the rliable
interval estimates. Each writes one PNG and returns its path (None when the runs it draws do not
exist); its ``*_caption`` says in words, from the same runs, what is plotted (how many seeds and
updates), what each mark means and "paper: X | ours: Y" where a panel shows one of the paper's
claims. :func:`save` and :func:`color` are the figures' shared look (the long profile's width
check, :mod:`impls.experiments.d4rl_decisions`, uses them too).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from impls.experiments import plotting, stats
from impls.experiments.d4rl_report_claims import alpha_diagnostics_parts
from impls.experiments.d4rl_report_runs import (
    PAPER_DIR,
    PAPER_UPDATES,
    TABLE1_COLUMNS,
    TABLE1_TASKS,
    alpha_groups,
    by_value,
    describe_runs,
    final_scores,
    fmt,
    fmt_updates,
    group_runs,
    is_rp,
    last_logged,
    mean_std,
    paper_table1,
    paper_task_name,
    setting,
    table1_ours,
)

_plt = plotting.pyplot
LEGEND = plotting.LEGEND_PT


def save(fig, path: Path) -> Path:
    return plotting.save(fig, path, dpi=100)


def color(algorithm: str):
    return {a: f"C{i}" for i, a in enumerate(TABLE1_COLUMNS)}.get(algorithm, "k")


def interval_plot(estimates, path: Path) -> Path:
    """rliable's aggregate metrics: per algorithm the point estimate (black tick) and its 95% interval (bar)."""
    from matplotlib.patches import Patch  # matplotlib (optional, heavy) loads only when a figure is drawn

    plt = _plt()
    algorithms = list(estimates)
    cols = 2
    rows = math.ceil(len(stats.METRICS) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, rows * (0.45 * len(algorithms) + 1.5) + 0.5), squeeze=False)
    for ax, metric in zip(axes.flat, stats.METRICS):
        for i, a in enumerate(algorithms):
            point, lo, hi = estimates[a][metric]
            ax.barh(i, hi - lo, left=lo, height=0.6, color=color(a), alpha=0.6)
            ax.plot([point, point], [i - 0.3, i + 0.3], color="k", lw=1.5)
        ax.set_yticks(range(len(algorithms)), [TABLE1_COLUMNS[a] for a in algorithms])
        ax.set_title(metric)
        ax.set_xlabel("normalised score / 100")
        ax.set_ylabel("algorithm")
    for ax in list(axes.flat)[len(stats.METRICS):]:
        ax.axis("off")
    fig.legend(handles=[Patch(color="0.5", alpha=0.6, label="95% interval (stratified bootstrap), the algorithm's "
                                                           "colour"),
                        plotting.proxy("point estimate", color="k", lw=1.5)],
               loc="lower center", ncol=2, fontsize=LEGEND)
    return plotting.save(fig, path, dpi=100, rect=(0, 0.08, 1, 1))


def interval_caption(tasks: list[str], matrices: dict, reps: int) -> str:
    """The interval plot's caption: its metrics, over which runs and tasks, from how many resamples."""
    runs = ", ".join(f"{TABLE1_COLUMNS[a]} {m.shape[0]}" for a, m in matrices.items())
    return (f"rliable's aggregate metrics ({', '.join(stats.METRICS)}) of the normalised final score / 100 over "
            f"the {len(tasks)} task(s) every compared algorithm ran ({', '.join(tasks)}); runs per algorithm: {runs}. "
            f"Black tick: the point estimate; bar: its 95% stratified-bootstrap interval ({reps} resamples).")


def curve(run: dict) -> tuple[np.ndarray, np.ndarray]:
    """(steps, normalised scores) of a run's evaluations, those without a score left out."""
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
    cols = min(2, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.2 * rows + 0.8), squeeze=False)
    for ax, task in zip(axes.flat, tasks):
        for a, rs in ours[task].items():
            curves = [c for c in (curve(r) for r in rs) if c[0].size]
            if not curves:
                continue
            for x, y in curves:
                ax.plot(x, y, color=color(a), alpha=0.25, lw=0.8)
            x, m, s = _mean_curve(curves)
            ax.plot(x, m, color=color(a), lw=2, label=f"{TABLE1_COLUMNS[a]} ({len(curves)} seeds)")
            ax.fill_between(x, m - s, m + s, color=color(a), alpha=0.15)
            ax.axhline(paper[paper_task_name(task)][a][0], color=color(a), ls="--", lw=1)
        ax.set_title(task)
        ax.set_xlabel("updates")
        ax.set_ylabel("normalised score")
        ax.legend(fontsize=LEGEND)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    fig.legend(handles=[plotting.proxy("mean over seeds (shaded: ± std)", color="grey", lw=2),
                        plotting.proxy("one seed", color="grey", alpha=0.25, lw=0.8),
                        plotting.proxy(f"the paper's final score ({fmt_updates(PAPER_UPDATES)} updates)", color="grey",
                                       ls="--", lw=1)],
               loc="lower center", ncol=3, fontsize=LEGEND)
    return plotting.save(fig, path, dpi=100, rect=(0, 0.8 / (4.2 * rows + 0.8), 1, 1))


def learning_curves_caption(runs: dict, paper_dir: Path = PAPER_DIR) -> str | None:
    """Per task, "paper: X | ours: Y" of the final Table 1 scores the panel ends at."""
    ours = table1_ours(runs)
    tasks = [t for t in TABLE1_TASKS if t in ours]
    if not tasks:
        return None
    paper = paper_table1(paper_dir)
    every = [r for t in tasks for rs in ours[t].values() for r in rs]
    parts = []
    for task in tasks:
        paper_text = ", ".join(f"{TABLE1_COLUMNS[a]} {fmt(paper[paper_task_name(task)][a][0])}" for a in ours[task])
        ours_text = ", ".join(f"{TABLE1_COLUMNS[a]} {fmt(mean_std(final_scores(rs))[0])}" for a, rs in ours[task].items())
        parts.append(f"{task}: " + plotting.paper_vs_ours(f"{paper_text} after {fmt_updates(PAPER_UPDATES)} updates",
                                                          f"{ours_text} at the end"))
    return ("Learning curves of the Table 1 runs: the normalised score at each evaluation against updates; per "
            "algorithm (colour) the mean over seeds (thick), ± one std (shaded) and each seed (faint); dashed: the "
            f"paper's final Table 1 score of the same algorithm. Runs: {describe_runs(every)}. Final mean scores: "
            + "; ".join(parts) + ".")


def fig3_figure(runs: dict, path: Path) -> Path | None:
    """Fig. 3: final score vs alpha (log x) and vs mu_Q on halfcheetah-medium, RP runs as a horizontal line."""
    alpha_rs, mu_rs = group_runs(runs, "fig3_alpha"), group_runs(runs, "fig3_mu")
    if not alpha_rs and not mu_rs:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    rp = [r for r in mu_rs if is_rp(setting(r, "mu_q"))]
    rp_mean = mean_std(final_scores(rp))[0] if final_scores(rp) else None
    for ax, rs, key, log in ((axes[0], alpha_rs, "alpha", True), (axes[1], mu_rs, "mu_q", False)):
        points = sorted(((float(v), g) for v, g in by_value(rs, key).items() if v is not None and not is_rp(v)),
                        key=lambda p: p[0])
        if points:
            xs = [p[0] for p in points]
            ms = [mean_std(final_scores(p[1])) for p in points]
            ax.errorbar(xs, [m[0] for m in ms], yerr=[m[1] for m in ms], marker="o", capsize=3, color="C5",
                        label=f"CVP-SAC (mean ± std, {max(len(p[1]) for p in points)} seeds)")
        if rp_mean is not None:
            ax.axhline(rp_mean, color="k", ls="--", label=f"RP ({len(final_scores(rp))} seeds)")
        if log:
            ax.set_xscale("log")
        ax.set_xlabel("alpha" if key == "alpha" else "mu_Q")
        ax.set_ylabel("final normalised score")
        ax.set_title(f"Fig. 3: score vs {ax.get_xlabel()}")
        ax.legend(fontsize=LEGEND)
    return save(fig, path)


def fig3_caption(runs: dict) -> str:
    alpha_rs, mu_rs = group_runs(runs, "fig3_alpha"), group_runs(runs, "fig3_mu")
    return ("Fig. 3 on halfcheetah-medium: CVP-SAC's final normalised score (mean ± std over seeds: the error bars) "
            "against alpha (left, log scale) and against mu_Q (right); dashed: the runs whose mu_Q is the reward "
            f"prior (RP). Runs: alpha sweep {describe_runs(alpha_rs)}; mu_Q sweep {describe_runs(mu_rs)}.")


#: the Q diagnostics Fig. 10 draws (row 3), with their legends: mean Q at the batch's data actions, the
#: largest Q at them, at the actor's sampled actions, and at the pseudo actions (logged since issue 19)
Q_SERIES = {"q1_mean": "mean Q1 at data actions", "q1_max": "max Q1 at data actions (one batch)",
            "q_policy_max": "max min-Q at the actor's actions", "q_pseudo_max": "max Q1 at the pseudo actions"}


#: Fig. 10's rows: (the series' y label, its title)
FIG10_ROWS = {"qf_loss": "critic loss", "ood_loss": "CVP (OOD) loss", "q": "Q", "score": "normalised score"}


def _alpha_claims(rs: list[dict]) -> dict[float, str]:
    """What App. H says of each alpha of a three-value sweep (Fig. 10): the claim engine's three checks
    (:func:`impls.experiments.d4rl_report_claims.alpha_diagnostics_parts`), named "alpha=<value> <what>"."""
    if len(alpha_groups(rs)) != 3:
        return {}
    parts = alpha_diagnostics_parts(rs)
    low, mid, high = parts["alphas"]
    # its checks come in the order lowest (diverges), highest (stable, scores lower), middle (in between)
    names = [name.split(" ", 1)[1] for name, *_ in parts["checks"]]
    return {low: names[0], high: names[1], mid: names[2]}


def _alpha_outcome(run: dict) -> str:
    """What happened in one Fig. 10 run: where it diverged, or its last max Q1 against supportable Q; its score."""
    if run.get("diverged"):
        text = f"diverged at {run['diverged'].get('step')}"
    else:
        text = "not diverged"
        if last_logged(run, "q1_max") is not None and run.get("supportable_q") is not None:
            text += f", last max Q1 {fmt(last_logged(run, 'q1_max'))} vs supportable {fmt(run['supportable_q'])}"
    return text + f", score {fmt(run.get('final_score'))}"


def _fig10_exemplars(rs: list[dict]) -> dict[float, dict]:
    """One exemplar run a column (alpha), the lowest seed, as the paper shows one run of each."""
    return {alpha: min(group, key=lambda r: r["seed"]) for alpha, group in sorted(alpha_groups(rs).items())}


def fig10_figure(rs: list[dict], path: Path) -> Path:
    """Fig. 10 (App. H): columns = alpha (one exemplar seed each: the lowest), rows = diagnostics."""
    plt = _plt()
    exemplars = _fig10_exemplars(rs)
    claims_by_alpha = _alpha_claims(rs)
    rows = list(FIG10_ROWS)
    fig, axes = plt.subplots(len(rows), len(exemplars), figsize=(4.0 * len(exemplars) + 3.4, 2.9 * len(rows) + 0.4),
                             squeeze=False)
    for j, (alpha, run) in enumerate(exemplars.items()):
        d = run.get("diagnostics", {})
        x = np.asarray(d.get("step", []), dtype=float)

        def series(key, d=d):
            return np.array([np.nan if v is None else v for v in d.get(key, [])], dtype=float)

        # each series its own colour in every column (a run without one shifts no other), so one legend a row serves
        for i, key in enumerate(("qf1_loss", "qf2_loss")):
            if key in d:
                axes[0, j].plot(x, series(key), color=f"C{i}", label=key)
        for i, key in enumerate(("reg1_loss", "reg2_loss")):
            if key in d:
                axes[1, j].plot(x, series(key), color=f"C{i}", label=key.replace("reg", "ood"))
        q_keys = [k for k in Q_SERIES if k in d]
        for k in q_keys:
            axes[2, j].plot(x, series(k), color=f"C{list(Q_SERIES).index(k)}", alpha=1.0 if k == "q1_mean" else 0.6,
                            label=Q_SERIES[k])
        if run.get("data_mean_return_to_go") is not None:
            axes[2, j].axhline(run["data_mean_return_to_go"], color="C0", ls=":", label="data's mean return-to-go")
        if run.get("supportable_q") is not None:
            axes[2, j].axhline(run["supportable_q"], color="k", ls="--", label="supportable Q")
            q = np.concatenate([series(k) for k in q_keys] or [np.zeros(1)])
            if np.isfinite(q).any() and np.nanmax(np.abs(q)) > 10 * abs(float(run["supportable_q"])):
                axes[2, j].set_yscale("symlog")  # a diverging Q would flatten the supportable line
        sx, sy = curve(run)
        axes[3, j].plot(sx, sy, marker="o", color="C5", label="normalised score")
        for i, name in enumerate(rows):
            ax = axes[i, j]
            if name in ("qf_loss", "ood_loss"):
                ys = [ln.get_ydata() for ln in ax.get_lines()]
                if ys and all(np.nanmin(y) > 0 for y in ys if np.isfinite(y).any()):
                    ax.set_yscale("log")  # losses span orders of magnitude when training diverges
            ax.set_xlabel("updates")
            ax.set_ylabel(FIG10_ROWS[name])
        title = f"alpha = {alpha:g}, seed {run['seed']}"
        if alpha in claims_by_alpha:
            title += "\n" + plotting.paper_vs_ours(claims_by_alpha[alpha], _alpha_outcome(run))
        axes[0, j].set_title(plotting.wrap(title, 44), fontsize=plotting.TITLE_PT)
    for i in range(len(rows)):                        # one legend a row, right of its last panel
        entries = {}
        for ax in axes[i]:
            for handle, label in zip(*ax.get_legend_handles_labels()):
                entries.setdefault(label, handle)
        axes[i, -1].legend(entries.values(), entries.keys(), fontsize=LEGEND, loc="center left",
                           bbox_to_anchor=(1.02, 0.5))
    return save(fig, path)


def fig10_caption(rs: list[dict], claim: dict) -> str:
    """Fig. 10's caption: its rows and columns, the runs, and per alpha "paper: X | ours: Y"."""
    exemplars = _fig10_exemplars(rs)
    claims_by_alpha = _alpha_claims(rs)
    text = (f"Fig. 10 (App. H), group `{claim['group']}` on {claim['task']}: one column per alpha, each one "
            "exemplar run (the lowest seed, as the paper shows one run of each); rows: the critic losses qf1/qf2, "
            "the CVP (OOD) losses, the Q diagnostics (mean and max Q1 at the data's actions, max Q at the actor's "
            "and at the pseudo actions, against the data's mean return-to-go, dotted, and supportable Q, dashed), "
            f"the normalised score. Runs: {describe_runs(rs)}.")
    if claims_by_alpha:
        text += " " + "; ".join(f"alpha = {alpha:g}: " + plotting.paper_vs_ours(claims_by_alpha[alpha], _alpha_outcome(run))
                                for alpha, run in exemplars.items()) + "."
    return text
