"""The GP report's figures, each drawn from the run files' arrays (matplotlib, headless), and their captions.

Figs. 2, 6, 7, 8a and 9 (Alg. 1: mountain car and the maze), Figs. 7e-h and 8b-d (the deep
agents), the deep rows over training, and naive TD3's diagnostics. Each ``figure_*`` writes one
PNG into ``out`` and returns its path, or None when the runs it draws do not exist; its
``caption_*`` says in words, from the same runs, what is plotted (how many seeds, runs and
updates), what each marker means, and "paper: X | ours: Y" for each claim a panel shows (the
paper's words from ``gp_claims.json``, ours from the run files). ``gp_report.FIGURES`` lists them in the
report's order.
"""

from __future__ import annotations

import math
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
    paper_td3,
    select_runs,
    sweep_runs,
    td3_diverged,
    td3_groups,
    td3_history,
)

_plt = plotting.pyplot
TITLE, LEGEND = plotting.TITLE_PT, plotting.LEGEND_PT

#: the mountain-car policy panels: arrows on an ARROW_GRID x ARROW_GRID grid of states, each the
#: change of state one step under the policy, ARROW_SCALE times longer (one step is tiny)
ARROW_GRID, ARROW_SCALE = 16, 10
#: the maze policy and rollout panels draw every ROLLOUT_EVERY-th start's rollout (75 would hide the arrows)
ROLLOUT_EVERY = 5
#: the figures' marks, one meaning each across the report
ROLLOUT = {"color": "tab:orange", "lw": 1.0}
DATA = {"color": "tab:red", "marker": ".", "ls": "none", "ms": 3}
GOAL_LINE = {"color": "tab:green", "ls": ":", "lw": 1.5}
DATASET_ACTION = {"color": "magenta", "marker": "o", "mfc": "none", "mew": 2, "ms": 8, "ls": "none"}
LEARNED_ACTION = "r"


def _save(fig, path: Path, rect=None) -> Path:
    return plotting.save(fig, path, dpi=110, rect=rect)


def _colorbar(fig, im, ax, label: str):
    cb = fig.colorbar(im, ax=ax, fraction=0.046)
    cb.set_label(label)
    return cb


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _n(n: int, what: str) -> str:
    """"1 seed", "3 seeds"."""
    return f"{n} {what}{'' if n == 1 else 's'}"


def _seed_counts(rs) -> str:
    return ", ".join(f"{r['reached_goal']}/{r['n_starts']}" for r in rs)


def _legend_cell(ax, handles, title=None):
    """An empty grid cell holding the figure's legend (the panels stay uncovered)."""
    ax.axis("off")
    ax.legend(handles=handles, loc="center", fontsize=LEGEND, title=title, title_fontsize=LEGEND, frameon=False)


def _unused_cells(axes, used: int):
    for ax in list(axes.flat)[used:]:
        ax.axis("off")


# --------------------------------------------------------------------------------------- Alg. 1

def _mc_axes(ax, title):
    from impls.envs import mountain_car as mc  # here, not at the top: impls.envs loads gymnasium (`envs` extra)

    ax.axvline(mc.GOAL_POSITION, **GOAL_LINE)
    ax.set_xlim(mc.MIN_POSITION, mc.MAX_POSITION)
    ax.set_ylim(-mc.MAX_SPEED, mc.MAX_SPEED)
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(title, fontsize=TITLE)


def _mc_legend_handles():
    from impls.envs import mountain_car as mc  # here, not at the top: impls.envs loads gymnasium (`envs` extra)

    return [plotting.arrow_proxy(f"policy: one step's change of state (×{ARROW_SCALE})", "k"),
            plotting.proxy("rollout from a start state", **ROLLOUT),
            plotting.proxy("dataset state", **DATA),
            plotting.proxy(f"goal: position ≥ {mc.GOAL_POSITION:g}", **GOAL_LINE)]


def _mc_policy_panel(ax, arrays, data_states, title):
    # here, not at the top: importing impls.envs registers its environments with gymnasium (the optional,
    # heavy `envs` extra), which only this panel's dynamics need
    from impls.envs import mountain_car as mc

    xs = np.linspace(mc.MIN_POSITION, mc.MAX_POSITION, ARROW_GRID)
    vs = np.linspace(-mc.MAX_SPEED, mc.MAX_SPEED, ARROW_GRID)
    grid = np.stack(np.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2)
    pm = arrays["policy_map"]
    # nearest entry of the stored policy map for the arrow grid
    span = mc.MAX_POSITION - mc.MIN_POSITION
    ix = np.clip(np.round((grid[:, 0] - mc.MIN_POSITION) / span * (pm.shape[0] - 1)).astype(int), 0, pm.shape[0] - 1)
    iv = np.clip(np.round((grid[:, 1] + mc.MAX_SPEED) / (2 * mc.MAX_SPEED) * (pm.shape[1] - 1)).astype(int), 0,
                 pm.shape[1] - 1)
    nxt, _, _ = mc.step_dynamics(grid, pm[ix, iv].reshape(-1, 1))
    d = nxt - grid
    ax.quiver(grid[:, 0], grid[:, 1], d[:, 0] * ARROW_SCALE, d[:, 1] * ARROW_SCALE, angles="xy", scale_units="xy",
              scale=1, width=0.003, color="k")
    states, lengths = arrays["rollout_states"], arrays["rollout_lengths"]
    for i in range(len(lengths)):
        tr = states[i, : int(lengths[i]) + 1]
        ax.plot(tr[:, 0], tr[:, 1], **ROLLOUT)
    if data_states is not None:
        ax.plot(data_states[:, 0], data_states[:, 1], **DATA)
    _mc_axes(ax, title)


