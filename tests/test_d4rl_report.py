"""The D4RL report against independent computations on synthetic run files (issue 10, item 4).

Every expected number is computed here from the synthetic inputs (numpy, the csv files, closed
forms), never taken from the report's own helpers.
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as scipy_stats

from impls.experiments import d4rl_report, d4rl_report_claims, d4rl_report_runs, d4rl_report_tables, stats

pytestmark = pytest.mark.suite

REPS = 200  # small bootstrap in tests (the report's default is stats.REPS)
PAPER = Path(__file__).resolve().parents[1] / "reports" / "paper"
TASKS = ["hopper-medium", "hopper-medium-replay"]


def run_record(algorithm, task, seed, score, *, label="default", groups=("table1",), sweep=None, diverged=None,
               q1_max=(50.0, 60.0), supportable_q=100.0, entropy_coef=(0.1, 0.05), steps=200_000, updates=None,
               updates_per_s=20.0, wall_s=80.0, source="forged", config=None):
    updates = steps if updates is None else updates
    n = len(q1_max)
    diag_steps = [round(updates * (i + 1) / n) for i in range(n)]
    eval_steps = [updates // 2, updates]
    return {
        "run_id": f"{algorithm}__{task}__{label}__seed{seed}", "experiment": "d4rl", "profile": "test",
        "groups": list(groups), "algorithm": algorithm, "task": task, "seed": seed, "framework": "torch",
        "label": label, "sweep": dict(sweep or {}), "config": dict(config or {}),
        "run": {"steps": steps, "eval_every": steps // 2, "eval_episodes": 2},
        "dataset": {"id": f"{source}/{task}-v0", "source": source, "n_transitions": 1000},
        "commit": "abc1234", "versions": {"python": "3.11"}, "wall_s": wall_s, "updates": updates,
        "updates_per_s": updates_per_s,
        "eval": {"step": eval_steps, "normalized_score": [None if score is None else score / 2, score]},
        "diagnostics": {"step": diag_steps, "qf1_loss": [1.0] * n, "qf2_loss": [1.1] * n, "reg1_loss": [0.5] * n,
                        "reg2_loss": [0.6] * n, "q1_mean": [q / 2 for q in q1_max], "q1_max": list(q1_max),
                        "entropy_coef": list(entropy_coef)[:n] + [entropy_coef[-1]] * max(0, n - len(entropy_coef))},
        "final_score": score, "diverged": diverged, "q_bound": 1e4, "supportable_q": supportable_q,
        "finished": "2026-12-16 05:01:02",
    }


def as_runs(*records):
    return {r["run_id"]: r for r in records}


def plan_of(records, extra=()):
    plan = [{"run_id": r["run_id"], "algorithm": r["algorithm"], "task": r["task"], "groups": r["groups"],
             "seed": r["seed"], "steps": r["run"]["steps"], "label": r["label"], "status": "done", "reason": None}
            for r in records]
    return plan + list(extra)


def write_runs(out_dir: Path, records):
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    for r in records:
        (out_dir / "runs" / f"{r['run_id']}.json").write_text(json.dumps(r))


# ----------------------------------------------------------------------------- a synthetic quick profile

SCORES = {  # (algorithm, task) -> final scores of seeds 0, 1, 2
    ("cvp_sac", "hopper-medium"): [60.0, 70.0, 65.0],
    ("cvp_sac", "hopper-medium-replay"): [80.0, 90.0, 100.0],
    ("sac", "hopper-medium"): [1.0, 2.0, 3.0],
    ("sac", "hopper-medium-replay"): [5.0, 7.0, 6.0],
    ("cql", "hopper-medium"): [50.0, 64.0, 55.0],
    ("cql", "hopper-medium-replay"): [85.0, 95.0, 70.0],
}
MISSING = {"run_id": "cql__hopper-medium-replay__default__seed3", "algorithm": "cql", "task": "hopper-medium-replay",
           "groups": ["table1"], "seed": 3, "steps": 1000, "label": "default", "status": "failed",
           "reason": "worker killed (synthetic)"}
CLAIMS = [
    {"id": "sac_collapses", "rule": "collapse", "tasks": TASKS, "naive": "sac", "ours": "cvp_sac", "paper": "SAC collapses"},
    {"id": "cvp_ge_cql", "rule": "at_least", "tasks": ["hopper-medium"], "ours": "cvp_sac", "baseline": "cql",
     "paper": "CVP-SAC >= CQL"},
    {"id": "cvp_ge_cql_mr", "rule": "at_least", "tasks": ["hopper-medium-replay"], "ours": "cvp_sac", "baseline": "cql",
     "paper": "CVP-SAC >= CQL on m-r"},
    {"id": "fig10", "rule": "alpha_diagnostics", "task": "hopper-medium", "group": "fig10", "paper": "Fig. 10"},
    {"id": "entropy_optimizer", "rule": "compare_settings", "task": "hopper-medium", "group": "entropy_optimizer",
     "key": "alpha_optimizer", "paper": "SGD vs Adam"},
]


def fig10_records(low_diverged=True, high_score=30.0, mid_score=50.0, high_q=(80.0, 90.0), mid_diverged=None,
                  seeds=(0,), steps=200_000):
    """Fig. 10's three alphas; each seed's score is the given one + seed (so two seeds have an interval)."""
    return [record for seed in seeds for record in (
        run_record("cvp_sac", "hopper-medium", seed, 5.0 + seed, label="alpha=1e-06", groups=["fig10"],
                   sweep={"alpha": 1e-6}, steps=steps,
                   diverged={"reason": "|Q| > bound", "step": 500} if low_diverged else None,
                   q1_max=(200.0, 5e4) if low_diverged else (50.0, 60.0)),
        run_record("cvp_sac", "hopper-medium", seed, mid_score + seed, label="alpha=0.0001", groups=["fig10"],
                   sweep={"alpha": 1e-4}, diverged=mid_diverged, steps=steps),
        run_record("cvp_sac", "hopper-medium", seed, high_score + seed, label="alpha=0.01", groups=["fig10"],
                   sweep={"alpha": 1e-2}, q1_max=high_q, steps=steps))]


ENTROPY = [run_record("cvp_sac", "hopper-medium", s, sc, label=f"alpha_optimizer={opt}", groups=["entropy_optimizer"],
                      sweep={"alpha_optimizer": opt}, entropy_coef=(0.2, coef))
           for opt, coef, scores in (("adam", 0.01, [40.0, 50.0]), ("sgd", 0.3, [60.0, 66.0]))
           for s, sc in enumerate(scores)]
CALIBRATION = [run_record(a, "hopper-medium", 0, None, label="actor_hidden=256", groups=["calibration"],
                          steps=300, updates_per_s=rate, wall_s=300 / rate)
               for a, rate in (("cvp_sac", 4.0), ("sac", 10.0), ("cql", 5.0))]


def table1_records():
    records = []
    for (alg, task), scores in SCORES.items():
        for seed, score in enumerate(scores):
            diverged = {"reason": "|Q| > bound", "step": 800} if (alg == "sac" and seed == 1) else None
            records.append(run_record(alg, task, seed, score, diverged=diverged,
                                      q1_max=(100.0, 900.0) if alg == "sac" else (50.0, 60.0)))
    return records


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("d4rl")
    records = table1_records() + fig10_records(seeds=(0, 1)) + ENTROPY + CALIBRATION
    write_runs(out, records)
    full_plan = [{"run_id": f"{a}__t__default__seed{s}", "algorithm": a, "task": "t", "groups": ["table1"], "seed": s,
                  "steps": 1_000_000, "label": "default", "status": "todo", "reason": None}
                 for a in ("cvp_sac", "sac", "cql", "iql") for s in range(5)]
    readme = d4rl_report.write(out, {"profile": "test", "claims": CLAIMS, "steps": 1000}, plan_of(records, [MISSING]),
                               full_plan, reps=REPS, gpu_bench=out / "no_gpu.json")
    return out, readme.read_text(), records


def _row(text: str, first_cell: str) -> list[str]:
    for line in text.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if cells and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row starting {first_cell!r}")


def _our_part(cell: str) -> str:
    return cell.split("\\|")[1].strip()


def test_table1_cells_are_numpy_means_and_sample_stds(report):
    _, text, _ = report
    row = _row(text, "hopper-m")
    columns = list(d4rl_report_runs.TABLE1_COLUMNS)
    for alg in ("cvp_sac", "sac", "cql"):
        scores = np.array(SCORES[(alg, "hopper-medium")])
        expected = f"{scores.mean():.1f}±{scores.std(ddof=1):.1f}"
        cell = _our_part(row[1 + columns.index(alg)])
        assert expected in cell
        assert "3 seeds × 200k updates (20% of the paper's 1M), forged" in cell
    assert _our_part(row[1 + columns.index("bc")]) == "—"
    # The paper's side of the cell is the csv's number.
    with open(PAPER / "table1_d4rl.csv") as f:
        paper = {r["Task"]: r for r in csv.DictReader(f)}
    assert paper["hopper-m"]["CVP-SAC (ours)"] in row[1 + columns.index("cvp_sac")]
    # The diverged SAC seed is counted.
    assert "1 diverged" in _our_part(row[1 + columns.index("sac")])


def test_table1_bolding_of_ours(report):
    _, text, _ = report
    columns = list(d4rl_report_runs.TABLE1_COLUMNS)
    # hopper-m: best is CVP-SAC (mean 65, std 5) -> bound 60: CQL (mean 56.33) is not bold, SAC not.
    row = _row(text, "hopper-m")
    assert _our_part(row[1 + columns.index("cvp_sac")]).startswith("**")
    assert not _our_part(row[1 + columns.index("cql")]).startswith("**")
    # hopper-m-r: best CVP-SAC (90, std 10) -> bound 80: CQL (83.33) is bold.
    row = _row(text, "hopper-m-r")
    assert _our_part(row[1 + columns.index("cvp_sac")]).startswith("**")
    assert _our_part(row[1 + columns.index("cql")]).startswith("**")
    assert not _our_part(row[1 + columns.index("sac")]).startswith("**")


def test_bold_rule_by_hand():
    means = {"a": 10.0, "b": 9.5, "c": 9.0, "d": 8.0, "e": float("nan")}
    stds = {"a": 1.0, "b": 3.0, "c": 0.1, "d": 5.0, "e": None}
    # Best a: bound 10 - 1 = 9; b (9.5) above it, c exactly at it (the paper leaves ties plain), d below.
    assert d4rl_report_tables.bold_mask(means, stds) == {"a": True, "b": True, "c": False, "d": False, "e": False}
    # The paper's own hopper-m row: best CVP-SAC 72.2±20.0, bound 52.2 -> BC, CQL, TD3+BC, IQL bold, SAC not.
    paper = d4rl_report_runs.paper_table1(PAPER)["hopper-m"]
    mask = d4rl_report_tables.bold_mask({k: v[0] for k, v in paper.items()}, {k: v[1] for k, v in paper.items()})
    assert mask == {"bc": True, "sac": False, "cql": True, "td3_bc": True, "iql": True, "cvp_sac": True}


def test_task_names_map_to_the_papers():
    assert d4rl_report_runs.paper_task_name("hopper-medium-replay") == "hopper-m-r"
    assert d4rl_report_runs.paper_task_name("walker2d-medium-expert") == "walker2d-m-e"
    assert d4rl_report_runs.paper_task_name("halfcheetah-random") == "halfcheetah-r"
    with pytest.raises(ValueError, match="hopper-foo"):
        d4rl_report_runs.paper_task_name("hopper-foo")


def test_claims_rows_and_missing_run(report):
    _, text, _ = report
    # The collapse claim: SAC means 2.0 and 6.0 < 10, CVP-SAC means 65 and 90 >= 20, no CVP seed diverged.
    assert _row(text, "sac_collapses")[-1] == "yes"
    # cvp_ge_cql on hopper-medium: 65 >= 56.3.
    assert _row(text, "cvp_ge_cql")[-1] == "yes"
    # The CQL hopper-medium-replay seed 3 failed: the claim needing it says so, with counts.
    assert _row(text, "cvp_ge_cql_mr")[-1] == "not run (6 of 7 runs)"
    assert MISSING["run_id"] in text and MISSING["reason"] in text
    assert f"Runs done: **{len(report[2])} of {len(report[2]) + 1}** planned" in text
    assert _row(text, "fig10")[-1] == "yes"
    # compare_settings: sgd mean 63 vs adam 45 -> sgd higher by 18.0.
    assert _row(text, "entropy_optimizer")[-1] == "measured: alpha_optimizer=sgd scored higher by 18.0"
    # Its table: last entropy_coef mean over seeds, seeds, diverged count.
    assert _row(text, "sgd")[1:] == ["63.0 ± 4.2", "2", "0.3000", "0"]
    # Total compute is the sum of wall_s.
    total = sum(r["wall_s"] for r in report[2])
    assert f"({total:.0f} s)" in text


def _collapse(naive_scores, ours_scores, naive_diverged=(), ours_diverged=(), steps=200_000):
    records = [run_record("sac", "hopper-medium", s, sc, diverged={"step": 1} if s in naive_diverged else None,
                          steps=steps) for s, sc in enumerate(naive_scores)]
    records += [run_record("cvp_sac", "hopper-medium", s, sc, diverged={"step": 1} if s in ours_diverged else None,
                           steps=steps) for s, sc in enumerate(ours_scores)]
    claim = {"id": "c", "rule": "collapse", "tasks": ["hopper-medium"], "naive": "sac", "ours": "cvp_sac"}
    return d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)["reproduced"]


def test_mean_interval_of_two_seeds_is_their_range():
    """Bootstrap means of 2 values are a, (a+b)/2, b with probabilities 1/4, 1/2, 1/4: the 2.5% and
    97.5% percentiles are the two values; one value has no interval."""
    assert stats.mean_interval([3.0, 7.0], reps=4000) == (3.0, 7.0)
    assert stats.mean_interval([3.0]) is None
    lo, hi = stats.difference_interval([10.0, 12.0], [1.0, 3.0], reps=4000)
    assert (lo, hi) == (7.0, 11.0)                   # (10 - 3, 12 - 1): the extremes of each side's range


def test_collapse_rule_three_verdicts():
    assert _collapse([1.0, 2.0], [30.0, 32.0]) == "yes"           # naive [1, 2] < 10, ours [30, 32] >= 20
    assert _collapse([20.0, 22.0], [30.0, 32.0]) == "no"          # naive's interval [20, 22] above 10
    assert _collapse([1.0, 2.0], [18.0, 19.5]) == "no"            # ours' interval below 20
    undecided = _collapse([5.0, 15.0], [30.0, 32.0])              # naive's interval [5, 15] contains 10
    assert undecided.startswith("not decided") and "contains 10" in undecided
    assert _collapse([1.0], [30.0]).startswith("not decided")      # one seed: no interval
    short = _collapse([1.0, 2.0], [30.0, 32.0], steps=15_000)     # 1.5% of the paper's 1M updates
    assert short.startswith("not decided") and "15k of the paper's 1M updates (1.5% < 10%)" in short
    # mechanisms decide at any budget: every naive seed diverged (its part is decided), an ours seed diverged (no)
    assert _collapse([50.0, 60.0], [30.0, 32.0], naive_diverged=(0, 1)) == "yes"
    assert _collapse([1.0, 2.0], [30.0, 32.0], ours_diverged=(1,), steps=15_000) == "no"
    mixed = _collapse([50.0, 60.0], [30.0, 32.0], naive_diverged=(0, 1), steps=15_000)
    assert mixed.startswith("not decided") and "cvp_sac >= 20" in mixed and "sac < 10" not in mixed


def test_collapse_reports_q_over_supportable():
    records = [run_record("sac", "hopper-medium", 0, 1.0, q1_max=(10.0, 450.0, 300.0), supportable_q=150.0),
               run_record("cvp_sac", "hopper-medium", 0, 50.0, q1_max=(10.0, 75.0), supportable_q=150.0)]
    claim = {"id": "c", "rule": "collapse", "tasks": ["hopper-medium"], "naive": "sac", "ours": "cvp_sac"}
    row = d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)
    assert "max Q/supportable 3.00" in row["we_get"] and "max Q/supportable 0.50" in row["we_get"]


def _at_least(ours_scores, baseline_scores, steps=200_000):
    records = [run_record("cvp_sac", "hopper-medium", s, sc, steps=steps) for s, sc in enumerate(ours_scores)]
    records += [run_record("cql", "hopper-medium", s, sc, steps=steps) for s, sc in enumerate(baseline_scores)]
    claim = {"id": "c", "rule": "at_least", "tasks": ["hopper-medium"], "ours": "cvp_sac", "baseline": "cql"}
    return d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)


def test_at_least_rule_three_verdicts():
    assert _at_least([80.0, 90.0], [40.0, 50.0])["reproduced"] == "yes"   # difference's interval [30, 50]
    assert _at_least([10.0, 20.0], [40.0, 50.0])["reproduced"] == "no"    # [-40, -20]
    undecided = _at_least([50.0, 60.0], [40.0, 70.0])["reproduced"]        # [-20, 20] contains 0
    assert undecided.startswith("not decided") and "contains 0" in undecided
    assert _at_least([80.0, 90.0], [40.0, 50.0], steps=15_000)["reproduced"].startswith("not decided")
    # Probability of improvement, closed form for 2 vs 2 runs on one task: pairs (x > y) + 0.5 ties over 4.
    row = _at_least([50.0, 60.0], [40.0, 70.0])
    assert "P(cvp_sac > cql) = 0.50" in row["we_get"]  # 50>40, 60>40, 50<70, 60<70


def test_at_least_over_the_average_of_tasks():
    """``over: average`` (Table 1's average row): a loss on one task is outweighed by the others."""
    scores = {"hopper-medium": ([10.0, 20.0], [40.0, 50.0]), "hopper-medium-replay": ([90.0, 100.0], [40.0, 50.0])}
    records = []
    for task, (ours, base) in scores.items():
        records += [run_record("cvp_sac", task, s, sc) for s, sc in enumerate(ours)]
        records += [run_record("cql", task, s, sc) for s, sc in enumerate(base)]
    records = [{**r, "run": {**r["run"], "steps": 200_000}} for r in records]
    claim = {"id": "c", "rule": "at_least", "tasks": list(scores), "ours": "cvp_sac", "baseline": "cql"}
    every = d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)
    average = d4rl_report_claims.evaluate_claim({**claim, "over": "average"}, as_runs(*records), plan_of(records), reps=REPS)
    assert every["reproduced"] == "no" and average["reproduced"] == "yes"     # 15 < 45 on one task; 55 >= 45 on average
    assert "average over the 2 tasks: cvp_sac 55.0 vs cql 45.0 (higher on 1 of 2 tasks)" in average["we_get"]
    with pytest.raises(ValueError, match="'over' must be"):
        d4rl_report_claims.evaluate_claim({**claim, "over": "median"}, as_runs(*records), plan_of(records), reps=REPS)


