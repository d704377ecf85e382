"""Figures and the claims table of the GP experiments, generated from the run files only.

Every number in ``README.md`` is read from ``runs/*.json`` (ours) or
``reports/paper/gp_claims.json`` (the paper's); nothing is typed in. The claims table is the
checks of ``configs/gp_claims.yaml`` (which runs, which thresholds: ours), each decided by a
rule of the claims engine (:mod:`impls.experiments.claims`) defined here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from impls import resources
from impls.common.provenance import versions_line
from impls.experiments import claims, plotting

PAPER_CLAIMS = resources.paper_file("gp_claims.json")   # shipped in the package (impls/paper/)


def load_runs(runs_dir: Path) -> dict[str, dict]:
    runs = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        record = json.loads(path.read_text())
        npz = path.with_suffix(".npz")
        record["_arrays"] = npz if npz.exists() else None
        runs[record["run_id"]] = record
    return runs


def _arrays(record) -> dict:
    with np.load(record["_arrays"]) as f:
        return {k: f[k] for k in f.files}


def _select(runs, **match) -> list[dict]:
    out = []
    for r in runs.values():
        if all((r.get(k) if k in r else r["params"].get(k)) == v for k, v in match.items()):
            out.append(r)
    return sorted(out, key=lambda r: (r["framework"], r["seed"]))


def _random_init(rs) -> list[dict]:
    """The runs whose actor started from mlp_init (not the BC warm start of the extended study)."""
    return [r for r in rs if r["params"].get("actor_init", "random") == "random"]


def _paper_td3(rs) -> list[dict]:
    """Naive TD3 runs with App. D's settings (not a sensitivity variant)."""
    return [r for r in rs if not r["params"].get("variant")]


def _fmt_counts(rs, key="reached_goal", of="n_starts") -> str:
    if not rs:
        return "not run"
    return ", ".join(f"{r[key]}/{r[of]}" for r in rs)


def _seeds_steps(rs, steps_key="steps") -> str:
    if not rs:
        return "—"
    fw = sorted({r["framework"] for r in rs})
    steps = rs[0]["params"].get("steps", rs[0]["config"].get(steps_key))
    return f"{len(rs)} seed{'s' if len(rs) != 1 else ''} ({', '.join(fw)}) × {steps} steps"


# ----------------------------------------------------------------------------- figures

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


def _main(mc: dict) -> dict:
    """The parameters of the main mountain-car configuration."""
    return {"expert": mc["expert"], "actor_input": mc["actor_input"]}


def figure_mountain_car(runs, out: Path, mc: dict) -> Path | None:
    cvp = _select(runs, kind="mc_cvp", kappa=1.0, framework="torch", maps=True, **_main(mc))
    td3 = _select(runs, kind="mc_td3")
    if not cvp:
        return None
    plt = _plt()
    a = _arrays(cvp[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    _mc_policy_panel(axes[0, 0], a, a["dataset_states"],
                     f"(a) CVP (Alg. 1) policy, {cvp[0]['reached_goal']}/{cvp[0]['n_starts']} starts reach the goal")
    if td3:
        t = _arrays(td3[0])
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
    with_maps = [r for r in _select(runs, kind="mc_cvp", framework="torch", maps=True, **_main(mc))
                 if r["params"]["kappa"] in (0.2, 1.0, 6.0) and r["seed"] == 0]
    fig, axes = plt.subplots(1, len(with_maps) + 1, figsize=(4.2 * len(with_maps) + 6.0, 3.8),
                             gridspec_kw={"width_ratios": [1] * len(with_maps) + [1.45]})
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, sorted(with_maps, key=lambda r: r["params"]["kappa"])):
        a = _arrays(r)
        _heat(ax, fig, a["map_x"], a["map_v"], a["value_map"],
              f"κ = {r['params']['kappa']:g}: value, {r['reached_goal']}/{r['n_starts']} reach goal",
              a["dataset_states"], extent_axes=lambda ax: _mc_axes(ax, ax.get_title()))
    ax = axes[-1]
    paper = _paper_claim("mc_sweep")["paper"]
    ks = [float(k) for k in kappas]
    inputs = [mc["actor_input"]] + [a for a in mc.get("full", {}).get("sweep_actor_inputs", []) if a != mc["actor_input"]]
    for i, (actor_input, colour) in enumerate(zip(inputs, ("tab:blue", "tab:orange", "tab:green"))):
        per_k = [_sweep_runs(runs, mc, k, actor_input) for k in ks]
        if not any(per_k):
            continue
        # every seed as a point, spread a little sideways (in log κ) so that equal counts stay visible
        for k, rs in zip(ks, per_k):
            offsets = (np.arange(len(rs)) - (len(rs) - 1) / 2) * 0.025 + (i - 0.5) * 0.06
            ax.plot(k * 10 ** offsets, [r["reached_goal"] for r in rs], "o", color=colour, ms=3.5, alpha=0.8)
        ax.plot(ks, [np.mean([r["reached_goal"] for r in rs]) if rs else np.nan for rs in per_k], "-", color=colour,
                label=f"ours, {actor_input} inputs: each seed (dots), mean (line)")
    ax.plot([float(k) for k in paper], list(paper.values()), "ks--", label="paper (one run)")
    from matplotlib.ticker import NullFormatter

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


def _sweep_runs(runs, mc, kappa: float, actor_input: str) -> list[dict]:
    """The sweep's torch runs (random actor init, the main expert) at one κ and input scaling."""
    return _random_init(_select(runs, kind="mc_cvp", kappa=float(kappa), framework="torch", expert=mc["expert"],
                                actor_input=actor_input))


def _maze_axes(ax):
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((2, 0), 1, 1, fill=False, ec="gold", lw=1.5))
    ax.add_patch(Rectangle((0, 1), 3, 1, fill=False, ec="tab:blue", lw=1))
    ax.set_xlim(-0.5, 3.5)
    ax.set_ylim(-0.5, 2.5)
    ax.set_aspect("equal")