def _heat(ax, fig, xs, ys, values, title, data_states=None, cmap="viridis", extent_axes=None, label=""):
    im = ax.pcolormesh(xs, ys, values.T, shading="auto", cmap=cmap)
    _colorbar(fig, im, ax, label)
    if data_states is not None:
        ax.plot(data_states[:, 0], data_states[:, 1], **DATA)
    ax.set_title(title, fontsize=TITLE)
    if extent_axes:
        extent_axes(ax)


def _reach_claim(cid: str, r: dict) -> str:
    """"paper: X | ours: Y" of a starts-reaching-the-goal claim (X: a count of 15, or the paper's words)."""
    paper = paper_claim(cid)["paper"]
    return plotting.paper_vs_ours(f"{paper}/{r['n_starts']}" if isinstance(paper, int) else paper,
                                  f"{r['reached_goal']}/{r['n_starts']}")


def _mc_fig2_runs(runs, mc):
    cvp = select_runs(runs, kind="mc_cvp", kappa=1.0, framework="torch", maps=True, **main_params(mc))
    cvp_all = select_runs(runs, kind="mc_cvp", kappa=1.0, **main_params(mc))
    td3 = paper_td3(select_runs(runs, kind="mc_td3", **main_params(mc)))
    return cvp, [r for r in cvp_all if r["params"].get("actor_init", "random") == "random"], td3


def figure_mountain_car(runs, out: Path, mc: dict) -> Path | None:
    cvp, _, td3 = _mc_fig2_runs(runs, mc)
    if not cvp:
        return None
    plt = _plt()
    a = load_arrays(cvp[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 9.5))
    _mc_policy_panel(axes[0, 0], a, a["dataset_states"],
                     f"(a) CVP (Alg. 1) policy: starts reaching the goal\n{_reach_claim('mc_cvp_success', cvp[0])}")
    if td3:
        t = load_arrays(td3[0])
        _mc_policy_panel(axes[0, 1], t, a["dataset_states"],
                         f"(b) naive TD3 policy: starts reaching the goal\n{_reach_claim('mc_td3_success', td3[0])}")
    else:
        axes[0, 1].axis("off")
    _heat(axes[1, 0], fig, a["map_x"], a["map_v"], a["value_map"], "(c) posterior value E[Q(s, π(s)) | D]",
          a["dataset_states"], extent_axes=lambda ax: _mc_axes(ax, ax.get_title()), label="E[Q(s, π(s)) | D]")
    _heat(axes[1, 1], fig, a["map_x"], a["map_v"], a["std_map"], "(d) posterior std", a["dataset_states"],
          cmap="magma", extent_axes=lambda ax: _mc_axes(ax, ax.get_title()), label="std[Q(s, π(s)) | D]")
    fig.suptitle(f"Mountain car (Fig. 2), seed {cvp[0]['seed']}, {cvp[0]['config']['steps']} Alg. 1 steps, "
                 f"{mc['expert']} expert, {mc['actor_input']} actor inputs", fontsize=11)
    fig.legend(handles=_mc_legend_handles(), loc="lower center", ncol=2, fontsize=LEGEND)
    return _save(fig, out / "fig2_mountain_car.png", rect=(0, 0.07, 1, 1))


def caption_mountain_car(runs, mc: dict) -> str | None:
    cvp, cvp_seeds, td3 = _mc_fig2_runs(runs, mc)
    if not cvp:
        return None
    r, a = cvp[0], load_arrays(cvp[0])
    text = (f"Mountain car (Fig. 2) under our configuration ({mc['expert']} expert, {mc['actor_input']} actor "
            f"inputs, κ = 1), seed {r['seed']} after {r['config']['steps']} Alg. 1 steps. (a, b) Black arrows: "
            f"the change of state one step under the policy, ×{ARROW_SCALE}, on a {ARROW_GRID}×{ARROW_GRID} grid; "
            f"orange lines: rollouts from the {r['n_starts']} uniformly spaced start states; red dots: the "
            f"{len(a['dataset_states'])} dataset states ({r['config']['n_trajectories']} expert trajectories); "
            "green dotted line: the goal. (c) The posterior mean of Q(s, π(s)) and (d) its standard deviation on a "
            f"grid of {len(a['map_x'])}×{len(a['map_v'])} states. (a) CVP: {_reach_claim('mc_cvp_success', r)} "
            f"(all {_n(len(cvp_seeds), 'run')} of this configuration: {_seed_counts(cvp_seeds)}).")
    if td3:
        t = td3[0]
        text += (f" (b) Naive TD3 with App. D's settings, seed {t['seed']} after {t['params']['steps']} full-batch "
                 f"updates on the same data: {_reach_claim('mc_td3_success', t)} (all {_n(len(td3), 'seed')}: "
                 f"{_seed_counts(td3)}).")
    else:
        text += " (b) Naive TD3: no run file (profile full runs it)."
    return text + " The paper-literal raw actor inputs: see the claims table."


