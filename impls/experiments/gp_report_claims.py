"""The GP claims table's rules: every check of ``configs/gp_claims.yaml`` decided from the runs.

A check names its rule, the runs it selects and its thresholds (ours); each rule here is registered
with the claims engine (:mod:`impls.experiments.claims`) when this module is imported, and
:func:`claims_rows` decides every check in table order. Also the torch-vs-jax agreement verdict and
its tolerances.
"""

from __future__ import annotations

import numpy as np

from impls import resources
from impls.experiments import claims
from impls.experiments.gp_report_runs import (
    DEEP_LABELS,
    deep_main,
    deep_our_configuration,
    deep_outcome,
    fmt_counts,
    paper_claim,
    paper_td3,
    random_init,
    seeds_steps,
    select_runs,
    sweep_runs,
    td3_diverged,
    variant_text,
)


def load_checks() -> list[dict]:
    """The claims table's checks (configs/gp_claims.yaml), in table order."""
    import yaml  # here, not at the top: pyyaml is the optional `reports` extra, needed only to read the checks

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
    rs = select_runs(ev.runs, **{k: _filled(v, mc) for k, v in check["select"].items()})
    if check["select"]["kind"] == "mc_cvp":
        rs = random_init(rs)
    if check["select"]["kind"] == "mc_td3":
        rs = paper_td3(rs)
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


# ---------------------------------------------------------------------------------- Alg. 1 rows

@claims.rule("reach_all")
def rule_reach_all(check, ev) -> list[dict]:
    """Every run's policy reaches the goal from every start."""
    rs = _check_runs(check, ev)
    paper = f"{paper_claim(check['paper'])['paper']}{check.get('paper_suffix', '')}"
    return [claims.row(check, text=_text(check, ev), paper=paper, we_get=fmt_counts(rs), runs=seeds_steps(rs),
                       reproduced=_verdict(rs, all(r["reached_goal"] == r["n_starts"] for r in rs)))]


@claims.rule("fail_to_reach")
def rule_fail_to_reach(check, ev) -> list[dict]:
    """Every run's policy misses the goal from at least one start (the paper's "fails")."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=paper_claim(check["paper"])["paper"],
                       we_get=fmt_counts(rs), runs=seeds_steps(rs),
                       reproduced=_verdict(rs, all(r["reached_goal"] < r["n_starts"] for r in rs)))]


@claims.rule("td3_diverges")
def rule_td3_diverges(check, ev) -> list[dict]:
    """Every naive TD3 run's critic loss or values diverge (td3_diverged)."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=paper_claim(check["paper"])["paper"],
                       we_get="; ".join(f"critic loss first {r['critic_loss_first']:.3g}, max {r['critic_loss_max']:.3g}, "
                                        f"last {r['critic_loss_last']:.3g}; max abs mean Q {r['q_mean_max']:.3g}"
                                        for r in rs) or "not run",
                       runs=seeds_steps(rs), reproduced=_verdict(rs, all(td3_diverged(r) for r in rs)))]


@claims.rule("sweep_counts")
def rule_sweep_counts(check, ev) -> list[dict]:
    """One row per κ of the sweep: every run reaches the goal from as many starts as the paper's."""
    mc = ev.configs["mountain_car"]
    paper_sweep = paper_claim(check["paper"])["paper"]
    out = []
    for kappa in mc["sweep_kappas"]:
        rs = sweep_runs(ev.runs, mc, kappa, mc["actor_input"])
        paper = paper_sweep.get(f"{kappa:g}")
        ok = paper is not None and all(r["reached_goal"] == paper for r in rs)
        out.append(claims.row(check, text=_text(check, ev).format(kappa=f"{kappa:g}"),
                              paper=f"{paper}/15" if paper is not None else "—", we_get=fmt_counts(rs),
                              runs=seeds_steps(rs), reproduced=_verdict(rs, ok)))
    return out


@claims.rule("in_support")
def rule_in_support(check, ev) -> list[dict]:
    """Every step of every run's rollouts stays in the data's support."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=paper_claim(check["paper"])["paper"],
                       we_get=", ".join(f"{r['support_fraction_mean']:.3f} (min {r['support_fraction_min']:.2f})"
                                        for r in rs) or "not run",
                       runs=seeds_steps(rs), reproduced=_verdict(rs, all(r["support_fraction_min"] == 1.0 for r in rs)))]


@claims.rule("hanging_std_ratio")
def rule_hanging_std_ratio(check, ev) -> list[dict]:
    """The mean posterior-std ratio at the hanging states lies within ``tolerance`` of the paper's."""
    rs = [r for r in _check_runs(check, ev) if "hanging_std_ratio_mean" in r]
    paper = paper_claim(check["paper"])["paper"]
    theory = 1 / np.sqrt(1 + ev.configs["maze"]["gamma"] ** 2)
    return [claims.row(check, text=_text(check, ev), paper=f"{paper}",
                       we_get=", ".join(f"{r['hanging_std_ratio_mean']:.3f} [{r['hanging_std_ratio_min']:.3f}, "
                                        f"{r['hanging_std_ratio_max']:.3f}] over {r['hanging_n']} states (far OOD: "
                                        f"{r['far_std_ratio_mean']:.3f})" for r in rs) or "not run",
                       runs=seeds_steps(rs) + f"; delta-kernel theory 1/√(1+γ²) = {theory:.3f}",
                       reproduced=_verdict(rs, all(abs(r["hanging_std_ratio_mean"] - paper) < check["tolerance"]
                                                   for r in rs)))]