def figure_maze(runs, out: Path, dataset: str, name: str, fig_no: str) -> Path | None:
    rs = _select(runs, kind="maze_cvp", dataset=dataset, framework="torch", seed=0)
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], _arrays(rs[0])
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
    rs = _select(runs, kind="maze_cvp", dataset="goal_directed", framework="torch", seed=0)
    if not rs:
        return None
    plt = _plt()
    r, a = rs[0], _arrays(rs[0])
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


# ------------------------------------------------------------------------------ report

def _paper_claim(cid: str) -> dict:
    claims = json.loads(PAPER_CLAIMS.read_text())["claims"]
    return next(c for c in claims if c["id"] == cid)


#: tolerances for torch vs jax (float64 both). The same actor through Eq. 3, and J over the
#: first 50 Adam steps, must agree to rounding. A full run is chaotic: the rounding control
#: (torch vs torch from weights perturbed by 1e-12) measures how far rounding alone moves the
#: learned values (its 95th percentile), and torch vs jax must stay within 3x that (plus 1e-6).
SAME_ACTOR_TOL = 1e-9
EARLY_OBJECTIVE_TOL = 1e-8
CONTROL_FACTOR = 3.0


def _agreement(runs, kind, **match) -> tuple[str, bool]:
    rs = [r for r in _select(runs, kind=kind, framework="jax", **match) if "agreement_with_torch" in r]
    if not rs:
        return "not run", False
    a = rs[0]["agreement_with_torch"]
    c = a["rounding_control"]
    learned_tol = CONTROL_FACTOR * c["learned_values_p95_abs"] + 1e-6
    ok = (a["same_actor_eq3_max_abs"] < SAME_ACTOR_TOL and a["objective_diff_first_50_steps"] < EARLY_OBJECTIVE_TOL
          and a["learned_values_p95_abs"] < learned_tol)

    def first(x):
        return x["objective_first_step_diff_gt_1e-8"] if x["objective_first_step_diff_gt_1e-8"] is not None else "never"

    text = (f"same actor through Eq. 3: max |Δ| = {a['same_actor_eq3_max_abs']:.1e} (tolerance {SAME_ACTOR_TOL:g}); "
            f"J over the first 50 steps: max |Δ| = {a['objective_diff_first_50_steps']:.1e} (tolerance {EARLY_OBJECTIVE_TOL:g}); "
            f"|ΔJ| first exceeds 1e-8 at step {first(a)} (rounding control: step {first(c)}); learned values at the "
            f"{a['n_values']} dataset states after training: median |Δ| = {a['learned_values_median_abs']:.1e}, "
            f"95th percentile {a['learned_values_p95_abs']:.1e}, max {a['learned_values_max_abs']:.1e}; rounding control "
            f"(torch vs torch, weights perturbed by {c['perturbation']:g}): median {c['learned_values_median_abs']:.1e}, "
            f"95th percentile {c['learned_values_p95_abs']:.1e}, max {c['learned_values_max_abs']:.1e}; tolerance "
            f"on the 95th percentile {CONTROL_FACTOR:g} × control's + 1e-6 = {learned_tol:.1e} -- {'within tolerance' if ok else 'OUTSIDE tolerance'}")
    return text, ok


def load_checks() -> list[dict]:
    """The claims table's checks (configs/gp_claims.yaml), in table order."""
    import yaml

    return yaml.safe_load((resources.config_dir() / "gp_claims.yaml").read_text())["checks"]


def claims_rows(runs, mc, maze) -> list[dict]:
    """The claims table: every check of configs/gp_claims.yaml decided by its rule (the claims engine)."""
    evidence = claims.Evidence(runs=runs, configs={"mountain_car": mc, "maze": maze})
    return claims.evaluate_all(load_checks(), evidence)


def _filled(value, mc: dict):
    """A check's string with the mountain-car config's {expert} / {actor_input} filled in."""
    if isinstance(value, str) and "{" in value:
        return value.format(expert=mc["expert"], actor_input=mc["actor_input"], kappa="{kappa}")
    return value


def _check_runs(check: dict, ev) -> list[dict]:
    mc = ev.configs["mountain_car"]
    rs = _select(ev.runs, **{k: _filled(v, mc) for k, v in check["select"].items()})
    if check["select"]["kind"] == "mc_cvp":
        rs = _random_init(rs)
    if check["select"]["kind"] == "mc_td3":
        rs = _paper_td3(rs)
    return rs


def _text(check: dict, ev) -> str:
    return _filled(check["claim"], ev.configs["mountain_car"])


def _yes(ok) -> str:
    return "yes" if ok else "no"


#: the verdict of a claim with no run to decide it (the default profile leaves the costly ones out)
NOT_DECIDED = f"{claims.NOT_DECIDED}: not run (`reproduce gp --profile full` runs it)"


def _verdict(rs, ok) -> str:
    """yes / no from the runs ``rs``, or not decided when there are none."""
    return _yes(ok) if rs else NOT_DECIDED


@claims.rule("reach_all")
def rule_reach_all(check, ev) -> list[dict]:
    """Every run's policy reaches the goal from every start."""
    rs = _check_runs(check, ev)
    paper = f"{_paper_claim(check['paper'])['paper']}{check.get('paper_suffix', '')}"
    return [claims.row(check, text=_text(check, ev), paper=paper, we_get=_fmt_counts(rs), runs=_seeds_steps(rs),
                       reproduced=_verdict(rs, all(r["reached_goal"] == r["n_starts"] for r in rs)))]