def _fig10(**kwargs):
    records = fig10_records(**{"seeds": (0, 1), "steps": 200_000, **kwargs})
    claim = {"id": "f", "rule": "alpha_diagnostics", "task": "hopper-medium", "group": "fig10"}
    return d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)


def test_alpha_diagnostics_rule():
    assert _fig10()["reproduced"] == "yes"
    # Lowest alpha neither diverged nor above the supportable Q after 200k updates: not reproduced.
    assert _fig10(low_diverged=False)["reproduced"] == "no"
    # Highest alpha scores above the middle: fails both the "lower" and the "in between" parts.
    assert _fig10(high_score=55.0)["reproduced"] == "no"
    # Highest alpha ends with q1_max 101 > supportable 100: not stable.
    assert _fig10(high_q=(50.0, 101.0))["reproduced"] == "no"
    assert _fig10(high_q=(50.0, 100.0))["reproduced"] == "yes"  # exactly at the bound is within it
    # Middle alpha diverged.
    assert _fig10(mid_diverged={"step": 3})["reproduced"] == "no"
    # Each part's numbers are shown.
    text = _fig10()["we_get"]
    assert "alpha=1e-06 diverges: yes" in text and "last q1_max 50000.0 vs supportable 100.0" in text


def test_alpha_diagnostics_short_runs_decide_only_the_mechanisms():
    """At 15k updates (1.5%) with one seed: the divergence and the stability are decided (what
    happened), the order of the scores is not; a lowest alpha that has not diverged yet is not decided."""
    row = _fig10(seeds=(0,), steps=15_000)
    assert row["reproduced"].startswith("not decided") and "alpha=1e-06 diverges: yes" in row["we_get"]
    assert "scores lower" in row["reproduced"] and "diverges:" not in row["reproduced"]
    assert _fig10(seeds=(0,), steps=15_000, high_q=(50.0, 101.0))["reproduced"] == "no"   # unstable: decided early
    late = _fig10(seeds=(0,), steps=15_000, low_diverged=False)["reproduced"]
    assert late.startswith("not decided") and "not diverged within 15k" in late