def _sweep_map_runs(runs, mc):
    return sorted([r for r in select_runs(runs, kind="mc_cvp", framework="torch", maps=True, **main_params(mc))
                   if r["params"]["kappa"] in (0.2, 1.0, 6.0) and r["seed"] == 0], key=lambda r: r["params"]["kappa"])


def _sweep_inputs(mc):
    return [mc["actor_input"]] + [a for a in mc.get("full", {}).get("sweep_actor_inputs", []) if a != mc["actor_input"]]


def _paper_sweep_count(kappa: float):
    return paper_claim("mc_sweep")["paper"].get(f"{kappa:g}")


def figure_sweep(runs, out: Path, mc: dict) -> Path | None:
    plt = _plt()
    kappas = mc["sweep_kappas"]
    with_maps = _sweep_map_runs(runs, mc)
    n_panels = len(with_maps) + 1
    rows = math.ceil(n_panels / 2)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 4.4 * rows), squeeze=False)
    for ax, r in zip(axes.flat, with_maps):
        a = load_arrays(r)
        k = r["params"]["kappa"]
        title = f"κ = {k:g}, seed {r['seed']}: posterior value"
        if _paper_sweep_count(k) is not None:
            title += "\n" + plotting.paper_vs_ours(f"{_paper_sweep_count(k)}/{r['n_starts']}",
                                                   f"{r['reached_goal']}/{r['n_starts']} reach the goal")
        _heat(ax, fig, a["map_x"], a["map_v"], a["value_map"], title, a["dataset_states"],
              extent_axes=lambda ax: _mc_axes(ax, ax.get_title()), label="E[Q(s, π(s)) | D]")
    ax = list(axes.flat)[len(with_maps)]
    paper = paper_claim("mc_sweep")["paper"]
    ks = [float(k) for k in kappas]
    n_starts = None
    for i, (actor_input, colour) in enumerate(zip(_sweep_inputs(mc), ("tab:blue", "tab:orange", "tab:green"))):
        per_k = [sweep_runs(runs, mc, k, actor_input) for k in ks]
        if not any(per_k):
            continue
        n_starts = next(rs[0]["n_starts"] for rs in per_k if rs)
        # every seed as a point, spread a little sideways (in log κ) so that equal counts stay visible
        for j, (k, rs) in enumerate(zip(ks, per_k)):
            offsets = (np.arange(len(rs)) - (len(rs) - 1) / 2) * 0.025 + (i - 0.5) * 0.06
            ax.plot(k * 10 ** offsets, [r["reached_goal"] for r in rs], "o", color=colour, ms=3.5, alpha=0.8,
                    label=f"ours, {actor_input} inputs: each seed" if j == 0 else None)
        ax.plot(ks, [np.mean([r["reached_goal"] for r in rs]) if rs else np.nan for rs in per_k], "-", color=colour,
                label=f"ours, {actor_input} inputs: mean over seeds")
    ax.plot([float(k) for k in paper], list(paper.values()), "ks--", label="paper (one run)")
    from matplotlib.ticker import NullFormatter  # matplotlib (optional, heavy) loads only when a figure is drawn

    ax.set_xscale("log")
    ax.set_xticks(ks)
    ax.set_xticklabels([f"{k:g}" for k in ks], rotation=60)     # 0.2 and 0.25 (5 and 6) sit close
    ax.xaxis.set_minor_formatter(NullFormatter())
    l1, l2 = mc["lengthscales"][:2]
    ax.set_xlabel(f"κ (lengthscales {l1:g}κ, {l2:g}κ)")
    n_starts = n_starts or max(paper.values())
    ax.set_ylabel(f"starts reaching the goal (of {n_starts})")
    ax.set_ylim(-0.5, n_starts + 0.5)
    ax.legend(fontsize=LEGEND, loc="center right")
    ax.set_title("Lengthscale sweep (Fig. 6 / App. D)", fontsize=TITLE)
    _unused_cells(axes, n_panels)
    fig.legend(handles=_mc_legend_handles()[2:], loc="lower center", ncol=2, fontsize=LEGEND)
    return _save(fig, out / "fig6_lengthscale_sweep.png", rect=(0, 0.04, 1, 1))