@claims.rule("probe_action")
def rule_probe_action(check, ev) -> list[dict]:
    """Every run's learned action at (2.5, 1.1) lies within ``tolerance`` of the dataset's (0, -0.6)."""
    rs = _check_runs(check, ev)
    return [claims.row(check, text=_text(check, ev), paper=paper_claim(check["paper"])["paper"],
                       we_get="; ".join("learned ({:.2f}, {:.2f}), greedy on grid ({:.2f}, {:.2f})".format(
                           *r["probe_learned_action"], *r["probe_greedy_action"]) for r in rs) or "not run",
                       runs=seeds_steps(rs),
                       reproduced=_verdict(rs, all(np.hypot(r["probe_learned_action"][0], r["probe_learned_action"][1] + 0.6)
                                                   < check["tolerance"] for r in rs)))]


# ----------------------------------------------------------------------------- App. F deep rows

def cvp_ok(rs) -> bool:
    """A CVP deep row holds: runs exist, and every one reaches the goal from every start inside the support."""
    return bool(rs) and all(r["reached_goal"] == r["n_starts"] and r["support_fraction_min"] == 1.0 for r in rs)


def naive_ok(rs) -> bool:
    """A naive deep row holds (it fails): runs exist, and every one misses the goal or leaves the support."""
    return bool(rs) and all(r["reached_goal"] < r["n_starts"] or r["support_fraction_min"] < 1.0 for r in rs)


def _near_dataset_action(r, tolerance: float) -> bool:
    """The learned action at (2.5, 1.1) lies within ``tolerance`` of the dataset's (0, -0.6)."""
    a = r["probe_learned_action"]
    return bool(np.hypot(a[0] - r["probe_dataset_action"][0], a[1] - r["probe_dataset_action"][1]) < tolerance)


def _deep_groups(runs, maze, algorithm) -> list[tuple[str, list[dict]]]:
    """(setting, runs): the paper's stated settings, and our configuration where it was run."""
    groups = [("the paper's stated settings", deep_main(runs, algorithm))]
    name, ours = deep_our_configuration(runs, maze, algorithm)
    if ours:
        groups.append((f"our configuration ({variant_text(maze, name)})", ours))
    return groups


@claims.rule("deep_reach")
def rule_deep_reach(check, ev) -> list[dict]:
    """App. F deep rows: a CVP agent reaches the goal from every start with every step in the support;
    a naive one misses the goal or leaves the support (in every seed)."""
    algorithm, maze = check["algorithm"], ev.configs.get("maze") or {}
    label, cvp = DEEP_LABELS[algorithm][1], algorithm.startswith("cvp")
    paper_cvp, paper_naive = (x.strip() for x in paper_claim(check["paper"])["paper"].split("/"))
    claim = (f"Maze (Fig. {check['figure']}): {label} reaches the goal from the 75 data states while staying in "
             "the data's support")
    out = []
    for setting, rs in _deep_groups(ev.runs, maze, algorithm):
        steps = f"{len(rs)} seed{'s' if len(rs) != 1 else ''} (torch) × {rs[0]['steps']} updates" if rs else "—"
        ok = cvp_ok(rs) if cvp else naive_ok(rs)
        out.append(claims.row(check, text=f"{claim}, {setting}", paper=paper_cvp if cvp else paper_naive,
                              we_get="; ".join(deep_outcome(r) for r in rs) or "not run", runs=steps,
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
            paper=paper_claim(check["paper"])["paper"] if cvp else "an unsupported action",
            we_get=", ".join("({:.2f}, {:.2f})".format(*r["probe_learned_action"]) for r in rs),
            runs=f"{len(rs)} seed{'s' if len(rs) != 1 else ''} (torch) × {rs[0]['steps']} updates; near = within {tol:g}",
            reproduced=_yes(all(near) if cvp else not any(near))))
    return out


def deep_maze_rows(runs, maze=None) -> list[dict]:
    """The claims table's App. F deep rows (the deep_reach and deep_probe checks)."""
    checks = [c for c in load_checks() if c["rule"] in ("deep_reach", "deep_probe")]
    return claims.evaluate_all(checks, claims.Evidence(runs=runs, configs={"maze": maze or {}}))


# -------------------------------------------------------------------------- torch and jax agree

#: tolerances for torch vs jax (float64 both). The same actor through Eq. 3, and J over the
#: first 50 Adam steps, must agree to rounding. A full run is chaotic: the rounding control
#: (torch vs torch from weights perturbed by 1e-12) measures how far rounding alone moves the
#: learned values (its 95th percentile), and torch vs jax must stay within 3x that (plus 1e-6).
SAME_ACTOR_TOL = 1e-9
EARLY_OBJECTIVE_TOL = 1e-8
CONTROL_FACTOR = 3.0


def torch_jax_agreement(runs, kind, **match) -> tuple[str, bool]:
    """(what was measured, within tolerance) for the jax run of ``kind`` matching ``match`` against torch."""
    rs = [r for r in select_runs(runs, kind=kind, framework="jax", **match) if "agreement_with_torch" in r]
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