@claims.rule("fail_to_reach")
def rule_fail_to_reach(check, ev) -> list[dict]:
    """Every run's policy misses the goal from at least one start (the paper's "fails")."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=_paper_claim(check["paper"])["paper"],
                       we_get=_fmt_counts(rs), runs=_seeds_steps(rs),
                       reproduced=_verdict(rs, all(r["reached_goal"] < r["n_starts"] for r in rs)))]


@claims.rule("td3_diverges")
def rule_td3_diverges(check, ev) -> list[dict]:
    """Every naive TD3 run's critic loss or values diverge (td3_diverged)."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=_paper_claim(check["paper"])["paper"],
                       we_get="; ".join(f"critic loss first {r['critic_loss_first']:.3g}, max {r['critic_loss_max']:.3g}, "
                                        f"last {r['critic_loss_last']:.3g}; max abs mean Q {r['q_mean_max']:.3g}"
                                        for r in rs) or "not run",
                       runs=_seeds_steps(rs), reproduced=_verdict(rs, all(td3_diverged(r) for r in rs)))]


@claims.rule("sweep_counts")
def rule_sweep_counts(check, ev) -> list[dict]:
    """One row per κ of the sweep: every run reaches the goal from as many starts as the paper's."""
    mc = ev.configs["mountain_car"]
    paper_sweep = _paper_claim(check["paper"])["paper"]
    out = []
    for kappa in mc["sweep_kappas"]:
        rs = _sweep_runs(ev.runs, mc, kappa, mc["actor_input"])
        paper = paper_sweep.get(f"{kappa:g}")
        ok = paper is not None and all(r["reached_goal"] == paper for r in rs)
        out.append(claims.row(check, text=_text(check, ev).format(kappa=f"{kappa:g}"),
                              paper=f"{paper}/15" if paper is not None else "—", we_get=_fmt_counts(rs),
                              runs=_seeds_steps(rs), reproduced=_verdict(rs, ok)))
    return out


@claims.rule("in_support")
def rule_in_support(check, ev) -> list[dict]:
    """Every step of every run's rollouts stays in the data's support."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=_paper_claim(check["paper"])["paper"],
                       we_get=", ".join(f"{r['support_fraction_mean']:.3f} (min {r['support_fraction_min']:.2f})"
                                        for r in rs) or "not run",
                       runs=_seeds_steps(rs), reproduced=_verdict(rs, all(r["support_fraction_min"] == 1.0 for r in rs)))]


@claims.rule("hanging_std_ratio")
def rule_hanging_std_ratio(check, ev) -> list[dict]:
    """The mean posterior-std ratio at the hanging states lies within ``tolerance`` of the paper's."""
    rs = [r for r in _check_runs(check, ev) if "hanging_std_ratio_mean" in r]
    paper = _paper_claim(check["paper"])["paper"]
    theory = 1 / np.sqrt(1 + ev.configs["maze"]["gamma"] ** 2)
    return [claims.row(check, text=_text(check, ev), paper=f"{paper}",
                       we_get=", ".join(f"{r['hanging_std_ratio_mean']:.3f} [{r['hanging_std_ratio_min']:.3f}, "
                                        f"{r['hanging_std_ratio_max']:.3f}] over {r['hanging_n']} states (far OOD: "
                                        f"{r['far_std_ratio_mean']:.3f})" for r in rs) or "not run",
                       runs=_seeds_steps(rs) + f"; delta-kernel theory 1/√(1+γ²) = {theory:.3f}",
                       reproduced=_verdict(rs, all(abs(r["hanging_std_ratio_mean"] - paper) < check["tolerance"]
                                                   for r in rs)))]


@claims.rule("probe_action")
def rule_probe_action(check, ev) -> list[dict]:
    """Every run's learned action at (2.5, 1.1) lies within ``tolerance`` of the dataset's (0, -0.6)."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=_paper_claim(check["paper"])["paper"],
                       we_get="; ".join("learned ({:.2f}, {:.2f}), greedy on grid ({:.2f}, {:.2f})".format(
                           *r["probe_learned_action"], *r["probe_greedy_action"]) for r in rs) or "not run",
                       runs=_seeds_steps(rs),
                       reproduced=_verdict(rs, all(np.hypot(r["probe_learned_action"][0], r["probe_learned_action"][1] + 0.6)
                                                   < check["tolerance"] for r in rs)))]


DEEP_LABELS = {"cvp_sac": ("7e", "CVP-SAC"), "sac": ("7f", "naive SAC"), "cvp_td3": ("7g", "CVP-TD3"),
               "td3": ("7h", "naive TD3")}


def _deep_outcome(r, probe: bool = True) -> str:
    div = "; diverged" if r.get("diverged") else ""
    act = ", action at (2.5, 1.1) ({:.2f}, {:.2f})".format(*r["probe_learned_action"]) if probe else ""
    return (f"{r['reached_goal']}/{r['n_starts']} reach the goal, {r['support_fraction_mean']:.3f} of steps in support "
            f"(min {r['support_fraction_min']:.2f}){act}{div}")


def _deep_main(runs, algorithm) -> list[dict]:
    """The deep rows with the paper's stated settings (no variant)."""
    return [r for r in _select(runs, kind="maze_deep", algorithm=algorithm) if not r["params"].get("variant")]


def _deep_our_configuration(runs, maze, algorithm) -> tuple[str | None, list[dict]]:
    """The SAC rows' "our configuration" (deep.entropy_study.our_configuration): its variant and runs."""
    study = maze.get("deep", {}).get("entropy_study", {})
    if algorithm not in study.get("algorithms", []) or not study.get("our_configuration"):
        return None, []
    name = f"{algorithm}_{study['our_configuration']}"
    return name, _select(runs, kind="maze_deep", algorithm=algorithm, variant=name)


def _variant_text(maze, name: str) -> str:
    v = maze["deep"]["variants"][name]["overrides"]
    if v.get("use_automatic_entropy_tuning") is False:
        return f"the entropy coefficient is fixed at {v['alpha_multiplier']:g}"
    changed = ", ".join(f"{k} = {val}" for k, val in v.items())
    return f"the entropy coefficient is tuned automatically with {changed}" if "_ent_" in name else changed


def _cvp_ok(rs) -> bool:
    return bool(rs) and all(r["reached_goal"] == r["n_starts"] and r["support_fraction_min"] == 1.0 for r in rs)