def caption_sweep(runs, mc: dict) -> str:
    with_maps = _sweep_map_runs(runs, mc)
    paper = paper_claim("mc_sweep")["paper"]
    l1, l2 = mc["lengthscales"][:2]
    parts = []
    for actor_input in _sweep_inputs(mc):
        per_k = {float(k): sweep_runs(runs, mc, k, actor_input) for k in mc["sweep_kappas"]}
        if any(per_k.values()):
            seeds = sorted({len(rs) for rs in per_k.values() if rs})
            parts.append(f"{actor_input} inputs ({'/'.join(map(str, seeds))} seeds a κ): " + ", ".join(
                f"κ = {k:g}: {np.mean([r['reached_goal'] for r in rs]):.1f}" for k, rs in per_k.items() if rs))
    text = (f"Lengthscale sweep (Fig. 6 / App. D): Alg. 1 with lengthscales ({l1:g}κ, {l2:g}κ) for position and "
            f"velocity, {mc['expert']} expert, every run {mc['steps']} Alg. 1 steps. ")
    if with_maps:
        kappas = ", ".join(f"{r['params']['kappa']:g}" for r in with_maps)
        text += (f"The value maps: the posterior mean of Q(s, π(s)) at κ = {kappas} ({mc['actor_input']} actor "
                 "inputs, seed 0); red dots: the dataset states; green dotted line: the goal. ")
    text += ("The last panel: starts reaching the goal against κ, each seed a dot (spread sideways so that equal "
             "counts stay visible), the mean over seeds a line, the paper's single run black squares. "
             + plotting.paper_vs_ours(", ".join(f"κ = {k}: {v}" for k, v in paper.items()),
                                      ("mean starts reaching the goal, " + "; ".join(parts)) if parts else "not run")
             + ".")
    return text


