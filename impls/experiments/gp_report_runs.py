"""What the GP report reads: the run files and the paper's numbers, selected and put into words.

The run files are ``runs/*.json`` (one record each) with their ``.npz`` arrays (maps, rollouts,
histories); the paper's numbers are ``impls/paper/gp_claims.json``. Here: loading them, the
selections of runs that the claims, the tables and the figures share, naive TD3's divergence
summary from its logged histories, and the short phrases every section writes about a set of
runs. The layer under :mod:`impls.experiments.gp_report_claims`,
:mod:`impls.experiments.gp_report_tables` and :mod:`impls.experiments.gp_report_figures`;
:mod:`impls.experiments.gp_report` assembles the report from them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from impls import resources

PAPER_CLAIMS = resources.paper_file("gp_claims.json")   # shipped in the package (impls/paper/)


def paper_claim(cid: str) -> dict:
    claims = json.loads(PAPER_CLAIMS.read_text())["claims"]
    return next(c for c in claims if c["id"] == cid)


def load_runs(runs_dir: Path) -> dict[str, dict]:
    runs = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        record = json.loads(path.read_text())
        npz = path.with_suffix(".npz")
        record["_arrays"] = npz if npz.exists() else None
        runs[record["run_id"]] = record
    return runs


def current_runs(runs: dict, full_plan: list) -> tuple[dict, list[str]]:
    """The run files made with today's inputs: a file whose run the plan (profile full, [(spec, config),
    ...]) makes with another fingerprint -- e.g. a deep row trained on an older dataset definition -- is
    stale and left out."""
    fingerprints = {s.run_id: s.fingerprint(c) for s, c in full_plan}
    stale = sorted(i for i, r in runs.items() if i in fingerprints and r.get("fingerprint") != fingerprints[i])
    return {i: r for i, r in runs.items() if i not in stale}, stale


def load_arrays(record) -> dict:
    """The arrays of a run's ``.npz`` (maps, rollouts, histories), by name."""
    with np.load(record["_arrays"]) as f:
        return {k: f[k] for k in f.files}


# ----------------------------------------------------------------------------------- selections

def select_runs(runs, **match) -> list[dict]:
    """The runs whose record (or, failing that, its params) has every ``key=value`` of ``match``, by framework
    and seed."""
    out = []
    for r in runs.values():
        if all((r.get(k) if k in r else r["params"].get(k)) == v for k, v in match.items()):
            out.append(r)
    return sorted(out, key=lambda r: (r["framework"], r["seed"]))


def random_init(rs) -> list[dict]:
    """The runs whose actor started from mlp_init (not the BC warm start of the extended study)."""
    return [r for r in rs if r["params"].get("actor_init", "random") == "random"]


def paper_td3(rs) -> list[dict]:
    """Naive TD3 runs with App. D's settings (not a sensitivity variant)."""
    return [r for r in rs if not r["params"].get("variant")]


def main_params(mc: dict) -> dict:
    """The parameters of the main mountain-car configuration."""
    return {"expert": mc["expert"], "actor_input": mc["actor_input"]}


def sweep_runs(runs, mc, kappa: float, actor_input: str) -> list[dict]:
    """The sweep's torch runs (random actor init, the main expert) at one κ and input scaling."""
    return random_init(select_runs(runs, kind="mc_cvp", kappa=float(kappa), framework="torch", expert=mc["expert"],
                                   actor_input=actor_input))


def init_cell_runs(runs, expert: str, actor_input: str, actor_init: str) -> list[dict]:
    rs = select_runs(runs, kind="mc_cvp", kappa=1.0, expert=expert, actor_input=actor_input, framework="torch")
    return [r for r in rs if r["params"].get("actor_init", "random") == actor_init]


DEEP_LABELS = {"cvp_sac": ("7e", "CVP-SAC"), "sac": ("7f", "naive SAC"), "cvp_td3": ("7g", "CVP-TD3"),
               "td3": ("7h", "naive TD3")}


def deep_main(runs, algorithm) -> list[dict]:
    """The deep rows with the paper's stated settings (no variant)."""
    return [r for r in select_runs(runs, kind="maze_deep", algorithm=algorithm) if not r["params"].get("variant")]