def test_alpha_diagnostics_needs_three_alphas():
    records = fig10_records()[:2]
    claim = {"id": "f", "rule": "alpha_diagnostics", "task": "hopper-medium", "group": "fig10"}
    with pytest.raises(ValueError, match="exactly 3 alpha values"):
        d4rl_report_claims.evaluate_claim(claim, as_runs(*records), plan_of(records), reps=REPS)


def test_unknown_rule_raises_naming_it():
    with pytest.raises(ValueError, match="'beats_everything'"):
        d4rl_report_claims.evaluate_claim({"id": "x", "rule": "beats_everything"}, {}, [], reps=REPS)


def test_claim_with_no_runs_says_not_run():
    plan = [{"run_id": "cvp_sac__hopper-medium__default__seed0", "algorithm": "cvp_sac", "task": "hopper-medium",
             "groups": ["table1"], "seed": 0, "steps": 10, "label": "default", "status": "todo", "reason": None},
            {"run_id": "sac__hopper-medium__default__seed0", "algorithm": "sac", "task": "hopper-medium",
             "groups": ["table1"], "seed": 0, "steps": 10, "label": "default", "status": "blocked", "reason": "no data"}]
    claim = {"id": "c", "rule": "collapse", "tasks": ["hopper-medium"], "naive": "sac", "ours": "cvp_sac"}
    assert d4rl_report_claims.evaluate_claim(claim, {}, plan, reps=REPS)["reproduced"] == "not run (0 of 2 runs)"