def _maze_axes(ax):
    from matplotlib.patches import Rectangle  # matplotlib (optional, heavy) loads only when a figure is drawn

    from impls.envs import maze  # here, not at the top: impls.envs loads gymnasium (the optional `envs` extra)

    for (x_lo, x_hi, y_lo, y_hi), style in ((maze.GOAL_BOX, _GOAL_BOX), (maze.STRIP_BOX, _STRIP_BOX)):
        ax.add_patch(Rectangle((x_lo, y_lo), x_hi - x_lo, y_hi - y_lo, fill=False, **style))
    ax.set_xlim(-0.5, 3.5)
    ax.set_ylim(-0.5, 2.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


_GOAL_BOX = {"ec": "gold", "lw": 1.5}
_STRIP_BOX = {"ec": "tab:blue", "lw": 1.0}


def _maze_legend_handles(policy_colour="k", hanging=False):
    from matplotlib.patches import Patch  # matplotlib (optional, heavy) loads only when a figure is drawn

    handles = [plotting.arrow_proxy("policy's action π(s)", policy_colour),
               plotting.proxy(f"rollout (every {ROLLOUT_EVERY}th start)", **ROLLOUT),
               plotting.proxy("dataset state", **DATA),
               Patch(fill=False, label="goal square (reward 1)", ec=_GOAL_BOX["ec"], lw=_GOAL_BOX["lw"]),
               Patch(fill=False, label="strip above it (with the goal: the data's support)", ec=_STRIP_BOX["ec"],
                     lw=_STRIP_BOX["lw"])]
    if hanging:
        handles.append(plotting.proxy("hanging state (next state outside the support)", **_HANGING))
    return handles


_HANGING = {"color": "cyan", "marker": "x", "ls": "none", "ms": 4}


def _maze_runs(runs, dataset):
    return select_runs(runs, kind="maze_cvp", dataset=dataset, framework="torch", seed=0)


def _maze_claims(r) -> str:
    return plotting.paper_vs_ours(
        f"reaches the goal: {paper_claim('maze_goal')['paper']}; steps in support: {paper_claim('maze_support')['paper']}",
        f"{r['reached_goal']}/{r['n_starts']} starts reach it; {_pct(r['support_fraction_mean'])} of steps in support")


def _hanging_claim(r) -> str:
    return plotting.paper_vs_ours(f"std ≈ {paper_claim('maze_hanging_ratio')['paper']} × prior std",
                                  f"{r['hanging_std_ratio_mean']:.2f} × (mean over {r['hanging_n']} hanging states)")


def figure_maze(runs, out: Path, dataset: str, name: str, fig_no: str) -> Path | None:
    rs = _maze_runs(runs, dataset)
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], load_arrays(rs[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 9.5))
    ax = axes[0, 0]
    pm = a["policy_map"]
    step = max(1, pm.shape[0] // 20)
    X, Y = np.meshgrid(a["map_x"][::step], a["map_y"][::step], indexing="ij")
    P = pm[::step, ::step]
    ax.quiver(X, Y, P[..., 0], P[..., 1], angles="xy", scale_units="xy", scale=4, width=0.003, color="k")
    states, lengths = a["rollout_states"], a["rollout_lengths"]
    for i in range(0, len(lengths), ROLLOUT_EVERY):
        tr = states[i, : int(lengths[i]) + 1]
        ax.plot(tr[:, 0], tr[:, 1], **ROLLOUT)
    ds = a["dataset_states"]
    ax.plot(ds[:, 0], ds[:, 1], **DATA)
    _maze_axes(ax)
    ax.set_title(plotting.wrap(f"({fig_no}b) policy and rollouts\n{_maze_claims(r)}", 58), fontsize=TITLE)
    _heat(axes[0, 1], fig, a["map_x"], a["map_y"], a["value_map"], f"({fig_no}c) posterior value", ds,
          extent_axes=_maze_axes, label="E[Q(s, π(s)) | D]")
    hanging = "hanging_states" in a
    std_title = f"({fig_no}d) posterior std" + (f"\n{plotting.wrap(_hanging_claim(r), 58)}" if hanging else "")
    _heat(axes[1, 0], fig, a["map_x"], a["map_y"], a["std_map"], std_title, ds, cmap="magma", extent_axes=_maze_axes,
          label="std[Q(s, π(s)) | D]")
    if hanging:
        axes[1, 0].plot(a["hanging_states"][:, 0], a["hanging_states"][:, 1], **_HANGING)
    _legend_cell(axes[1, 1], _maze_legend_handles(hanging=hanging))
    fig.suptitle(f"Continuous maze, {dataset} dataset ({r['n_transitions']} transitions), seed {r['seed']}, "
                 f"{r['config']['steps']} Alg. 1 steps (Fig. {fig_no})", fontsize=11)
    return _save(fig, out / name)


def caption_maze(runs, dataset: str, fig_no: str) -> str | None:
    rs = _maze_runs(runs, dataset)
    if not rs:
        return None
    r = rs[0]
    every = select_runs(runs, kind="maze_cvp", dataset=dataset)
    text = (f"Continuous maze (App. F, Fig. {fig_no}), the {dataset} dataset of {r['n_transitions']} transitions, "
            f"Alg. 1 seed {r['seed']} after {r['config']['steps']} steps. ({fig_no}b) Black arrows: the policy's "
            f"action on a grid; orange lines: rollouts from every {ROLLOUT_EVERY}th of the {r['n_starts']} data states "
            "above the goal; red dots: the dataset states; gold square: the goal; blue outline: the strip above it "
            f"(the two make the data's support). ({fig_no}c, {fig_no}d) The posterior mean of Q(s, π(s)) and its "
            f"standard deviation. ({fig_no}b) {_maze_claims(r)} (all {_n(len(every), 'run')} of this dataset: "
            f"{_seed_counts(every)} reach the goal).")
    if "hanging_n" in r:
        text += (f" ({fig_no}d) Cyan crosses: the {r['hanging_n']} hanging states (next states outside the support "
                 f"that do not end the episode); {_hanging_claim(r)} (range {r['hanging_std_ratio_min']:.2f} to "
                 f"{r['hanging_std_ratio_max']:.2f}).")
    return text


def _probe_title(r) -> str:
    return "Q(({:g}, {:g}), a)".format(*r["probe_state"])


def _action_claim(r, paper: str) -> str:
    return plotting.paper_vs_ours(paper, "learned ({:.2f}, {:.2f})".format(*r["probe_learned_action"]))


def _action_legend_handles(r):
    return [plotting.arrow_proxy("learned action π(s) (an arrow from 0)", LEARNED_ACTION),
            plotting.proxy("dataset action ({:g}, {:g})".format(*r["probe_dataset_action"]), **DATASET_ACTION)]


def _action_panel(ax, fig, r, a, title):
    acts = a["action_axis"]
    im = ax.pcolormesh(acts, acts, a["action_value_map"].T, shading="auto")
    _colorbar(fig, im, ax, _probe_title(r))
    ax.annotate("", xy=r["probe_learned_action"], xytext=(0, 0),
                arrowprops=dict(color=LEARNED_ACTION, width=1.5, headwidth=6))
    ax.plot(*r["probe_dataset_action"], **DATASET_ACTION)
    ax.set_xlabel("action x")
    ax.set_ylabel("action y")
    ax.set_title(title, fontsize=TITLE)


def figure_action_values(runs, out: Path) -> Path | None:
    rs = _maze_runs(runs, "goal_directed")
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], load_arrays(rs[0])
    fig, ax = plt.subplots(figsize=(6.2, 5.6))
    _action_panel(ax, fig, r, a, plotting.wrap(f"(8a) posterior {_probe_title(r)} over actions a\n"
                                               f"{_action_claim(r, paper_claim('maze_action_value')['paper'])}", 48))
    ax.legend(handles=_action_legend_handles(r), fontsize=LEGEND, loc="upper right")
    return _save(fig, out / "fig8a_action_values.png")


