"""What the D4RL report reads: the run files and the paper's numbers, selected and put into words.

The run files are ``runs/*.json`` (the run-file contract of the D4RL planner, one record each);
the paper's numbers are ``impls/paper/*.csv`` (linked from ``reports/paper/``). Here: loading
them, Table 1's rows and columns, the selections of runs that the claims, the tables and the
figures share (Table 1's runs, a group's, by a setting's value), and the short phrases every
section writes about a set of runs. The layer under :mod:`impls.experiments.d4rl_report_claims`,
:mod:`impls.experiments.d4rl_report_figures` and :mod:`impls.experiments.d4rl_report_tables`;
:mod:`impls.experiments.d4rl_report` assembles the report from them.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from impls import resources

PAPER_DIR = resources.paper_dir()   # impls/paper/ (shipped in the wheel; reports/paper/ links to it)

# Table 1's rows in the paper's order, with the paper's abbreviations.
TABLE1_TASKS = [f"{env}-{kind}" for kind in ("random", "medium", "medium-replay", "medium-expert", "expert")
                for env in ("halfcheetah", "hopper", "walker2d")]
_ABBREVIATIONS = {"random": "r", "medium": "m", "medium-replay": "m-r", "medium-expert": "m-e", "expert": "e"}
# Algorithm -> Table 1 column, in the paper's column order.
TABLE1_COLUMNS = {"bc": "BC", "sac": "SAC", "cql": "CQL", "td3_bc": "TD3+BC", "iql": "IQL",
                  "cvp_sac": "CVP-SAC (ours)"}
OURS = "cvp_sac"
TABLE1_GROUP = "table1"  # a group named table1, or table1_<anything>, makes Table 1 cells
DEFAULT_LABEL = "default"
CALIBRATION_GROUP = "calibration"
#: Table 3: the paper's deep runs train for 1M updates
PAPER_UPDATES = 1_000_000


def in_table1(groups) -> bool:
    return any(g == TABLE1_GROUP or g.startswith(TABLE1_GROUP + "_") for g in groups)


def paper_task_name(task: str) -> str:
    """'hopper-medium-replay' -> 'hopper-m-r' (Table 1's row names)."""
    env, _, kind = task.partition("-")
    if kind not in _ABBREVIATIONS:
        raise ValueError(f"task {task!r}: not one of Table 1's dataset kinds {sorted(_ABBREVIATIONS)}")
    return f"{env}-{_ABBREVIATIONS[kind]}"


# ----------------------------------------------------------------------------- inputs

def load_runs(runs_dir: Path) -> dict[str, dict]:
    runs = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        record = json.loads(path.read_text())
        if "run_id" not in record:
            raise ValueError(f"{path}: not a run file (no run_id)")
        runs[record["run_id"]] = record
    return runs


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def parse_mean_std(cell: str) -> tuple[float, float | None]:
    """'72.2±20.0' -> (72.2, 20.0); '49.6' -> (49.6, None)."""
    mean, _, std = cell.strip().partition("±")
    return float(mean), (float(std) if std else None)


def paper_table1(paper_dir: Path = PAPER_DIR) -> dict[str, dict[str, tuple[float, float | None]]]:
    """{paper task name or 'Average': {algorithm: (mean, std)}} from table1_d4rl.csv."""
    rows = read_csv(Path(paper_dir) / "table1_d4rl.csv")
    return {row["Task"]: {alg: parse_mean_std(row[col]) for alg, col in TABLE1_COLUMNS.items()} for row in rows}


# ----------------------------------------------------------------------------- run selection

def setting(run: dict, key: str):
    """A run's value of a setting: swept first (it is what the plan varied), then its algorithm
    config, then its run config (steps, eval_every, ...)."""
    if key in run.get("sweep", {}):
        return run["sweep"][key]
    value = run.get("config", {}).get(key)
    return value if value is not None else run.get("run", {}).get(key)


def table1_runs(runs: dict, algorithm: str, task: str) -> list[dict]:
    """The default-label runs of (algorithm, task) in the table1 group, sorted by seed."""
    return sorted((r for r in runs.values() if r["algorithm"] == algorithm and r["task"] == task
                   and r.get("label") == DEFAULT_LABEL and in_table1(r.get("groups", []))),
                  key=lambda r: r["seed"])


def group_runs(runs: dict, group: str, task: str | None = None) -> list[dict]:
    return sorted((r for r in runs.values() if group in r.get("groups", []) and (task is None or r["task"] == task)),
                  key=lambda r: (r["algorithm"], r.get("label", ""), r["seed"]))


def table1_ours(runs: dict) -> dict[str, dict[str, list[dict]]]:
    """{task: {algorithm: runs}} for every Table 1 (algorithm, task) with runs."""
    out = defaultdict(dict)
    for task in TABLE1_TASKS:
        for alg in TABLE1_COLUMNS:
            rs = table1_runs(runs, alg, task)
            if rs:
                out[task][alg] = rs
    return dict(out)


def by_value(rs: list[dict], key: str) -> dict:
    groups = defaultdict(list)
    for r in rs:
        groups[setting(r, key)].append(r)
    return dict(groups)


def alpha_groups(rs: list[dict]) -> dict[float, list[dict]]:
    """Runs by their alpha as a float (a plan may write the swept value as "1e-06")."""
    groups = defaultdict(list)
    for r in rs:
        alpha = setting(r, "alpha")
        if alpha is None:
            raise ValueError(f"run {r['run_id']}: no alpha in its sweep or config")
        groups[float(alpha)].append(r)
    return dict(groups)


def is_rp(value) -> bool:
    return isinstance(value, str) and value.lower() == "rp"


def score_matrix(runs: dict, algorithm: str, tasks: list[str]) -> np.ndarray | None:
    """(seeds, tasks) normalised score / 100 over the seeds scored on every task; None if there are none."""
    per_task = {t: {r["seed"]: r["final_score"] for r in table1_runs(runs, algorithm, t)
                    if r.get("final_score") is not None} for t in tasks}
    seeds = sorted(set.intersection(*(set(d) for d in per_task.values()))) if tasks else []
    if not seeds:
        return None
    return np.array([[per_task[t][s] / 100.0 for t in tasks] for s in seeds])


# ----------------------------------------------------------------------------- numbers and phrases

def final_scores(rs: list[dict]) -> list[float]:
    return [float(r["final_score"]) for r in rs if r.get("final_score") is not None]


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1, as the paper's Table 1); std 0 for one value."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan, math.nan
    return float(values.mean()), (float(values.std(ddof=1)) if values.size > 1 else 0.0)


def q_ratio_max(run: dict) -> float | None:
    """max over training of q1_max / supportable_q (> 1: Q above any return the data supports)."""
    q = [v for v in run.get("diagnostics", {}).get("q1_max", []) if v is not None]
    sup = run.get("supportable_q")
    if not q or not sup:
        return None
    return float(np.max(q)) / float(sup)


def last_logged(run: dict, key: str):
    values = [v for v in run.get("diagnostics", {}).get(key, []) if v is not None]
    return float(values[-1]) if values else None


def cell_text(text) -> str:
    """Free text (a divergence reason, the paper's words) made safe inside a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def fmt(x, digits=1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{digits}f}"


def fmt_ms(values) -> str:
    if len(values) == 0:
        return "—"
    m, s = mean_std(values)
    return f"{m:.1f}±{s:.1f}"


def fmt_updates(n) -> str:
    n = int(n)
    if n >= 1_000_000 and n % 1_000_000 == 0:
        return f"{n // 1_000_000}M"
    if n >= 1000 and n % 1000 == 0:
        return f"{n // 1000}k"
    return str(n)


def planned_updates(r: dict) -> int:
    return int(r.get("run", {}).get("steps", r["updates"]))


def critic_widths(r: dict) -> str:
    """The critic's hidden layers, e.g. '3×256' (IQL/BC: their one ``hidden``)."""
    cfg = r.get("config", {})
    hidden = cfg.get("critic_hidden", cfg.get("hidden"))
    if not hidden:
        return ""
    hidden = list(hidden)
    return f"{len(hidden)}×{hidden[0]}" if len(set(hidden)) == 1 else "-".join(str(h) for h in hidden)


def describe_runs(rs: list[dict]) -> str:
    """The runs' budget: '2 seeds × 15k updates (1.5% of the paper's 1M), 3×128 networks, forged'
    (+ how many diverged or have no score)."""
    if not rs:
        return "—"
    planned = sorted({planned_updates(r) for r in rs})
    sources = sorted({str(r.get("dataset", {}).get("source", "?")) for r in rs})
    widths = sorted({critic_widths(r) for r in rs} - {""})
    seeds = len({r["seed"] for r in rs})
    share = "/".join(f"{p / PAPER_UPDATES:.1%}".replace(".0%", "%") for p in planned)
    text = (f"{seeds} seed{'s' if seeds != 1 else ''} × {'/'.join(fmt_updates(p) for p in planned)} updates "
            f"({share} of the paper's {fmt_updates(PAPER_UPDATES)}), "
            + (f"{'/'.join(widths)} networks, " if widths else "") + '/'.join(sources))
    n_div = sum(1 for r in rs if r.get("diverged"))
    n_none = sum(1 for r in rs if r.get("final_score") is None)
    if n_div:
        text += f"; {n_div} diverged"
    if n_none:
        text += f"; {n_none} without a score"
    return text