def test_table5_percentages_from_the_csv(report):
    _, text, _ = report
    with open(PAPER / "table5_mcq.csv") as f:
        mcq = {r["Task"]: float(r["MCQ"]) for r in csv.DictReader(f)}
    for task in TASKS:
        ours = np.mean(SCORES[("cvp_sac", task)])
        row = _row(text, task)  # Table 5 is the first table with full task names
        assert row[4].startswith(f"{ours:.1f} (")
        assert row[5] == f"{100 * ours / mcq[task]:.1f}%"
    with open(PAPER / "table6_atac.csv") as f:
        atac = {r["Task"]: float(r["ATAC"]) for r in csv.DictReader(f)}
    ours = [np.mean(SCORES[("cvp_sac", t)]) for t in TASKS]
    table6 = text.split("### Table 6")[1]
    assert _row(table6, "Average")[5] == f"{100 * np.mean(ours) / np.mean([atac[t] for t in TASKS]):.1f}%"


def _iqm(x):
    """Interquartile mean: the middle half of the sorted values (count divisible by 4 here)."""
    v = np.sort(np.ravel(x))
    q = v.size // 4
    return v[q:v.size - q].mean()


def test_rliable_estimates_match_closed_forms_contain_points_and_reproduce():
    rng = np.random.RandomState(3)
    x = rng.uniform(0, 1.2, size=(4, 3))  # 12 scores: IQM = mean of the middle 6
    y = rng.uniform(0, 1.0, size=(4, 3))
    first = stats.aggregate_metrics({"x": x, "y": y}, reps=REPS)
    again = stats.aggregate_metrics({"x": x, "y": y}, reps=REPS)
    assert first == again
    est = first["x"]
    assert est["Mean"][0] == pytest.approx(x.mean(axis=0).mean())
    assert est["Median"][0] == pytest.approx(np.median(x.mean(axis=0)))
    assert est["IQM"][0] == pytest.approx(_iqm(x))
    assert est["Optimality gap"][0] == pytest.approx(1 - np.minimum(x, 1).mean())
    for alg in first.values():
        for point, lo, hi in alg.values():
            assert lo <= point <= hi and lo < hi
    # Probability of improvement: per task, P(X > Y) + 0.5 P(X = Y) over all run pairs (Mann-Whitney U / n m).
    expected = np.mean([scipy_stats.mannwhitneyu(x[:, t], y[:, t]).statistic / 16 for t in range(3)])
    p, lo, hi = stats.probability_of_improvement(x, y, reps=REPS)
    assert p == pytest.approx(expected)
    assert lo <= p <= hi
    assert stats.probability_of_improvement(x, y, reps=REPS) == (p, lo, hi)
    # The global numpy generator is left as it was.
    np.random.seed(7)
    before = np.random.rand()
    np.random.seed(7)
    stats.probability_of_improvement(x, y, reps=REPS)
    assert np.random.rand() == before