def caption_action_values(runs) -> str | None:
    rs = _maze_runs(runs, "goal_directed")
    if not rs:
        return None
    r = rs[0]
    every = select_runs(runs, kind="maze_cvp", dataset="goal_directed")
    return (f"Fig. 8a: the posterior mean {_probe_title(r)} over the action square at the dataset state "
            "({:g}, {:g}) (goal-directed data, Alg. 1 seed {}, {} steps); red arrow: the learned action, "
            "magenta circle: the dataset's action there. ".format(*r["probe_state"], r["seed"], r["config"]["steps"])
            + _action_claim(r, paper_claim("maze_action_value")["paper"])
            + f" (all {_n(len(every), 'run')}: " + ", ".join("({:.2f}, {:.2f})".format(*x["probe_learned_action"])
                                                       for x in every) + ").")


# ----------------------------------------------------------------------- Alg. 2 agents (App. F)

def _deep_paper(algorithm: str) -> str:
    """The paper's outcome of a deep row, in words: CVP agents reach the goal, naive ones do not ("yes / no")."""
    paper_cvp, paper_naive = (x.strip() for x in paper_claim("maze_deep_agents")["paper"].split("/"))
    reaches = paper_cvp if algorithm.startswith("cvp") else paper_naive
    return "reaches the goal" if reaches == "yes" else "does not reach the goal"


def _deep_ours(r) -> str:
    return (f"{r['reached_goal']}/{r['n_starts']} reach it, {_pct(r['support_fraction_mean'])} of steps in support"
            + ("; diverged" if r.get("diverged") else ""))


def _deep_seed0(runs, algorithms):
    panels = [(alg, [r for r in select_runs(runs, kind="maze_deep", algorithm=alg, seed=0)
                     if not r["params"].get("variant")]) for alg in algorithms]
    return [(alg, rs[0]) for alg, rs in panels if rs]


def figure_maze_deep(runs, out: Path) -> Path | None:
    """Figs. 7e-h: policy (arrows), rollouts from every fifth start and min_i Q_i(s, π(s)) of each deep agent."""
    panels = _deep_seed0(runs, DEEP_LABELS)
    if not panels:
        return None
    plt = _plt()
    rows = math.ceil(len(panels) / 2)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 4.6 * rows + 0.9), squeeze=False)
    for ax, (alg, r) in zip(axes.flat, panels):
        a = load_arrays(r)
        im = ax.pcolormesh(a["map_x"], a["map_y"], a["value_map"].T, shading="auto", cmap="viridis")
        _colorbar(fig, im, ax, "min_i Q_i(s, π(s))")
        pm = a["policy_map"]
        step = max(1, pm.shape[0] // 16)
        X, Y = np.meshgrid(a["map_x"][::step], a["map_y"][::step], indexing="ij")
        P = pm[::step, ::step]
        ax.quiver(X, Y, P[..., 0], P[..., 1], angles="xy", scale_units="xy", scale=4, width=0.004, color="w")
        states, lengths = a["rollout_states"], a["rollout_lengths"]
        for i in range(0, len(lengths), ROLLOUT_EVERY):
            tr = states[i, : int(lengths[i]) + 1]
            ax.plot(tr[:, 0], tr[:, 1], **ROLLOUT)
        ds = a["dataset_states"]
        ax.plot(ds[:, 0], ds[:, 1], **DATA)
        _maze_axes(ax)
        fig_no, label = DEEP_LABELS[alg]
        ax.set_title(plotting.wrap(f"({fig_no}) {label}, seed {r['seed']}\n"
                                   f"{plotting.paper_vs_ours(_deep_paper(alg), _deep_ours(r))}", 54), fontsize=TITLE)
    _unused_cells(axes, len(panels))
    fig.suptitle(f"Continuous maze, goal-directed data, Alg. 2 agents after {panels[0][1]['steps']} updates",
                 fontsize=11)
    # white arrows (drawn on the value map) need a dark legend background to show
    fig.legend(handles=_maze_legend_handles(policy_colour="w"), loc="lower center", ncol=2, fontsize=LEGEND,
               facecolor="0.55", framealpha=1.0)
    return _save(fig, out / "fig7eh_maze_deep.png", rect=(0, 0.1, 1, 1))


def caption_maze_deep(runs) -> str | None:
    panels = _deep_seed0(runs, DEEP_LABELS)
    if not panels:
        return None
    parts = []
    for alg, r in panels:
        fig_no, label = DEEP_LABELS[alg]
        seeds = deep_main(runs, alg)
        parts.append(f"({fig_no}) {label}: {plotting.paper_vs_ours(_deep_paper(alg), _deep_ours(r))} "
                     f"(all {_n(len(seeds), 'seed')}: {_seed_counts(seeds)})")
    return (f"Figs. 7e–h: the Alg. 2 agents and their naive counterparts with the paper's stated settings, trained "
            f"{panels[0][1]['steps']} updates on the goal-directed maze data, seed 0 each. Colour: min_i Q_i(s, π(s)); "
            f"white arrows: the deterministic policy's action; orange lines: rollouts from every {ROLLOUT_EVERY}th of "
            f"the {panels[0][1]['n_starts']} data states above the goal; red dots: the dataset states; gold square: "
            "the goal; blue outline: the strip above it. " + "; ".join(parts) + ".")


def _deep_probe_paper(algorithm: str) -> str:
    return paper_claim("maze_action_value")["paper"] if algorithm.startswith("cvp") else "an unsupported action"


def figure_action_values_deep(runs, out: Path) -> Path | None:
    """Figs. 8b-d: min_i Q_i((2.5, 1.1), a) over the action square for CVP-SAC, CVP-TD3 and naive TD3."""
    panels = _deep_seed0(runs, ("cvp_sac", "cvp_td3", "td3"))
    if not panels:
        return None
    plt = _plt()
    rows = math.ceil((len(panels) + 1) / 2)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 5.0 * rows), squeeze=False)
    for ax, (alg, r), letter in zip(axes.flat, panels, "bcd"):
        a = load_arrays(r)
        _action_panel(ax, fig, r, a, plotting.wrap(
            f"(8{letter}) {DEEP_LABELS[alg][1]}, seed {r['seed']}: min_i {_probe_title(r)}\n"
            f"{_action_claim(r, _deep_probe_paper(alg))}", 50))
    _legend_cell(list(axes.flat)[len(panels)], _action_legend_handles(panels[0][1]))
    _unused_cells(axes, len(panels) + 1)
    return _save(fig, out / "fig8bd_action_values_deep.png")