def _naive_ok(rs) -> bool:
    return bool(rs) and all(r["reached_goal"] < r["n_starts"] or r["support_fraction_min"] < 1.0 for r in rs)


def _near_dataset_action(r, tolerance: float) -> bool:
    """The learned action at (2.5, 1.1) lies within ``tolerance`` of the dataset's (0, -0.6)."""
    a = r["probe_learned_action"]
    return bool(np.hypot(a[0] - r["probe_dataset_action"][0], a[1] - r["probe_dataset_action"][1]) < tolerance)


def _deep_groups(runs, maze, algorithm) -> list[tuple[str, list[dict]]]:
    """(setting, runs): the paper's stated settings, and our configuration where it was run."""
    groups = [("the paper's stated settings", _deep_main(runs, algorithm))]
    name, ours = _deep_our_configuration(runs, maze, algorithm)
    if ours:
        groups.append((f"our configuration ({_variant_text(maze, name)})", ours))
    return groups


@claims.rule("deep_reach")
def rule_deep_reach(check, ev) -> list[dict]:
    """App. F deep rows: a CVP agent reaches the goal from every start with every step in the support;
    a naive one misses the goal or leaves the support (in every seed)."""
    algorithm, maze = check["algorithm"], ev.configs.get("maze") or {}
    label, cvp = DEEP_LABELS[algorithm][1], algorithm.startswith("cvp")
    paper_cvp, paper_naive = (x.strip() for x in _paper_claim(check["paper"])["paper"].split("/"))
    claim = (f"Maze (Fig. {check['figure']}): {label} reaches the goal from the 75 data states while staying in "
             "the data's support")
    out = []
    for setting, rs in _deep_groups(ev.runs, maze, algorithm):
        steps = f"{len(rs)} seed{'s' if len(rs) != 1 else ''} (torch) × {rs[0]['steps']} updates" if rs else "—"
        ok = _cvp_ok(rs) if cvp else _naive_ok(rs)
        out.append(claims.row(check, text=f"{claim}, {setting}", paper=paper_cvp if cvp else paper_naive,
                              we_get="; ".join(_deep_outcome(r) for r in rs) or "not run", runs=steps,
                              reproduced=_verdict(rs, ok)))
    return out


@claims.rule("deep_probe")
def rule_deep_probe(check, ev) -> list[dict]:
    """Figs. 8b-d: a CVP agent's learned action at (2.5, 1.1) is within ``tolerance`` of the dataset's
    (0, -0.6) in every seed; naive TD3's is not, in any seed."""
    algorithm, maze, tol = check["algorithm"], ev.configs.get("maze") or {}, check["tolerance"]
    cvp = algorithm.startswith("cvp")
    out = []
    for setting, rs in _deep_groups(ev.runs, maze, algorithm):
        if not rs:
            continue
        want = "near the dataset's (0, -0.6)" if cvp else "an unsupported action (not near the dataset's (0, -0.6))"
        near = [_near_dataset_action(r, tol) for r in rs]
        out.append(claims.row(
            check, text=f"Maze (Fig. {check['figure']}): {DEEP_LABELS[algorithm][1]}'s learned action at (2.5, 1.1) is "
                        f"{want}, {setting}",
            paper=_paper_claim(check["paper"])["paper"] if cvp else "an unsupported action",
            we_get=", ".join("({:.2f}, {:.2f})".format(*r["probe_learned_action"]) for r in rs),
            runs=f"{len(rs)} seed{'s' if len(rs) != 1 else ''} (torch) × {rs[0]['steps']} updates; near = within {tol:g}",
            reproduced=_yes(all(near) if cvp else not any(near))))
    return out


def deep_maze_rows(runs, maze=None) -> list[dict]:
    """The claims table's App. F deep rows (the deep_reach and deep_probe checks)."""
    checks = [c for c in load_checks() if c["rule"] in ("deep_reach", "deep_probe")]
    return claims.evaluate_all(checks, claims.Evidence(runs=runs, configs={"maze": maze or {}}))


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
            cells.append((key, _variant_text(maze, name)))
    return cells


def _entropy_runs(runs, maze, algorithm, key) -> list[dict]:
    if not key:
        return _deep_main(runs, algorithm)
    return _select(runs, kind="maze_deep", algorithm=algorithm, variant=f"{algorithm}_ent_{key}")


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
            cells.append("; ".join(_deep_outcome(r) + _coef(r) for r in rs) + f" ({_n_seeds(len(rs))})" if rs else "not run")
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
        base = _deep_main(runs, algorithm)
        if not base:
            continue
        cvp = algorithm.startswith("cvp")
        ok = _cvp_ok(base) if cvp else _naive_ok(base)
        want = "reaches the goal from all 75 starts inside the support" if cvp else "leaves the support or misses the goal"
        head = (f"- **Fig. {fig}, {label} {want} (paper: {'yes' if cvp else 'yes, it fails'}).** With the paper's stated "
                f"settings we get " + "; ".join(_deep_outcome(r, probe=False) for r in base) + f" ({_n_seeds(len(base))})"
                + (" -- reproduced." if ok else "."))
        changes = []
        if algorithm in study.get("algorithms", []):
            for key, text in _entropy_cells(maze)[1:]:
                rs = _entropy_runs(runs, maze, algorithm, key)
                if rs:
                    changes.append("  - " + "; ".join(_deep_outcome(r, probe=False) for r in rs)
                                   + f" ({_n_seeds(len(rs))}) when {text}")
        for name, v in deep.get("variants", {}).items():
            if v["algorithm"] != algorithm or "_ent_" in name:
                continue
            rs = _select(runs, kind="maze_deep", algorithm=algorithm, variant=name)
            if rs:
                changes.append("  - " + "; ".join(_deep_outcome(r, probe=False) for r in rs)
                               + f" ({_n_seeds(len(rs))}, {rs[0]['steps']} updates) when {_variant_text(maze, name)}")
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
        base = _deep_main(runs, alg)
        if base:
            lines.append(f"| {DEEP_LABELS[alg][1]} | none (the row above) | "
                         + "; ".join(_deep_outcome(r) for r in base) + f" | {base[0]['steps']} |")
        for name, v in variants.items():
            if v["algorithm"] != alg:
                continue
            rs = _select(runs, kind="maze_deep", algorithm=alg, variant=name)
            changed = ", ".join(f"{k} = {val}" for k, val in v.get("overrides", {}).items())
            lines.append(f"| {DEEP_LABELS[alg][1]} | {changed} | " + ("; ".join(_deep_outcome(r) for r in rs) or "not run")
                         + f" | {rs[0]['steps'] if rs else '—'} |")
    return lines


