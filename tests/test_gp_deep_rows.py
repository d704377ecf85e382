"""The App. F deep maze rows (impls/experiments/gp.py, gp_report_*.py): the evaluation every eval_every
updates through the trainer's evaluator, the dataset they read, and the report's rows, entropy table and
stale-run filter on hand-made records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from impls.envs import maze
from impls.experiments import gp, gp_report_claims, gp_report_figures, gp_report_runs, gp_report_tables


class _Policy:
    """A stand-in agent: ``act`` only."""

    def __init__(self, fn):
        self.act = fn


def _goal_directed(states):
    s = np.atleast_2d(states)
    return np.where((s[:, 0] < 2.0)[:, None], [[0.6, 0.0]], [[0.0, -0.6]])


def test_evaluation_of_a_policy_that_follows_the_data():
    """Right while x < 2, then down: from each of the 75 strip states the goal in the support; checked
    by stepping the environment here."""
    ev = gp.maze_deep_evaluation(_Policy(_goal_directed), max_steps=50)
    assert ev["n_starts"] == 75 and ev["reached_goal"] == 75
    assert ev["support_fraction_mean"] == 1.0 and ev["support_fraction_min"] == 1.0
    assert (ev["probe_action_x"], ev["probe_action_y"]) == (0.0, -0.6)
    # independent count: walk every start with the environment's step
    from impls.data.gp_datasets import maze_grid_states

    starts = maze_grid_states()[~maze.in_goal(maze_grid_states())]
    reached = 0
    for s in starts:
        s = s[None]
        for _ in range(50):
            assert maze.in_support(s)[0]
            s, _, done = maze.step_dynamics(s, _goal_directed(s))
            if done[0]:
                reached += 1
                break
    assert reached == ev["reached_goal"]


def test_evaluation_of_a_policy_that_leaves_the_support():
    ev = gp.maze_deep_evaluation(_Policy(lambda s: np.tile([[-1.0, 1.0]], (len(np.atleast_2d(s)), 1))), max_steps=10)
    assert ev["reached_goal"] == 0 and ev["support_fraction_mean"] < 0.5


def test_deep_rows_evaluated_every_eval_every_updates(tmp_path):
    mz = gp.load_config("maze", smoke=True)
    mz["deep"] = {**mz["deep"], "common": {**mz["deep"]["common"], "steps": 20, "eval_every": 10, "log_every": 5,
                                           "checkpoint_every": 10, "batch_size": 16}}
    spec = gp.RunSpec("maze_deep", "torch", 0, {"algorithm": "td3", "dataset": mz["deep"]["dataset"]})
    record, _ = gp.execute_run(spec, mz, tmp_path)
    assert [e["step"] for e in record["evals"]] == [10, 20]
    last = record["evals"][-1]
    assert (last["reached_goal"], last["support_fraction_mean"]) == (record["reached_goal"], record["support_fraction_mean"])
    assert record["probe_learned_action"] == [last["probe_action_x"], last["probe_action_y"]]
    assert record["n_transitions"] == 100
    # the trainer's metrics hold the same evaluations
    lines = [json.loads(x) for x in (tmp_path / spec.run_id / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines if m["kind"] == "eval"] == [10, 20]
    # a rerun with another dataset definition finds the old scratch directory and starts over
    (tmp_path / spec.run_id / "config.json").write_text(json.dumps({"fingerprint": "other"}))
    again, _ = gp.execute_run(spec, mz, tmp_path)
    assert again["evals"] == record["evals"]


def test_maze_runs_fingerprint_the_dataset_definition(monkeypatch):
    from impls.data import gp_datasets

    mz = gp.load_config("maze", smoke=False)
    spec = gp.RunSpec("maze_deep", "torch", 0, {"algorithm": "cvp_td3", "dataset": "goal_directed"})
    before = spec.fingerprint(mz)
    monkeypatch.setitem(gp_datasets.MAZE_DATASETS, "goal_directed", {"kind": "goal_directed", "goal_action": "down"})
    assert spec.fingerprint(mz) != before


def test_plan_deep_rows_read_the_gp_rows_dataset():
    mc, mz = gp.load_config("mountain_car", smoke=False), gp.load_config("maze", smoke=False)
    specs = [s for s, _ in gp.plan(mc, mz, "full")]
    deep = [s for s in specs if s.kind == "maze_deep"]
    assert {s.params["dataset"] for s in deep} == {"goal_directed"} <= set(mz["datasets"])
    main = [s for s in deep if not s.params.get("variant")]
    assert len(main) == len(mz["deep"]["algorithms"]) * len(mz["deep"]["seeds"]) and len(mz["deep"]["seeds"]) >= 3
    full = [s for s, _ in gp.plan(mc, mz, "full") if s.kind == "maze_deep" and "_ent_" in s.params.get("variant", "")]
    study = mz["deep"]["entropy_study"]
    for alg in study["algorithms"]:
        cells = {s.params["variant"] for s in full if s.params["algorithm"] == alg}
        assert f"{alg}_{study['our_configuration']}" in cells
        for cell in cells:
            assert {s.seed for s in full if s.params["variant"] == cell} == set(mz["deep"]["seeds"])


# ------------------------------------------------------------------------------- the report

def _record(alg, seed, reached, support_min, action, variant=None, coef=None):
    r = {"run_id": f"{alg}_{variant}_{seed}", "kind": "maze_deep", "algorithm": alg, "framework": "torch",
         "seed": seed, "reached_goal": reached, "n_starts": 75, "support_fraction_mean": (1 + support_min) / 2,
         "support_fraction_min": support_min, "probe_learned_action": list(action), "probe_dataset_action": [0.0, -0.6],
         "steps": 3000, "params": {"algorithm": alg, "dataset": "goal_directed", **({"variant": variant} if variant else {})},
         "evals": [{"step": 500, "reached_goal": reached // 2, "support_fraction_mean": 0.5, "probe_action_x": 0.0,
                    "probe_action_y": 0.0}, {"step": 3000, "reached_goal": reached, "support_fraction_mean": 0.9,
                                              "probe_action_x": action[0], "probe_action_y": action[1]}]}
    if coef is not None:
        r["entropy_coef_last"] = coef
    return r


@pytest.fixture()
def maze_cfg():
    return gp.load_config("maze", smoke=False)


def _runs(*records):
    return {r["run_id"]: r for r in records}


def test_rows_paper_settings_and_our_configuration(maze_cfg):
    ours = maze_cfg["deep"]["entropy_study"]["our_configuration"]
    runs = _runs(*[_record("cvp_sac", s, 40, 0.1, (0.0, -0.05), coef=0.95) for s in range(3)],
                 *[_record("cvp_sac", s, 75, 1.0, (0.0, -0.6), variant=f"cvp_sac_{ours}") for s in range(3)],
                 *[_record("sac", s, 70, 0.02, (0.1, -0.4)) for s in range(3)],
                 *[_record("cvp_td3", s, 75, 1.0, (0.05, -0.55)) for s in range(3)],
                 *[_record("td3", s, 25, 0.02, (1.0, -1.0)) for s in range(3)])
    rows = {r["claim"]: r["reproduced"] for r in gp_report_claims.deep_maze_rows(runs, maze_cfg)}
    cvp_sac = [(c, v) for c, v in rows.items() if c.startswith("Maze (Fig. 7e)")]
    assert [v for _, v in cvp_sac] == ["no", "yes"]          # stated settings fail, our configuration reproduces
    assert f"our configuration ({gp_report_runs.variant_text(maze_cfg, 'cvp_sac_' + ours)})" in cvp_sac[1][0]
    assert [v for c, v in rows.items() if c.startswith("Maze (Fig. 7g)")] == ["yes"]
    assert [v for c, v in rows.items() if c.startswith("Maze (Fig. 7h)")] == ["yes"]   # naive TD3 fails: as the paper
    assert [v for c, v in rows.items() if c.startswith("Maze (Fig. 8b)")] == ["no", "yes"]   # (0, -0.05) is not near
    assert [v for c, v in rows.items() if c.startswith("Maze (Fig. 8c)")] == ["yes"]
    assert [v for c, v in rows.items() if c.startswith("Maze (Fig. 8d)")] == ["yes"]        # (1, -1): unsupported


def test_entropy_table_and_statements(maze_cfg):
    runs = _runs(*[_record("cvp_sac", s, 40, 0.1, (0.0, -0.05), coef=0.95) for s in range(3)],
                 *[_record("cvp_sac", s, 75, 1.0, (0.0, -0.6), variant="cvp_sac_ent_fixed_0.1") for s in range(2)])
    table = gp_report_tables.entropy_table(runs, maze_cfg)
    fixed = next(line for line in table if line.startswith("| the entropy coefficient is fixed at 0.1 |"))
    assert "2 seeds, FEWER THAN 3" in fixed and "75/75" in fixed
    assert any("coefficient at the end 0.95" in line for line in table)
    assert all(line.count("|") == table[0].count("|") for line in table)     # no stray column separators
    text = "\n".join(gp_report_tables.deep_sensitivity_statements(runs, maze_cfg))
    assert "With the paper's stated settings we get 40/75" in text
    assert "when the entropy coefficient is fixed at 0.1" in text


def test_stale_runs_are_left_out():
    mc, mz = gp.load_config("mountain_car", smoke=False), gp.load_config("maze", smoke=False)
    spec, cfg = next((s, c) for s, c in gp.plan(mc, mz, "default") if s.kind == "maze_deep")
    good = {"run_id": spec.run_id, "fingerprint": spec.fingerprint(cfg)}
    old = {"run_id": "x", "fingerprint": "0"}
    full_plan = gp.plan(mc, mz, "full")
    runs, stale = gp_report_runs.current_runs({spec.run_id: good, "x": old}, full_plan)
    assert stale == [] and set(runs) == {spec.run_id, "x"}      # a file the plan does not make is kept
    runs, stale = gp_report_runs.current_runs({spec.run_id: {**good, "fingerprint": "0"}}, full_plan)
    assert stale == [spec.run_id] and not runs


def test_curves_figure(tmp_path, maze_cfg):
    runs = _runs(*[_record(alg, s, 75, 1.0, (0.0, -0.6)) for alg in gp_report_runs.DEEP_LABELS for s in range(3)])
    path = gp_report_figures.figure_maze_deep_curves(runs, tmp_path, maze_cfg)
    assert path is not None and path.exists()