def caption_action_values_deep(runs) -> str | None:
    panels = _deep_seed0(runs, ("cvp_sac", "cvp_td3", "td3"))
    if not panels:
        return None
    r0 = panels[0][1]
    return (f"Figs. 8b–d: min_i Q_i(s, a) over the action square at the dataset state ({r0['probe_state'][0]:g}, "
            f"{r0['probe_state'][1]:g}), seed 0 of each deep agent after {r0['steps']} updates (the paper's stated "
            "settings); red arrow: the learned action; magenta circle: the dataset's action there. "
            + "; ".join(f"(8{letter}) {DEEP_LABELS[alg][1]}: {_action_claim(r, _deep_probe_paper(alg))}"
                        for (alg, r), letter in zip(panels, "bcd")) + ".")


def _curve_panels(runs, maze):
    panels = [(alg, deep_main(runs, alg), deep_our_configuration(runs, maze, alg)[1]) for alg in DEEP_LABELS]
    return [p for p in panels if any("evals" in r for r in p[1] + p[2])]


def figure_maze_deep_curves(runs, out: Path, maze: dict) -> Path | None:
    """Reach and share of steps in support over training (every eval_every updates), each deep agent, each
    seed: the paper's stated settings solid, our configuration (SAC rows) dashed."""
    panels = _curve_panels(runs, maze)
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 2, figsize=(11, 3.1 * len(panels) + 1.2), squeeze=False, sharex=True)
    seeds, styles = set(), set()
    n_starts = next(r["n_starts"] for _, main, ours in panels for r in main + ours)
    for i, (alg, main, ours) in enumerate(panels):
        for rs, style in ((main, "-"), (ours, "--")):
            for r in rs:
                ev = r.get("evals") or []
                if not ev:
                    continue
                steps = [e["step"] for e in ev]
                seeds.add(r["seed"])
                styles.add(style)
                axes[i, 0].plot(steps, [e["reached_goal"] for e in ev], style, color=f"C{r['seed']}", marker=".")
                axes[i, 1].plot(steps, [e["support_fraction_mean"] for e in ev], style, color=f"C{r['seed']}",
                                marker=".")
        fig_no, label = DEEP_LABELS[alg]
        axes[i, 0].set_title(f"({fig_no}) {label}: starts reaching the goal", fontsize=TITLE)
        axes[i, 1].set_title(f"({fig_no}) {label}: share of steps in support", fontsize=TITLE)
        axes[i, 0].set_ylabel(f"reach the goal (of {n_starts})")
        axes[i, 1].set_ylabel("mean share in support")
        axes[i, 0].set_ylim(-0.05 * n_starts, 1.05 * n_starts)
        axes[i, 1].set_ylim(-0.05, 1.05)
        for ax in axes[i]:
            ax.set_xlabel("updates")
    handles = [plotting.proxy(f"seed {s}", color=f"C{s}", marker=".", ls="-") for s in sorted(seeds)]
    handles += [plotting.proxy(what, color="k", ls=style) for style, what in
                (("-", "the paper's stated settings"), ("--", "our configuration (the SAC rows)")) if style in styles]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=LEGEND)
    fig.suptitle(f"Deep maze rows over training: rollouts from the {n_starts} data states every "
                 f"{maze['deep']['common']['eval_every']} updates", fontsize=11)
    return _save(fig, out / "fig7eh_maze_deep_curves.png", rect=(0, 0.04, 1, 1))