def figure_maze_deep_curves(runs, out: Path, maze: dict) -> Path | None:
    """Reach and share of steps in support over training (every eval_every updates), each deep agent, each
    seed: the paper's stated settings solid, our configuration (SAC rows) dashed."""
    panels = [(alg, _deep_main(runs, alg), _deep_our_configuration(runs, maze, alg)[1]) for alg in DEEP_LABELS]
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
    panels = [(alg, [r for r in _select(runs, kind="maze_deep", algorithm=alg, seed=0) if not r["params"].get("variant")])
              for alg in DEEP_LABELS]
    panels = [(alg, rs[0]) for alg, rs in panels if rs]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (alg, r) in zip(axes[0], panels):
        a = _arrays(r)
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
    panels = [(alg, [r for r in _select(runs, kind="maze_deep", algorithm=alg, seed=0) if not r["params"].get("variant")])
              for alg in ("cvp_sac", "cvp_td3", "td3")]
    panels = [(alg, rs[0]) for alg, rs in panels if rs]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (alg, r), letter in zip(axes[0], panels, "bcd"):
        a = _arrays(r)
        acts = a["action_axis"]
        im = ax.pcolormesh(acts, acts, a["action_value_map"].T, shading="auto")
        fig.colorbar(im, ax=ax, fraction=0.046)
        ax.annotate("", xy=r["probe_learned_action"], xytext=(0, 0), arrowprops=dict(color="r", width=1.5, headwidth=6))
        ax.plot(*r["probe_dataset_action"], "wo", ms=6, mfc="none")
        ax.set_title(f"(8{letter}) {DEEP_LABELS[alg][1]}: Q((2.5, 1.1), a); red: learned action", fontsize=8)
        ax.set_xlabel("action x")
        ax.set_ylabel("action y")
    return _save(fig, out / "fig8bd_action_values_deep.png")


ACTOR_INIT_LABELS = {"random": "random (mlp_init)", "bc": "BC warm start"}


def _init_cell_runs(runs, expert: str, actor_input: str, actor_init: str) -> list[dict]:
    rs = _select(runs, kind="mc_cvp", kappa=1.0, expert=expert, actor_input=actor_input, framework="torch")
    return [r for r in rs if r["params"].get("actor_init", "random") == actor_init]


def sensitivity_table(runs, mc) -> list[str]:
    """Starts reaching the goal at κ = 1 for each expert profile × actor initialisation × actor input
    (one entry per seed), with the action-sign agreement of the learned actor with the expert."""
    sens = mc["sensitivity"]
    inits = [i for i in mc.get("full", {}).get("actor_inits", ["random"])
             if any(_init_cell_runs(runs, e, a, i) for e in sens["experts"] for a in sens["actor_inputs"])] or ["random"]
    head = "| expert | actor initialisation | " + " | ".join(f"{a} actor inputs" for a in sens["actor_inputs"]) + " |"
    lines = [head, "|---|---|" + "---|" * len(sens["actor_inputs"])]
    for expert in sens["experts"]:
        for actor_init in inits:
            cells = []
            for actor_input in sens["actor_inputs"]:
                rs = _init_cell_runs(runs, expert, actor_input, actor_init)
                agree = ", ".join(f"{r['action_sign_agreement']:.2f}" for r in rs)
                cell = f"{_fmt_counts(rs)} (action-sign agreement with the expert: {agree}"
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
    paper = _paper_claim("mc_sweep")["paper"]
    inputs = [mc["actor_input"]] + [a for a in mc.get("full", {}).get("sweep_actor_inputs", []) if a != mc["actor_input"]]
    lines = ["| κ | paper | " + " | ".join(f"ours, {a} inputs: per seed (mean, min-max)" for a in inputs) + " |",
             "|---|---|" + "---|" * len(inputs)]
    for kappa in mc["sweep_kappas"]:
        cells = []
        for actor_input in inputs:
            rs = _sweep_runs(runs, mc, kappa, actor_input)
            counts = [r["reached_goal"] for r in rs]
            cells.append(f"{', '.join(map(str, counts))} ({np.mean(counts):.1f}, {min(counts)}-{max(counts)}; "
                         f"{len(counts)} seeds)" if rs else "not run")
        p = paper.get(f"{kappa:g}")
        lines.append(f"| {kappa:g} | {p if p is not None else '—'} | " + " | ".join(cells) + " |")
    lines += ["", (f"Counts of {mc['n_eval_starts']} starts, {mc['expert']} expert, random actor initialisation, "
              f"{mc['steps']} Alg. 1 steps; lengthscales (0.02κ, 0.008κ, 0.5) in environment units. "
              "See fig6_lengthscale_sweep.png for every seed.")]
    return lines


# ----------------------------------------------------------------------- naive TD3 diagnostics

#: Rewards are 0 except 1 on reaching the goal, which ends the episode (App. D), so every true
#: action value lies in [0, 1] (γ^k for a goal k steps away). A mean |Q| above 1 at the actor's
#: actions is extrapolation, not value: we call that divergence of the values.
Q_BOUND = 1.0
#: The critic loss diverges when it ends this many times above its minimum over training (it
#: grew again after fitting the data), or exceeds this many times its first logged value.
LOSS_GROWTH = 10.0