def deep_our_configuration(runs, maze, algorithm) -> tuple[str | None, list[dict]]:
    """The SAC rows' "our configuration" (deep.entropy_study.our_configuration): its variant and runs."""
    study = maze.get("deep", {}).get("entropy_study", {})
    if algorithm not in study.get("algorithms", []) or not study.get("our_configuration"):
        return None, []
    name = f"{algorithm}_{study['our_configuration']}"
    return name, select_runs(runs, kind="maze_deep", algorithm=algorithm, variant=name)


def variant_text(maze, name: str) -> str:
    v = maze["deep"]["variants"][name]["overrides"]
    if v.get("use_automatic_entropy_tuning") is False:
        return f"the entropy coefficient is fixed at {v['alpha_multiplier']:g}"
    changed = ", ".join(f"{k} = {val}" for k, val in v.items())
    return f"the entropy coefficient is tuned automatically with {changed}" if "_ent_" in name else changed


# ------------------------------------------------------------------------ naive TD3 diagnostics

#: Rewards are 0 except 1 on reaching the goal, which ends the episode (App. D), so every true
#: action value lies in [0, 1] (γ^k for a goal k steps away). A mean |Q| above 1 at the actor's
#: actions is extrapolation, not value: we call that divergence of the values.
Q_BOUND = 1.0
#: The critic loss diverges when it ends this many times above its minimum over training (it
#: grew again after fitting the data), or exceeds this many times its first logged value.
LOSS_GROWTH = 10.0


def td3_history(r, upto: int | None = None) -> dict:
    """A TD3 run's logged histories up to step ``upto``. Runs made before mean |Q| was logged
    lack q_abs_*: their Q at the policy's actions is then |actor loss| = |mean Q1(s, π(s))|, a
    lower bound of the mean |Q| (marked by "q_policy_is_abs_mean": False)."""
    a = load_arrays(r)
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
    """A naive TD3 run's critic loss and mean |Q| up to step ``upto``, and whether they diverge
    (:data:`LOSS_GROWTH`, :data:`Q_BOUND`)."""
    h = td3_history(r, upto)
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


def td3_groups(runs, mc) -> list[tuple[str, str, list[dict]]]:
    """(variant name, what it changes, runs): App. D's settings first, then each variant of the config."""
    base = paper_td3(select_runs(runs, kind="mc_td3", **main_params(mc)))
    groups = [("app_d", "none (App. D's settings)", base)]
    for name, v in mc.get("full", {}).get("td3_variants", {}).items():
        changed = [f"{k} = {val}" for k, val in v.get("overrides", {}).items()]
        if "n_trajectories" in v:
            changed.append(f"n_trajectories = {v['n_trajectories']}")
        rs = select_runs(runs, kind="mc_td3", variant=name, **main_params(mc))
        groups.append((name, ", ".join(changed), rs))
    return groups


# -------------------------------------------------------------------------------------- phrases

def fmt_counts(rs, key="reached_goal", of="n_starts") -> str:
    if not rs:
        return "not run"
    return ", ".join(f"{r[key]}/{r[of]}" for r in rs)


def seeds_steps(rs, steps_key="steps") -> str:
    if not rs:
        return "—"
    fw = sorted({r["framework"] for r in rs})
    steps = rs[0]["params"].get("steps", rs[0]["config"].get(steps_key))
    return f"{len(rs)} seed{'s' if len(rs) != 1 else ''} ({', '.join(fw)}) × {steps} steps"


def n_seeds(n: int) -> str:
    """"3 seeds"; a statement from fewer than 3 seeds says so (the study's standard is >= 3)."""
    return f"{n} seed{'s' if n != 1 else ''}{'' if n >= 3 else ', FEWER THAN 3'}"


def counts_text(rs) -> str:
    counts = [r["reached_goal"] for r in rs]
    return f"{'/15, '.join(map(str, counts))}/15 ({n_seeds(len(rs))})"


def per_seed(values, fmt="{:.3g}") -> str:
    return ", ".join(fmt.format(v) for v in values)


def deep_outcome(r, probe: bool = True) -> str:
    div = "; diverged" if r.get("diverged") else ""
    act = ", action at (2.5, 1.1) ({:.2f}, {:.2f})".format(*r["probe_learned_action"]) if probe else ""
    return (f"{r['reached_goal']}/{r['n_starts']} reach the goal, {r['support_fraction_mean']:.3f} of steps in support "
            f"(min {r['support_fraction_min']:.2f}){act}{div}")
