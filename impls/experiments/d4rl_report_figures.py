"""The D4RL report's figures, each drawn from the run files (matplotlib, headless).

The learning curves of Table 1's runs beside the paper's final scores, Fig. 3 (score against α
and μ_Q), Fig. 10 (App. H's diagnostics over training, one column per α) and the rliable
interval estimates. Each writes one PNG and returns its path (None when the runs it draws do not
exist); :func:`save` and :func:`color` are the figures' shared look (the long profile's width
check, :mod:`impls.experiments.d4rl_decisions`, uses them too).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from impls.experiments import plotting, stats
from impls.experiments.d4rl_report_runs import (
    PAPER_DIR,
    TABLE1_COLUMNS,
    TABLE1_TASKS,
    alpha_groups,
    by_value,
    final_scores,
    group_runs,
    is_rp,
    mean_std,
    paper_table1,
    paper_task_name,
    setting,
    table1_ours,
)

_plt = plotting.pyplot


def save(fig, path: Path) -> Path:
    return plotting.save(fig, path, dpi=100)


def color(algorithm: str):
    return {a: f"C{i}" for i, a in enumerate(TABLE1_COLUMNS)}.get(algorithm, "k")


def interval_plot(estimates, path: Path) -> Path:
    plt = _plt()
    algorithms = list(estimates)
    fig, axes = plt.subplots(1, len(stats.METRICS), figsize=(3.2 * len(stats.METRICS), 0.5 * len(algorithms) + 1.2))
    for ax, metric in zip(axes, stats.METRICS):
        for i, a in enumerate(algorithms):
            point, lo, hi = estimates[a][metric]
            ax.barh(i, hi - lo, left=lo, height=0.6, color=color(a), alpha=0.6)
            ax.plot([point, point], [i - 0.3, i + 0.3], color="k", lw=1.5)
        ax.set_yticks(range(len(algorithms)), [TABLE1_COLUMNS[a] for a in algorithms] if ax is axes[0] else [""] * len(algorithms))
        ax.set_title(metric)
        ax.set_xlabel("normalised score / 100")
    return save(fig, path)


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
    cols = min(3, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.3 * rows), squeeze=False)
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
        ax.plot([], [], color="grey", ls="--", lw=1, label="paper's final score (1M updates)")
        ax.set_title(task)
        ax.set_xlabel("updates")
        ax.set_ylabel("normalised score")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    return save(fig, path)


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
        ax.legend(fontsize=8)
    return save(fig, path)


#: the Q diagnostics Fig. 10 draws (row 3), with their legends: mean Q at the batch's data actions, the
#: largest Q at them, at the actor's sampled actions, and at the pseudo actions (logged since issue 19)
Q_SERIES = {"q1_mean": "mean Q1 at data actions", "q1_max": "max Q1 at data actions (one batch)",
            "q_policy_max": "max min-Q at the actor's actions", "q_pseudo_max": "max Q1 at the pseudo actions"}


def fig10_figure(rs: list[dict], path: Path) -> Path:
    """Fig. 10 (App. H): columns = alpha (one exemplar seed each: the lowest), rows = diagnostics."""
    plt = _plt()
    by_alpha = alpha_groups(rs)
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
        sx, sy = curve(run)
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
    return save(fig, path)