def _td3_history(r, upto: int | None = None) -> dict:
    """A TD3 run's logged histories up to step ``upto``. Runs made before mean |Q| was logged
    lack q_abs_*: their Q at the policy's actions is then |actor loss| = |mean Q1(s, π(s))|, a
    lower bound of the mean |Q| (marked by "q_policy_is_abs_mean": False)."""
    a = _arrays(r)
    steps = a["history_step"]
    keep = steps <= (upto if upto is not None else steps.max())
    h = {"step": steps[keep], "critic_loss": a["history_critic_loss"][keep]}
    if "history_q_abs_policy" in a:
        h.update(q_data=a["history_q_abs_data"][keep], q_policy=a["history_q_abs_policy"][keep], q_policy_is_abs_mean=True)
    else:
        h.update(q_data=np.abs(a["history_q_mean"][keep]), q_policy=np.abs(a["history_actor_loss"][keep]),
                 q_policy_is_abs_mean=False)
    return h


def td3_summary(r, upto: int | None = None) -> dict:
    h = _td3_history(r, upto)
    loss = h["critic_loss"]
    q_policy = np.nan_to_num(h["q_policy"], nan=0.0)        # no actor update before the first log: nan
    loss_diverged = bool(loss[-1] > LOSS_GROWTH * loss.min() or loss.max() > LOSS_GROWTH * loss[0])
    q_diverged = bool(q_policy.max() > Q_BOUND)
    after_min = loss[int(np.argmin(loss)):]
    return {"step": int(h["step"][-1]), "loss_first": float(loss[0]), "loss_min": float(loss.min()),
            "loss_rise": float(after_min.max() / loss.min()),
            "loss_last": float(loss[-1]), "loss_max": float(loss.max()), "q_data_last": float(h["q_data"][-1]),
            "q_data_max": float(h["q_data"].max()), "q_policy_last": float(q_policy[-1]),
            "q_policy_max": float(q_policy.max()), "loss_diverged": loss_diverged, "q_diverged": q_diverged,
            "diverged": loss_diverged or q_diverged, "q_policy_is_abs_mean": h["q_policy_is_abs_mean"]}


def td3_diverged(r) -> bool:
    return td3_summary(r)["diverged"]


def _td3_groups(runs, mc) -> list[tuple[str, str, list[dict]]]:
    """(variant name, what it changes, runs): App. D's settings first, then each variant of the config."""
    base = _paper_td3(_select(runs, kind="mc_td3", **_main(mc)))
    groups = [("app_d", "none (App. D's settings)", base)]
    for name, v in mc.get("full", {}).get("td3_variants", {}).items():
        changed = [f"{k} = {val}" for k, val in v.get("overrides", {}).items()]
        if "n_trajectories" in v:
            changed.append(f"n_trajectories = {v['n_trajectories']}")
        rs = _select(runs, kind="mc_td3", variant=name, **_main(mc))
        groups.append((name, ", ".join(changed), rs))
    return groups


def _per_seed(values, fmt="{:.3g}") -> str:
    return ", ".join(fmt.format(v) for v in values)


def td3_table(runs, mc) -> list[str]:
    groups = _td3_groups(runs, mc)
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
        ref_txt = ("; ".join(f"{x['loss_last']:.2g}" for x in ref) + "; " + _per_seed([x["q_policy_max"] for x in ref])
                   if ref else "—")
        lines.append(f"| {changed} | {len(rs)} × {steps} | {loss} | {_per_seed([x['loss_rise'] for x in ss], '{:.1f}×')} | "
                     f"{_per_seed([x['q_data_last'] for x in ss])} | "
                     f"{_per_seed([x['q_policy_max'] for x in ss])} | {', '.join('yes' if x['diverged'] else 'no' for x in ss)} | "
                     f"{_fmt_counts(rs)} | {ref_txt} |")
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


def figure_td3(runs, out: Path, mc: dict) -> Path | None:
    """Naive TD3 over training: critic loss, mean |Q| at the data's actions and at the actor's, each run."""
    groups = [g for g in _td3_groups(runs, mc) if g[2]]
    if not groups:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.0))
    colours = ("k", "tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")
    for (name, changed, rs), colour in zip(groups, colours):
        for j, r in enumerate(rs):
            h = _td3_history(r)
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


# ------------------------------------------------------------- "we get X; it becomes Y when Z"

def _counts_text(rs) -> str:
    counts = [r["reached_goal"] for r in rs]
    return f"{'/15, '.join(map(str, counts))}/15 ({_n_seeds(len(rs))})"


def _n_seeds(n: int) -> str:
    """"3 seeds"; a statement from fewer than 3 seeds says so (the study's standard is >= 3)."""
    return f"{n} seed{'s' if n != 1 else ''}{'' if n >= 3 else ', FEWER THAN 3'}"


