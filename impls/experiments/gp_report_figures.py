"""The GP report's figures, each drawn from the run files' arrays (matplotlib, headless).

Figs. 2, 6, 7, 8a and 9 (Alg. 1: mountain car and the maze), Figs. 7e-h and 8b-d (the deep
agents), the deep rows over training, and naive TD3's diagnostics. Each ``figure_*`` writes one
PNG into ``out`` and returns its path, or None when the runs it draws do not exist.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from impls.experiments import plotting
from impls.experiments.gp_report_runs import (
    DEEP_LABELS,
    Q_BOUND,
    deep_main,
    deep_our_configuration,
    load_arrays,
    main_params,
    paper_claim,
    select_runs,
    sweep_runs,
    td3_groups,
    td3_history,
)

_plt = plotting.pyplot


def _save(fig, path: Path) -> Path:
    return plotting.save(fig, path, dpi=110)


def _mc_axes(ax, title):
    ax.axvline(0.45, color="r", ls=":", lw=1)
    ax.set_xlim(-1.2, 0.6)
    ax.set_ylim(-0.07, 0.07)
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(title, fontsize=9)


def _mc_policy_panel(ax, arrays, data_states, title):
    # here, not at the top: importing impls.envs registers its environments with gymnasium (the optional,
    # heavy `envs` extra), which only this panel's dynamics need
    from impls.envs import mountain_car as mc

    xs = np.linspace(-1.2, 0.6, 16)
    vs = np.linspace(-0.07, 0.07, 16)
    grid = np.stack(np.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2)
    pm = arrays["policy_map"]
    # nearest entry of the stored policy map for the arrow grid
    ix = np.clip(np.round((grid[:, 0] + 1.2) / 1.8 * (pm.shape[0] - 1)).astype(int), 0, pm.shape[0] - 1)
    iv = np.clip(np.round((grid[:, 1] + 0.07) / 0.14 * (pm.shape[1] - 1)).astype(int), 0, pm.shape[1] - 1)
    nxt, _, _ = mc.step_dynamics(grid, pm[ix, iv].reshape(-1, 1))
    d = nxt - grid
    ax.quiver(grid[:, 0], grid[:, 1], d[:, 0] * 10, d[:, 1] * 10, angles="xy", scale_units="xy", scale=1,
              width=0.003, color="k")
    states, lengths = arrays["rollout_states"], arrays["rollout_lengths"]
    for i in range(len(lengths)):
        tr = states[i, : int(lengths[i]) + 1]
        ax.plot(tr[:, 0], tr[:, 1], "r-", lw=0.8)
    if data_states is not None:
        ax.plot(data_states[:, 0], data_states[:, 1], ".", color="tab:red", ms=2)
    _mc_axes(ax, title)


def _heat(ax, fig, xs, ys, values, title, data_states=None, cmap="viridis", extent_axes=None):
    im = ax.pcolormesh(xs, ys, values.T, shading="auto", cmap=cmap)
    fig.colorbar(im, ax=ax, fraction=0.046)
    if data_states is not None:
        ax.plot(data_states[:, 0], data_states[:, 1], ".", color="tab:red", ms=2)
    ax.set_title(title, fontsize=9)
    if extent_axes:
        extent_axes(ax)


# --------------------------------------------------------------------------------------- Alg. 1

def figure_mountain_car(runs, out: Path, mc: dict) -> Path | None:
    cvp = select_runs(runs, kind="mc_cvp", kappa=1.0, framework="torch", maps=True, **main_params(mc))
    td3 = select_runs(runs, kind="mc_td3")
    if not cvp:
        return None
    plt = _plt()
    a = load_arrays(cvp[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    _mc_policy_panel(axes[0, 0], a, a["dataset_states"],
                     f"(a) CVP (Alg. 1) policy, {cvp[0]['reached_goal']}/{cvp[0]['n_starts']} starts reach the goal")
    if td3:
        t = load_arrays(td3[0])
        _mc_policy_panel(axes[0, 1], t, a["dataset_states"],
                         f"(b) naive TD3, {td3[0]['reached_goal']}/{td3[0]['n_starts']} starts reach the goal")
    _heat(axes[1, 0], fig, a["map_x"], a["map_v"], a["value_map"], "(c) posterior value E[Q(s, π(s)) | D]",
          a["dataset_states"], extent_axes=lambda ax: _mc_axes(ax, ax.get_title()))
    _heat(axes[1, 1], fig, a["map_x"], a["map_v"], a["std_map"], "(d) posterior std", a["dataset_states"],
          cmap="magma", extent_axes=lambda ax: _mc_axes(ax, ax.get_title()))
    fig.suptitle(f"Mountain car (Fig. 2), seed {cvp[0]['seed']}, {cvp[0]['config']['steps']} Alg. 1 steps, "
                 f"{mc['expert']} expert, {mc['actor_input']} actor inputs", fontsize=10)
    return _save(fig, out / "fig2_mountain_car.png")


def figure_sweep(runs, out: Path, mc: dict) -> Path | None:
    plt = _plt()
    kappas = mc["sweep_kappas"]
    with_maps = [r for r in select_runs(runs, kind="mc_cvp", framework="torch", maps=True, **main_params(mc))
                 if r["params"]["kappa"] in (0.2, 1.0, 6.0) and r["seed"] == 0]
    fig, axes = plt.subplots(1, len(with_maps) + 1, figsize=(4.2 * len(with_maps) + 6.0, 3.8),
                             gridspec_kw={"width_ratios": [1] * len(with_maps) + [1.45]})
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, sorted(with_maps, key=lambda r: r["params"]["kappa"])):
        a = load_arrays(r)
        _heat(ax, fig, a["map_x"], a["map_v"], a["value_map"],
              f"κ = {r['params']['kappa']:g}: value, {r['reached_goal']}/{r['n_starts']} reach goal",
              a["dataset_states"], extent_axes=lambda ax: _mc_axes(ax, ax.get_title()))
    ax = axes[-1]
    paper = paper_claim("mc_sweep")["paper"]
    ks = [float(k) for k in kappas]
    inputs = [mc["actor_input"]] + [a for a in mc.get("full", {}).get("sweep_actor_inputs", []) if a != mc["actor_input"]]
    for i, (actor_input, colour) in enumerate(zip(inputs, ("tab:blue", "tab:orange", "tab:green"))):
        per_k = [sweep_runs(runs, mc, k, actor_input) for k in ks]
        if not any(per_k):
            continue
        # every seed as a point, spread a little sideways (in log κ) so that equal counts stay visible
        for k, rs in zip(ks, per_k):
            offsets = (np.arange(len(rs)) - (len(rs) - 1) / 2) * 0.025 + (i - 0.5) * 0.06
            ax.plot(k * 10 ** offsets, [r["reached_goal"] for r in rs], "o", color=colour, ms=3.5, alpha=0.8)
        ax.plot(ks, [np.mean([r["reached_goal"] for r in rs]) if rs else np.nan for rs in per_k], "-", color=colour,
                label=f"ours, {actor_input} inputs: each seed (dots), mean (line)")
    ax.plot([float(k) for k in paper], list(paper.values()), "ks--", label="paper (one run)")
    from matplotlib.ticker import NullFormatter  # matplotlib (optional, heavy) loads only when a figure is drawn

    ax.set_xscale("log")
    ax.set_xticks(ks)
    ax.set_xticklabels([f"{k:g}" for k in ks], fontsize=7)
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("κ (lengthscales 0.02κ, 0.008κ)")
    ax.set_ylabel("starts reaching the goal (of 15)")
    ax.set_ylim(-0.5, 15.5)
    ax.legend(fontsize=7, loc="center right")
    ax.set_title("Lengthscale sweep (Fig. 6 / App. D)", fontsize=9)
    return _save(fig, out / "fig6_lengthscale_sweep.png")


def _maze_axes(ax):
    from matplotlib.patches import Rectangle  # matplotlib (optional, heavy) loads only when a figure is drawn

    ax.add_patch(Rectangle((2, 0), 1, 1, fill=False, ec="gold", lw=1.5))
    ax.add_patch(Rectangle((0, 1), 3, 1, fill=False, ec="tab:blue", lw=1))
    ax.set_xlim(-0.5, 3.5)
    ax.set_ylim(-0.5, 2.5)
    ax.set_aspect("equal")


def figure_maze(runs, out: Path, dataset: str, name: str, fig_no: str) -> Path | None:
    rs = select_runs(runs, kind="maze_cvp", dataset=dataset, framework="torch", seed=0)
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], load_arrays(rs[0])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    pm = a["policy_map"]
    step = max(1, pm.shape[0] // 20)
    X, Y = np.meshgrid(a["map_x"][::step], a["map_y"][::step], indexing="ij")
    P = pm[::step, ::step]
    ax.quiver(X, Y, P[..., 0], P[..., 1], angles="xy", scale_units="xy", scale=4, width=0.003)
    states, lengths = a["rollout_states"], a["rollout_lengths"]
    for i in range(0, len(lengths), 5):
        tr = states[i, : int(lengths[i]) + 1]
        ax.plot(tr[:, 0], tr[:, 1], "r-", lw=0.7)
    ds = a["dataset_states"]
    ax.plot(ds[:, 0], ds[:, 1], ".", color="tab:blue", ms=3)
    _maze_axes(ax)
    ax.set_title(f"({fig_no}b) policy; {r['reached_goal']}/{r['n_starts']} starts reach the goal, "
                 f"{100 * r['support_fraction_mean']:.0f}% of steps in support", fontsize=8)
    _heat(axes[1], fig, a["map_x"], a["map_y"], a["value_map"], f"({fig_no}c) posterior value", ds,
          extent_axes=_maze_axes)
    _heat(axes[2], fig, a["map_x"], a["map_y"], a["std_map"], f"({fig_no}d) posterior std", ds, cmap="magma",
          extent_axes=_maze_axes)
    if "hanging_states" in a:
        axes[2].plot(a["hanging_states"][:, 0], a["hanging_states"][:, 1], "x", color="cyan", ms=3)
    fig.suptitle(f"Continuous maze, {dataset} dataset ({r['n_transitions']} transitions), "
                 f"{r['config']['steps']} Alg. 1 steps (Fig. {fig_no})", fontsize=10)
    return _save(fig, out / name)


def figure_action_values(runs, out: Path) -> Path | None:
    rs = select_runs(runs, kind="maze_cvp", dataset="goal_directed", framework="torch", seed=0)
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], load_arrays(rs[0])
    fig, ax = plt.subplots(figsize=(5, 4.2))
    acts = a["action_axis"]
    im = ax.pcolormesh(acts, acts, a["action_value_map"].T, shading="auto")
    fig.colorbar(im, ax=ax)
    la = r["probe_learned_action"]
    ax.annotate("", xy=la, xytext=(0, 0), arrowprops=dict(color="r", width=1.5, headwidth=6))
    ax.plot(*r["probe_dataset_action"], "wo", ms=6, mfc="none", label="dataset action (0, -0.6)")
    ax.set_xlabel("action x")
    ax.set_ylabel("action y")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("(8a) posterior Q((2.5, 1.1), a); red: learned action", fontsize=9)
    return _save(fig, out / "fig8a_action_values.png")


# ----------------------------------------------------------------------- Alg. 2 agents (App. F)

def figure_maze_deep_curves(runs, out: Path, maze: dict) -> Path | None:
    """Reach and share of steps in support over training (every eval_every updates), each deep agent, each
    seed: the paper's stated settings solid, our configuration (SAC rows) dashed."""
    panels = [(alg, deep_main(runs, alg), deep_our_configuration(runs, maze, alg)[1]) for alg in DEEP_LABELS]
    panels = [p for p in panels if any("evals" in r for r in p[1] + p[2])]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 6.0), squeeze=False, sharey="row")
    for j, (alg, main, ours) in enumerate(panels):
        for rs, style, what in ((main, "-", "paper's stated settings"), (ours, "--", "our configuration")):
            for r in rs:
                ev = r.get("evals") or []
                if not ev:
                    continue
                steps = [e["step"] for e in ev]
                colour = f"C{r['seed']}"
                label = f"{what}, seed {r['seed']}"
                axes[0, j].plot(steps, [e["reached_goal"] for e in ev], style, color=colour, marker=".", label=label)
                axes[1, j].plot(steps, [e["support_fraction_mean"] for e in ev], style, color=colour, marker=".")
        fig_no, label = DEEP_LABELS[alg]
        axes[0, j].set_title(f"({fig_no}) {label}", fontsize=9)
        axes[1, j].set_xlabel("updates")
        axes[0, j].legend(fontsize=6)
    axes[0, 0].set_ylabel("starts reaching the goal (of 75)")
    axes[1, 0].set_ylabel("mean share of steps in support")
    fig.suptitle("Deep maze rows over training: rollouts from the 75 data states every "
                 f"{maze['deep']['common']['eval_every']} updates", fontsize=9)
    return _save(fig, out / "fig7eh_maze_deep_curves.png")