def caption_maze_deep_curves(runs, maze: dict) -> str | None:
    panels = _curve_panels(runs, maze)
    if not panels:
        return None
    parts = []
    for alg, main, ours in panels:
        fig_no, label = DEEP_LABELS[alg]
        line = f"({fig_no}) {label}: {_n(len(main), 'seed')} with the paper's stated settings"
        if ours:
            line += f" and {len(ours)} with our configuration"
        last = [", ".join(f"{r['evals'][-1]['reached_goal']}/{r['n_starts']}" for r in rs if r.get("evals")) + f" ({what})"
                for rs, what in ((main, "the paper's stated settings"), (ours, "our configuration")) if rs]
        line += f", at the last evaluation {plotting.paper_vs_ours(_deep_paper(alg), '; '.join(last))}"
        parts.append(line)
    return ("The deep maze rows over training: every "
            f"{maze['deep']['common']['eval_every']} updates the deterministic policy is rolled out from the data states "
            "above the goal; left, how many reach the goal; right, the mean share of steps that depart from a state "
            "inside the data's support. Colour: the seed; solid: the paper's stated settings; dashed: our configuration of the SAC rows "
            "(the claims table's). " + "; ".join(parts) + ".")


# ------------------------------------------------------------------------------------ naive TD3

def _td3_groups(runs, mc):
    return [g for g in td3_groups(runs, mc) if g[2]]


def _td3_claim(runs, mc) -> str:
    base = next((rs for name, _, rs in _td3_groups(runs, mc) if name == "app_d"), [])
    return plotting.paper_vs_ours(f"the losses diverge: {paper_claim('mc_td3_diverges')['paper']}",
                                  f"{sum(td3_diverged(r) for r in base)} of {len(base)} App. D runs diverge")


def figure_td3(runs, out: Path, mc: dict) -> Path | None:
    """Naive TD3 over training: critic loss, mean |Q| at the data's actions and at the actor's, each run."""
    groups = _td3_groups(runs, mc)
    if not groups:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    panels = list(axes.flat)[:3]
    colours = ("k", "tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")
    handles, any_old = [], False
    for (name, changed, rs), colour in zip(groups, colours):
        handles.append(plotting.proxy((changed if name != "app_d" else "App. D settings") + f" ({_n(len(rs), 'seed')})",
                                      color=colour, ls="-"))
        for r in rs:
            h = td3_history(r)
            style = "-" if h["q_policy_is_abs_mean"] else ":"
            any_old |= style == ":"
            panels[0].plot(h["step"], h["critic_loss"], style, color=colour, lw=0.8)
            panels[1].plot(h["step"], h["q_data"], style, color=colour, lw=0.8)
            panels[2].plot(h["step"], h["q_policy"], style, color=colour, lw=0.8)
    panels[0].set_yscale("log")
    panels[0].set_title(plotting.wrap(f"critic loss MSE(Q1, y) + MSE(Q2, y)\n{_td3_claim(runs, mc)}", 54),
                        fontsize=TITLE)
    panels[0].set_ylabel("critic loss")
    panels[1].set_title("mean |Q1(s, a)| at the dataset's actions", fontsize=TITLE)
    panels[1].set_ylabel("mean |Q1(s, a)|")
    panels[2].set_title("mean |Q1(s, π(s))| at the actor's actions", fontsize=TITLE)
    panels[2].set_ylabel("mean |Q1(s, π(s))|")
    bound = {"color": "grey", "ls": "--", "lw": 0.8}
    for ax in panels[1:]:
        ax.axhline(Q_BOUND, **bound)
    for ax in panels:
        ax.set_xlabel("training step (full batch)")
    handles.append(plotting.proxy(f"the largest true value, {Q_BOUND:g}", **bound))
    if any_old:
        handles.append(plotting.proxy("a run logged before mean |Q| was (abs of mean Q)", color="k", ls=":"))
    _legend_cell(axes[1, 1], handles, title="one line per seed; setting changed")
    fig.suptitle("Naive TD3 on the mountain-car data (App. D)", fontsize=11)
    return _save(fig, out / "fig_td3_diagnostics.png")


def caption_td3(runs, mc: dict) -> str | None:
    groups = _td3_groups(runs, mc)
    if not groups:
        return None
    parts = [f"{'App. D settings' if name == 'app_d' else changed}: {_n(len(rs), 'seed')} × {rs[0]['params']['steps']} "
             "updates" for name, changed, rs in groups]
    return ("Naive TD3 on the mountain-car data (App. D; the deep TD3 agent, every update on the whole dataset), one "
            "line per seed and colour per setting (" + "; ".join(parts) + "): the critic loss, and mean |Q1| at the "
            f"dataset's actions and at the actor's; grey dashed: {Q_BOUND:g}, the largest true action value (rewards "
            "are 0 except 1 on reaching the goal, which ends the episode). " + _td3_claim(runs, mc) + ".")