def sensitivity_statements(runs, mc) -> list[str]:
    """For each mountain-car claim that does not reproduce with the paper's settings, what we get and what
    changes it -- every number from the run files."""
    out = []
    sens = mc["sensitivity"]
    literal = _init_cell_runs(runs, mc["expert"], "raw", "random")
    if literal:
        cells = []
        for expert in sens["experts"]:
            for actor_input in sens["actor_inputs"]:
                for actor_init in mc.get("full", {}).get("actor_inits", ["random"]):
                    if (expert, actor_input, actor_init) == (mc["expert"], "raw", "random"):
                        continue
                    rs = _init_cell_runs(runs, expert, actor_input, actor_init)
                    if rs:
                        what = [f"the expert is {expert}" if expert != mc["expert"] else None,
                                f"the actor's inputs are {actor_input}" if actor_input != "raw" else None,
                                "the actor starts from the BC warm start" if actor_init == "bc" else None]
                        cells.append(f"  - {_counts_text(rs)} when {' and '.join(w for w in what if w)}")
        out.append(f"- **CVP reaches the goal from all 15 starts (paper: 15/15).** With the paper's settings (raw "
                   f"actor inputs, a randomly initialised actor; our {mc['expert']} expert stands in for the paper's "
                   f"SB3 agent) we get {_counts_text(literal)}. It becomes:")
        out += cells

    def edges(actor_input):
        parts = []
        for kappa in (0.2, 6.0):
            c = [r["reached_goal"] for r in _sweep_runs(runs, mc, kappa, actor_input)]
            parts.append(f"at κ = {kappa:g} {np.mean(c):.1f}/15 on average (per seed {', '.join(map(str, c))}; "
                         f"{_n_seeds(len(c))})" if c else f"at κ = {kappa:g} not run")
        return " and ".join(parts)

    paper = _paper_claim("mc_sweep")["paper"]
    out.append(f"- **The sweep's edges (paper: {paper['0.2']}/15 at κ = 0.2 and {paper['6']}/15 at κ = 6, one run "
               f"each).** With the paper's settings (raw actor inputs, random initialisation) we get {edges('raw')}; it "
               f"becomes {edges(mc['actor_input'])} when the actor's inputs are {mc['actor_input']} (our configuration)."
               + _all_or_nothing(runs, mc))
    groups = _td3_groups(runs, mc)
    base = groups[0][2]
    if base:
        ss = [td3_summary(r) for r in base]
        text = (f"- **Naive TD3's losses diverge (paper: yes).** With the paper's settings (App. D; "
                f"{_n_seeds(len(base))} × {base[0]['params']['steps']} steps) we get critic losses "
                + "; ".join(f"{x['loss_first']:.2g} → {x['loss_last']:.2g} (minimum {x['loss_min']:.2g}, then rising "
                            f"at most {x['loss_rise']:.1f}×)" for x in ss)
                + f", a mean abs Q at the actor's actions of at most {_per_seed([x['q_policy_max'] for x in ss])}, "
                f"diverging in {sum(x['diverged'] for x in ss)} of {len(ss)} seeds. It becomes:")
        out.append(text)
        for _name, changed, rs in groups[1:]:
            if not rs:
                continue
            steps = rs[0]["params"]["steps"]
            vs = [td3_summary(r) for r in rs]
            ref = [td3_summary(r, upto=steps) for r in base]
            out.append(f"  - critic loss at the end {_per_seed([x['loss_last'] for x in vs], '{:.2g}')} (rising at most "
                       f"{_per_seed([x['loss_rise'] for x in vs], '{:.1f}×')} after its minimum), mean abs Q at the "
                       f"actor's actions at most {_per_seed([x['q_policy_max'] for x in vs], '{:.2g}')}, diverging in "
                       f"{sum(x['diverged'] for x in vs)} of {len(vs)} seeds, when {changed} ({_n_seeds(len(rs))} × "
                       f"{steps} steps; App. D's runs at step {steps}: loss {_per_seed([x['loss_last'] for x in ref], '{:.2g}')}, "
                       f"abs Q at most {_per_seed([x['q_policy_max'] for x in ref], '{:.2g}')})")
        n = mc["n_eval_starts"]
        if not all(r["reached_goal"] < n for r in base):      # the paper's "fails" does not hold in every seed
            out.append(f"- **Naive TD3 fails to reach the goal (paper: {_paper_claim('mc_td3_success')['paper']}).** With "
                       f"the paper's settings (App. D, {base[0]['params']['steps']} steps) we get {_counts_text(base)}. "
                       "It becomes (after the variant's steps, shorter than App. D's):")
            out += [f"  - {_counts_text(rs)} when {changed} ({rs[0]['params']['steps']} steps)"
                    for name, changed, rs in groups[1:] if rs]
    return out


def _all_or_nothing(runs, mc) -> str:
    """A note when every sweep run reaches the goal from all starts or from none (the paper's edge
    counts, 11 and 13, lie in between)."""
    inputs = {mc["actor_input"], *mc.get("full", {}).get("sweep_actor_inputs", [])}
    counts = {r["reached_goal"] for a in inputs for k in mc["sweep_kappas"] for r in _sweep_runs(runs, mc, k, a)}
    n = mc["n_eval_starts"]
    if counts and counts <= {0, n}:
        return (f" Every sweep run we have reaches the goal from all {n} starts or from none: the outcome is "
                "all-or-nothing per actor seed, so a count like the paper's 11 or 13 does not occur here.")
    return ""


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


def current_runs(runs: dict, full_plan: list) -> tuple[dict, list[str]]:
    """The run files made with today's inputs: a file whose run the plan (profile full, [(spec, config),
    ...]) makes with another fingerprint -- e.g. a deep row trained on an older dataset definition -- is
    stale and left out."""
    fingerprints = {s.run_id: s.fingerprint(c) for s, c in full_plan}
    stale = sorted(i for i, r in runs.items() if i in fingerprints and r.get("fingerprint") != fingerprints[i])
    return {i: r for i, r in runs.items() if i not in stale}, stale


def maze_dataset_choices() -> list[str]:
    """The named maze datasets' definitions (impls.data.gp_datasets.MAZE_DATASETS, the one place for them)."""
    from impls.data.gp_datasets import MAZE_DATASETS

    return [f"- dataset `maze/{name}` (impls.data.gp_datasets.MAZE_DATASETS): kind {d['kind']}"
            + (f", goal-square action `{d['goal_action']}` -- ours (the paper leaves the 25 goal-square states' action "
               "open; see maze_dataset's docstring)" if d["goal_action"] else "") for name, d in MAZE_DATASETS.items()]