def test_vectorised_poi_bootstrap_matches_rlibles_own():
    """Our numpy stratified bootstrap of the probability of improvement against rliable's
    (get_interval_estimates with its Mann-Whitney metric): same interval up to Monte Carlo error."""
    from rliable import library, metrics

    rng = np.random.default_rng(5)
    x, y = rng.normal(0.3, 1, size=(5, 3)), rng.normal(0.0, 1, size=(5, 3))
    _, lo, hi = stats.probability_of_improvement(x, y, reps=2000)
    np.random.seed(1)
    _, ci = library.get_interval_estimates({"p": [x, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
                                           reps=2000, random_state=np.random.RandomState(1))
    assert lo == pytest.approx(ci["p"][0, 0], abs=0.04) and hi == pytest.approx(ci["p"][1, 0], abs=0.04)


def test_stats_rejects_bad_matrices():
    with pytest.raises(ValueError, match="runs, tasks"):
        stats.aggregate_metrics({"a": np.ones(3)}, reps=REPS)
    with pytest.raises(ValueError, match="finite"):
        stats.probability_of_improvement(np.array([[np.nan]]), np.ones((1, 1)), reps=REPS)


def test_aggregate_section_uses_common_tasks_and_reports_poi(report):
    _, text, _ = report
    section = text.split("## Aggregate statistics")[1].split("## Figures")[0]
    assert f"{REPS} replications" in section and "RandomState(0)" in section
    # CVP-SAC's mean over both tasks: mean of the per-task means, / 100.
    expected = np.mean([np.mean(SCORES[("cvp_sac", t)]) for t in TASKS]) / 100
    assert _row(section, "CVP-SAC (ours)")[4].startswith(f"{expected:.3f} [")
    # CQL misses seed 3 only (planned, failed): its matrix has the 3 seeds scored on both tasks.
    assert _row(section, "CQL")[1] == "3"
    # P(CVP-SAC > SAC) = 1: every CVP-SAC score beats every SAC score.
    poi = section.split("Probability of improvement")[1]
    assert _row(poi, "SAC")[1].startswith("1.00 [")


def test_projection_from_calibration_rates(report):
    _, text, _ = report
    section = text.split("## Projected wall time")[1].split("## Every run")[0]
    # 5 runs x 1M updates at the calibration rate.
    for alg, rate in (("cvp_sac", 4.0), ("sac", 10.0), ("cql", 5.0)):
        assert _row(section, alg)[4] == f"{5e6 / rate / 3600:.1f}"
        assert _row(section, alg)[5] == f"{5e6 / rate / 3600 / 2:.1f}"
    assert _row(section, "iql")[3] == "no calibration run"
    total = sum(5e6 / r / 3600 for r in (4.0, 10.0, 5.0))
    assert _row(section, "**total**")[4].startswith(f"**{total:.1f}**")
    assert "no GPU projection" in section and "evaluation is not included" in section


def test_every_run_listed_and_figures_written(report):
    out, text, records = report
    section = text.split("## Every run")[1]
    for r in records:
        assert f"| {r['run_id']} |" in section
    assert _row(section, "sac__hopper-medium__default__seed1")[-1].endswith("at 800")
    for name in ("test_learning_curves.png", "test_fig10_fig10.png", "test_rliable_intervals.png"):
        assert (out / name).stat().st_size > 1000
    assert not (out / "test_fig3_alpha_mu.png").exists()  # no fig3 groups ran


def test_fig3_figure_when_its_groups_ran(tmp_path):
    records = [run_record("cvp_sac", "halfcheetah-medium", s, 40.0 + 10 * i, label=f"alpha={a:g}",
                          groups=["fig3_alpha"], sweep={"alpha": a}) for i, a in enumerate((1e-5, 1e-3)) for s in (0, 1)]
    records += [run_record("cvp_sac", "halfcheetah-medium", 0, sc, label=f"mu_q={m}", groups=["fig3_mu"],
                           sweep={"mu_q": m}) for m, sc in ((-10, 20.0), (0, 50.0), ("rp", 45.0))]
    write_runs(tmp_path, records)
    d4rl_report.write(tmp_path, {"profile": "t", "claims": []}, plan_of(records), None, reps=REPS,
                      gpu_bench=tmp_path / "none.json")
    assert (tmp_path / "t_fig3_alpha_mu.png").stat().st_size > 1000
    text = (tmp_path / "t.md").read_text()
    assert "| alpha | 1e-05 | 40.0±0.0 | 2 seeds × 200k updates (20% of the paper's 1M), forged |" in text
    assert "| mu_q | rp | 45.0±0.0 | 1 seed × 200k updates (20% of the paper's 1M), forged |" in text


def test_stats_says_how_to_install_rliable(monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable", None)  # makes `import rliable` fail as if not installed
    with pytest.raises(ImportError, match="pip install rliable"):
        stats.aggregate_metrics({"a": np.ones((2, 2))}, reps=REPS)
    assert stats.available()[0] is False


def test_report_without_rliable_says_so(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable", None)
    records = table1_records()
    write_runs(tmp_path, records)
    claims = [c for c in CLAIMS if c["rule"] == "at_least"][:1]
    text = d4rl_report.write(tmp_path, {"profile": "t", "claims": claims}, plan_of(records), None, reps=REPS,
                             gpu_bench=tmp_path / "none.json").read_text()
    section = text.split("## Aggregate statistics")[1].split("## Figures")[0]
    assert "rliable not installed" in section
    assert "rliable not installed" in _row(text, "cvp_ge_cql")[2]
    assert _row(text, "cvp_ge_cql")[-1] == "yes"  # the decision itself does not need rliable


def test_gpu_projection_when_a_gpu_bench_exists(tmp_path):
    records = CALIBRATION
    write_runs(tmp_path, records)
    gpu = tmp_path / "gpu.json"
    gpu.write_text(json.dumps({"device": "one test GPU", "updates_per_s": {"cvp_sac": 100.0}}))
    full_plan = [{"run_id": f"cvp_sac__t__default__seed{s}", "algorithm": "cvp_sac", "task": "t", "groups": ["table1"],
                  "seed": s, "steps": 1_000_000, "label": "default", "status": "todo", "reason": None} for s in range(3)]
    text = d4rl_report.write(tmp_path, {"profile": "t", "claims": []}, plan_of(records), full_plan, reps=REPS,
                             gpu_bench=gpu).read_text()
    gpu_part = text.split("GPU path")[1]
    assert "one test GPU" in gpu_part
    assert _row(gpu_part, "cvp_sac")[2] == f"{3e6 / 100.0 / 3600:.1f}"
    assert "no GPU projection" not in text


def test_the_plan_decides_which_runs_and_groups_the_report_uses(tmp_path):
    """Groups come from the plan (a run's groups can grow without redoing it), a `table1_<x>` group
    makes Table 1 cells, and a run file the plan does not list as done (another profile, stale
    settings) stays out of every table."""
    cql = [run_record("cql", "hopper-medium", s, sc, groups=["old_name"]) for s, sc in enumerate([40.0, 44.0])]
    cvp = [run_record("cvp_sac", "hopper-medium", s, sc) for s, sc in enumerate([60.0, 62.0])]
    stale = run_record("sac", "hopper-medium", 0, 99.0)
    write_runs(tmp_path, cql + cvp + [stale])
    plan = [{**p, "groups": ["table1_cql"]} if p["algorithm"] == "cql" else p for p in plan_of(cql + cvp)]
    plan.append({**plan_of([stale])[0], "status": "todo"})
    claim = {"id": "c", "rule": "at_least", "tasks": ["hopper-medium"], "ours": "cvp_sac", "baseline": "cql", "paper": "p"}
    d4rl_report.write(tmp_path, {"profile": "test", "claims": [claim]}, plan, None, reps=REPS)
    text = (tmp_path / "test.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| c |"))
    assert "| yes |" in row and "42.0" in row                     # CQL's mean (40 + 44) / 2 counted
    hopper_m = next(line for line in text.splitlines() if line.startswith("| hopper-m |"))
    assert "99.0" not in hopper_m                                 # the stale SAC run is not in Table 1


def test_sensitivity_section_pairs_each_study_with_its_baseline_runs():
    base = [run_record("cvp_sac", "hopper-medium", s, sc, config={"actor_lr": 3e-5}) for s, sc in ((0, 4.0), (1, 10.0))]
    base += [run_record("sac", "hopper-medium", s, sc, config={"actor_lr": 3e-5}) for s, sc in ((0, 7.0), (1, 5.0))]
    study = [run_record("cvp_sac", "hopper-medium", s, sc, label="actor_lr=0.0003", groups=("sens",),
                        sweep={"actor_lr": 3e-4}, q1_max=(10.0, 250.0), supportable_q=200.0)
             for s, sc in ((0, 30.0), (1, 50.0))]
    other_task = run_record("cvp_sac", "hopper-medium-replay", 0, 99.0)
    runs = as_runs(*base, *study, other_task)
    entry = {"id": "actor_lr", "claims": ["sac_collapses"], "task": "hopper-medium", "group": "sens",
             "baseline": "table1", "key": "actor_lr", "question": "faster actor?"}
    rows = d4rl_report_tables.sensitivity_rows(entry, runs)
    # the study's algorithms only (no sac study runs, so no sac rows), baseline first
    assert [(r["algorithm"], r["baseline"]) for r in rows] == [("cvp_sac", True), ("cvp_sac", False)]
    assert rows[0]["scores"] == [4.0, 10.0] and rows[1]["scores"] == [30.0, 50.0]
    assert rows[1]["mean"] == pytest.approx(40.0) and rows[1]["std"] == pytest.approx(np.std([30, 50], ddof=1))
    assert rows[1]["q_ratio"] == [pytest.approx(250.0 / 200.0)] * 2
    lines = d4rl_report_tables.sensitivity_section({"sensitivity": [entry]}, runs, plan_of([*base, *study]))
    text = "\n".join(lines)
    assert "| cvp_sac | 3e-05 * | 0: 4.0, 1: 10.0 |" in text and "| cvp_sac | 0.0003 | 0: 30.0, 1: 50.0 | 40.0 ± 14.1 | 1.25, 1.25 |" in text
    # a study whose runs are not all done says so instead of a table
    missing = {"run_id": "x", "task": "hopper-medium", "groups": ["sens"], "status": "todo"}
    lines = d4rl_report_tables.sensitivity_section({"sensitivity": [entry]}, runs, plan_of([*base, *study], [missing]))
    assert "Not run (2 of 3 runs)." in lines
    assert d4rl_report_tables.sensitivity_section({}, runs, []) == []


def test_every_run_shows_the_loops_rate_without_evaluation_and_its_share_in_updates(tmp_path):
    timed = run_record("cvp_sac", "hopper-medium", 0, 30.0)
    timed.update(updates_per_s_excluding_eval=25.0,
                 loop_time_s={"updates": 6.0, "log": 0.5, "eval": 2.0, "checkpoint": 1.0, "other": 0.5, "total": 10.0})
    untimed = run_record("cvp_sac", "hopper-medium", 1, 30.0)          # recorded before the phase clock
    write_runs(tmp_path, [timed, untimed])
    d4rl_report.write(tmp_path, {"profile": "t", "claims": []}, plan_of([timed, untimed]), None, reps=REPS,
                      gpu_bench=tmp_path / "none.json")
    section = (tmp_path / "t.md").read_text().split("## Every run")[1]
    row = _row(section, timed["run_id"])
    assert row[4:7] == ["20.00", "25.00", "75.0"]        # 6 s of updates in the 10 - 2 s outside evaluation
    assert _row(section, untimed["run_id"])[5:7] == ["—", "—"]


def test_projection_names_the_calibration_machines_and_warns_when_they_differ():
    amx = {"cpu": "Intel Xeon", "logical_cores": 4, "units": "amx"}
    avx2 = {"cpu": "AMD EPYC", "logical_cores": 2, "units": "avx2"}
    plan = [{"run_id": "cql__t__default__seed0", "algorithm": "cql", "task": "t", "groups": ["table1"], "seed": 0,
             "steps": 100, "label": "default", "status": "todo", "reason": None}]

    def calib(alg, m):
        return {"algorithm": alg, "groups": ["calibration"], "updates_per_s": 5.0, **({"machine": m} if m else {})}

    same = "\n".join(d4rl_report_tables.projection_section({"a": calib("cql", avx2), "b": calib("sac", avx2)}, plan,
                                                    Path("/nonexistent")))
    assert "Measured on: AMD EPYC (2 logical cores, avx2): cql, sac." in same and "different machines" not in same
    mixed = "\n".join(d4rl_report_tables.projection_section({"a": calib("cql", amx), "b": calib("sac", avx2),
                                                      "c": calib("iql", None)}, plan, Path("/nonexistent")))
    assert "Intel Xeon (4 logical cores, amx): cql" in mixed and "not recorded: iql" in mixed
    assert "different machines" in mixed


def test_machine_reads_the_cpu_model_and_its_widest_units(tmp_path, monkeypatch):
    import builtins

    from impls.common import provenance

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu sse2 avx2 avx512f amx_tile\n"
                       "processor\t: 1\nmodel name\t: Other\n")
    real_open = builtins.open
    monkeypatch.setattr(builtins, "open", lambda path, *a, **k: real_open(cpuinfo if path == "/proc/cpuinfo" else path,
                                                                        *a, **k))
    m = provenance.machine()
    assert m["cpu"] == "Test CPU 9000" and m["units"] == "amx"
    cpuinfo.write_text("model name\t: Plain\nflags\t\t: fpu sse2 avx2\n")
    assert provenance.machine()["units"] == "avx2"
    assert provenance.machine_line(None) == "not recorded"