def figure_maze_deep(runs, out: Path) -> Path | None:
    """Figs. 7e-h: policy (arrows), rollouts from every fifth start and min_i Q_i(s, π(s)) of each deep agent."""
    panels = [(alg, [r for r in select_runs(runs, kind="maze_deep", algorithm=alg, seed=0) if not r["params"].get("variant")])
              for alg in DEEP_LABELS]
    panels = [(alg, rs[0]) for alg, rs in panels if rs]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (alg, r) in zip(axes[0], panels):
        a = load_arrays(r)
        im = ax.pcolormesh(a["map_x"], a["map_y"], a["value_map"].T, shading="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, fraction=0.046)
        pm = a["policy_map"]
        step = max(1, pm.shape[0] // 16)
        X, Y = np.meshgrid(a["map_x"][::step], a["map_y"][::step], indexing="ij")
        P = pm[::step, ::step]
        ax.quiver(X, Y, P[..., 0], P[..., 1], angles="xy", scale_units="xy", scale=4, width=0.004, color="w")
        states, lengths = a["rollout_states"], a["rollout_lengths"]
        for i in range(0, len(lengths), 5):
            tr = states[i, : int(lengths[i]) + 1]
            ax.plot(tr[:, 0], tr[:, 1], "r-", lw=0.7)
        ds = a["dataset_states"]
        ax.plot(ds[:, 0], ds[:, 1], ".", color="tab:blue", ms=2)
        _maze_axes(ax)
        fig_no, label = DEEP_LABELS[alg]
        ax.set_title(f"({fig_no}) {label}: {r['reached_goal']}/{r['n_starts']} reach goal, "
                     f"{100 * r['support_fraction_mean']:.0f}% in support", fontsize=8)
    fig.suptitle(f"Continuous maze, goal-directed data, Alg. 2 agents after {panels[0][1]['steps']} updates "
                 "(colour: min_i Q_i(s, π(s)))", fontsize=9)
    return _save(fig, out / "fig7eh_maze_deep.png")


def figure_action_values_deep(runs, out: Path) -> Path | None:
    """Figs. 8b-d: min_i Q_i((2.5, 1.1), a) over the action square for CVP-SAC, CVP-TD3 and naive TD3."""
    panels = [(alg, [r for r in select_runs(runs, kind="maze_deep", algorithm=alg, seed=0) if not r["params"].get("variant")])
              for alg in ("cvp_sac", "cvp_td3", "td3")]
    panels = [(alg, rs[0]) for alg, rs in panels if rs]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (alg, r), letter in zip(axes[0], panels, "bcd"):
        a = load_arrays(r)
        acts = a["action_axis"]
        im = ax.pcolormesh(acts, acts, a["action_value_map"].T, shading="auto")
        fig.colorbar(im, ax=ax, fraction=0.046)
        ax.annotate("", xy=r["probe_learned_action"], xytext=(0, 0), arrowprops=dict(color="r", width=1.5, headwidth=6))
        ax.plot(*r["probe_dataset_action"], "wo", ms=6, mfc="none")
        ax.set_title(f"(8{letter}) {DEEP_LABELS[alg][1]}: Q((2.5, 1.1), a); red: learned action", fontsize=8)
        ax.set_xlabel("action x")
        ax.set_ylabel("action y")
    return _save(fig, out / "fig8bd_action_values_deep.png")


# ------------------------------------------------------------------------------------ naive TD3

def figure_td3(runs, out: Path, mc: dict) -> Path | None:
    """Naive TD3 over training: critic loss, mean |Q| at the data's actions and at the actor's, each run."""
    groups = [g for g in td3_groups(runs, mc) if g[2]]
    if not groups:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.0))
    colours = ("k", "tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")
    for (name, changed, rs), colour in zip(groups, colours):
        for j, r in enumerate(rs):
            h = td3_history(r)
            label = (changed if name != "app_d" else "App. D settings") if j == 0 else None
            style = "-" if h["q_policy_is_abs_mean"] else ":"
            axes[0].plot(h["step"], h["critic_loss"], style, color=colour, lw=0.8, label=label)
            axes[1].plot(h["step"], h["q_data"], style, color=colour, lw=0.8)
            axes[2].plot(h["step"], h["q_policy"], style, color=colour, lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_title("critic loss MSE(Q1, y) + MSE(Q2, y)", fontsize=9)
    axes[1].set_title("mean |Q1(s, a)| at the dataset's actions", fontsize=9)
    axes[2].set_title("mean |Q1(s, π(s))| at the actor's actions", fontsize=9)
    for ax in axes[1:]:
        ax.axhline(Q_BOUND, color="grey", ls="--", lw=0.8)
    for ax in axes:
        ax.set_xlabel("training step (full batch)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Naive TD3 on the mountain-car data (App. D), one line per seed; dotted: a run logged before "
                 "mean |Q| was (abs of mean Q shown); dashed grey: the largest true value, 1", fontsize=9)
    return _save(fig, out / "fig_td3_diagnostics.png")