def write(out_dir: Path, mc: dict, maze: dict, plans: dict, smoke: bool = False) -> Path:
    """The report and figures from the run files in ``out_dir/runs``; ``plans``: profile ("default",
    "full") -> the experiment's plan [(spec, config), ...], as ``gp.run`` made it."""
    out_dir = Path(out_dir)
    runs, stale = current_runs(load_runs(out_dir / "runs"), plans["full"])
    figures = [figure_mountain_car(runs, out_dir, mc), figure_sweep(runs, out_dir, mc),
               figure_maze(runs, out_dir, "goal_directed", "fig7_maze_goal_directed.png", "7"),
               figure_maze(runs, out_dir, "all_directions", "fig9_maze_all_directions.png", "9"),
               figure_action_values(runs, out_dir), figure_maze_deep(runs, out_dir),
               figure_action_values_deep(runs, out_dir), figure_maze_deep_curves(runs, out_dir, maze),
               figure_td3(runs, out_dir, mc)]
    lines = ["# Exact-inference CVP (Alg. 1): mountain car and continuous maze", "",
             "Generated by `impls/experiments/gp_report.py` from the run files in `runs/` (ours) and "
             "`reports/paper/gp_claims.json` (the paper's). " + ("**Smoke run: few steps, not a reproduction.**" if smoke else ""),
             "", "Versions of the runs: " + "; ".join(sorted({versions_line(r.get("versions")) for r in runs.values()}))
             + ".",
             "", "## Claims: paper vs. ours", "",
             "| claim | paper | ours | runs | reproduced |", "|---|---|---|---|---|"]
    lines += [f"| {r['claim']} | {r['paper']} | {r['we_get']} | {r['runs']} | {r['reproduced']} |"
              for r in claims_rows(runs, mc, maze)]
    lines += ["", "## Torch and JAX agree", "",
              ("The jax run of each task also trains torch from the same initial actor weights (NumPy `mlp_init`) "
              "in the same process and compares the two at three levels, next to a rounding control."), "",
              f"- mountain car (seed {mc['agreement_seed']}): {_agreement(runs, 'mc_cvp', kappa=1.0, **_main(mc))[0]}"]
    for dataset in maze["datasets"]:
        lines.append(f"- maze, {dataset} (seed {maze['agreement_seed']}): "
                     f"{_agreement(runs, 'maze_cvp', dataset=dataset)[0]}")
    lines += ["", "## Sensitivity: which unstated choices the mountain-car outcome depends on", ""]
    statements = sensitivity_statements(runs, mc)
    if statements:
        lines += ["What the claims that do not reproduce rest on (generated from the run files below):", ""] + statements + [""]
    lines += ["### Expert profile × actor input × actor initialisation (κ = 1)", ""]
    lines += sensitivity_table(runs, mc)
    lines += ["", "### Lengthscale sweep with seeds", ""] + sweep_table(runs, mc)
    td3 = td3_table(runs, mc)
    if td3:
        impls = sorted({r.get("td3_implementation", "an older stand-alone naive TD3 (its own update, NumPy mlp_init "
                                                      "weights)")
                        for r in _select(runs, kind="mc_td3")})
        lines += ["", "### Naive TD3: what could make its losses diverge", "",
                  "App. D's settings, then one setting changed at a time (`full.td3_variants`); critic loss and mean "
                  "abs Q over training in fig_td3_diagnostics.png. The runs train " + "; ".join(impls) + ". The suite "
                  "has one TD3 update: App. D's naive TD3 is the deep TD3 agent (the one CVP-TD3 "
                  "and TD3+BC use; CORL's network initialisation) in App. D's configuration, every update on the whole "
                  "dataset; a run made before is stale and redone by the planner.", ""] + td3
    deep_state = deep_sensitivity_statements(runs, maze)
    if deep_state:
        lines += ["", "## Sensitivity of the deep maze rows (Alg. 2 agents)", "",
                  (f"The deep rows train on the GP rows' dataset `maze/{maze['deep']['dataset']}` (one definition: "
                  "`impls.data.gp_datasets.MAZE_DATASETS`). What each row rests on among the settings the paper leaves "
                  "open (gp_maze.yaml, deep.variants; generated from the run files below):"), ""] + deep_state
    ent = entropy_table(runs, maze)
    if ent:
        study = maze["deep"]["entropy_study"]
        lines += ["", "### The SAC rows' entropy coefficient", "",
                  ("The paper states no entropy setting for the maze; the paper's stated settings are the D4RL backbone's "
                  f"({study['baseline']}). Each cell: every seed's reach (of 75 starts), mean share of steps in support "
                  "(its minimum over the starts), the deterministic action at (2.5, 1.1) and the coefficient at the end. "
                  f"Our configuration (the claims table's rows): `{study['our_configuration']}`."), ""] + ent
    deep_sens = deep_sensitivity_table(runs, maze)
    if deep_sens:
        lines += ["", "### Other deep-row settings", "",
                  "The deep rows under the other variants of gp_maze.yaml's deep.variants (profile full).",
                  ""] + deep_sens
    lines += ["", "## Choices the paper leaves open", "", "Mountain car:"] + our_choices("mountain_car")
    lines += ["", "Maze:"] + our_choices("maze") + maze_dataset_choices()
    lines += ["", "## Closing note", "",
              ("The claims table at the top is generated from the run files that exist now; the sensitivity section "
              "says what each claim that does not reproduce rests on. Compute of both profiles:"), ""]
    lines += profile_wall_times(runs, plans)
    if stale:
        lines += ["", f"Left out as stale ({len(stale)} run files made with other inputs than today's plan; rerun "
                  "`reproduce gp` to redo them): " + ", ".join(f"`{i}`" for i in stale) + "."]
    lines += ["", "## Runtimes", "", "| run | framework | wall s (train + evaluation) |", "|---|---|---|"]
    lines += [f"| {r['run_id']} | {r['framework']} | {r['wall_s']:.1f} |" for r in runs.values()]
    lines += ["", "## Figures", ""] + [f"![{p.name}]({p.name})" for p in figures if p is not None]
    lines += ["", "## Settings", "", "Mountain car (`impls/experiments/configs/gp_mountain_car.yaml`):", "", "```",
              json.dumps(mc, indent=1), "```", "", "Maze (`impls/experiments/configs/gp_maze.yaml`):", "", "```",
              json.dumps(maze, indent=1), "```"]
    bench = out_dir / "bench.md"
    if bench.exists():
        lines += ["", "## Speed", "", "See [bench.md](bench.md) (`nox -s bench`)."]
    path = out_dir / "README.md"
    path.write_text("\n".join(lines) + "\n")
    return path
