"""The D4RL planner (impls/experiments/d4rl.py): settings per run from Table 4 and the profile's
layers, runs shared between groups, data that is missing, the full protocol's size."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from impls.common import stability
from impls.data import sources
from impls.experiments import d4rl, d4rl_profiles

PAPER = Path(__file__).resolve().parents[1] / "reports" / "paper"


def _profile(**groups):
    return {"profile": "test", "steps": 100, "eval_every": 50, "eval_episodes": 1, "seeds": [0, 1],
            "datasets": {"hopper-medium": {"id": "forged/hopper-medium-v0", "size": 500}},
            "groups": groups}


@pytest.fixture(autouse=True)
def _empty_data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "datasets"))


def test_full_profile_is_the_papers_protocol():
    prof = d4rl.load_profile("full")
    planned = d4rl.plan(prof, resolve_data=False)
    table1 = [r for r in planned if "table1" in r.groups]
    # Table 1: 15 tasks x 6 algorithms x 5 seeds, 1M updates, evaluation every 5k with 10 episodes (App. G)
    with open(PAPER / "table1_d4rl.csv") as fh:
        n_tasks = sum(1 for row in csv.DictReader(fh) if row["Task"] != "Average")
    assert len(table1) == n_tasks * 6 * 5
    assert {r.settings["steps"] for r in planned} == {1_000_000}
    assert {(r.settings["eval_every"], r.settings["eval_episodes"]) for r in planned} == {(5000, 10)}
    assert {r.settings["actor_hidden"] == [256, 256, 256] for r in planned if r.algorithm in ("cvp_sac", "sac", "cql")} == {True}


def test_cvp_runs_take_table_4s_alpha_and_mu_q():
    planned = d4rl.plan(d4rl.load_profile("full"), resolve_data=False)
    with open(PAPER / "table4_cvp_hyperparameters.csv") as fh:
        table4 = {row["Task"]: row for row in csv.DictReader(fh)}
    seen = 0
    for r in planned:
        if r.algorithm == "cvp_sac" and r.label == "default":
            row = table4[r.task]
            assert r.settings["alpha"] == pytest.approx(float(row["alpha"]))
            mu = row["mu_Q"]
            assert (r.settings["mu_q"] == "rp") if mu == "RP" else (float(r.settings["mu_q"]) == float(mu))
            seen += 1
    assert seen == 15 * 5


def test_identical_runs_are_shared_between_groups_and_labels_name_what_differs():
    prof = _profile(table1={"tasks": ["hopper-medium"], "algorithms": ["cvp_sac"]},
                    sweep={"tasks": ["hopper-medium"], "algorithms": ["cvp_sac"],
                           "sweep": {"alpha": [5e-4, 1e-2]}, "seeds": [0]})
    planned = {r.run_id: r for r in d4rl.plan(prof)}
    # hopper-medium's Table 4 alpha is 5e-4: the sweep's 5e-4 point is the Table 1 run
    shared = planned["cvp_sac__hopper-medium__default__seed0"]
    assert shared.groups == ("table1", "sweep")
    assert planned["cvp_sac__hopper-medium__default__seed1"].groups == ("table1",)
    assert planned["cvp_sac__hopper-medium__alpha=0.01__seed0"].settings["alpha"] == 1e-2
    assert len(planned) == 3


def test_two_groups_making_one_run_id_with_other_settings_is_an_error():
    prof = _profile(a={"tasks": ["hopper-medium"], "algorithms": ["sac"], "label": "x"},
                    b={"tasks": ["hopper-medium"], "algorithms": ["sac"], "label": "x", "steps": 7})
    with pytest.raises(ValueError, match="different settings"):
        d4rl.plan(prof)


def test_bad_profiles_say_what_is_wrong():
    with pytest.raises(ValueError, match="unknown algorithm"):
        d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["ppo"]}))
    with pytest.raises(ValueError, match="no entry under 'datasets'"):
        d4rl.plan(_profile(g={"tasks": ["walker2d-medium"], "algorithms": ["sac"]}))
    with pytest.raises(ValueError, match="unknown setting"):
        d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["sac"], "sweep": {"alpah": [1.0]}}))
    with pytest.raises(ValueError, match="unknown d4rl profile"):
        d4rl.load_profile("huge")


def test_more_updates_continue_a_run_other_settings_start_a_new_one():
    base = d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["sac"], "seeds": [0]}))[0]
    longer = d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["sac"], "seeds": [0], "steps": 200}))[0]
    other = d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["sac"], "seeds": [0],
                                  "overrides": {"sac": {"critic_lr": 1e-4}}}))[0]
    assert longer.fingerprint != base.fingerprint and longer.work_key == base.work_key
    assert other.work_key != base.work_key


def test_missing_data_blocks_its_runs_with_how_to_get_it(tmp_path):
    prof = _profile(g={"tasks": ["hopper-expert"], "algorithms": ["sac"]})
    prof["datasets"]["hopper-expert"] = ["hopper-expert-v2", "forged/hopper-expert-v0"]
    planned = d4rl.plan(prof)
    assert all(r.blocked for r in planned)
    note = planned[0].data_note
    assert "hopper-expert-v2" in note and "cvp-train-behaviour" in note   # D4RL file missing, no expert policy
    summary = d4rl.plan_summary(planned, tmp_path)
    assert {s["status"] for s in summary} == {"blocked"} and d4rl.as_runs(planned) == []


def test_forgeable_data_is_planned_as_forged():
    planned = d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["sac"]}))
    assert not planned[0].blocked and planned[0].dataset["id"] == "forged/hopper-medium-v0"
    assert "forged on first use" in planned[0].data_note


def test_supportable_q_is_the_best_discounted_suffix_return():
    rng = np.random.default_rng(3)
    r = rng.normal(size=40)
    ends = np.zeros(40, bool)
    ends[[9, 25, 39]] = True                              # three trajectories
    terminals, timeouts = ends & (np.arange(40) != 25), ends & (np.arange(40) == 25)
    gamma, best, suffixes = 0.9, -np.inf, []
    for i in range(40):                                   # brute force: each suffix's return
        j, g, k = i, 0.0, 0
        while True:
            g += gamma ** k * r[j]
            if ends[j]:
                break
            j, k = j + 1, k + 1
        best = max(best, g)
        suffixes.append(g)
    assert stability.supportable_q(r, terminals, timeouts, gamma) == pytest.approx(best)
    np.testing.assert_allclose(stability.returns_to_go(r, terminals, timeouts, gamma), suffixes)   # each transition's


def test_an_extending_profile_adds_runs_and_keeps_every_base_run(tmp_path, monkeypatch):
    """``extends``: the sensitivity profile is quick plus new runs; quick's runs keep their ids and
    fingerprints (so their run files are shared), and the added groups each change one setting."""
    quick = {r.run_id: r for r in d4rl.plan(d4rl.load_profile("quick"), resolve_data=False)}
    sens = {r.run_id: r for r in d4rl.plan(d4rl.load_profile("sensitivity"), resolve_data=False)}
    assert set(quick) < set(sens)
    assert all(sens[k].fingerprint == quick[k].fingerprint for k in quick)
    added = [sens[k] for k in set(sens) - set(quick)]
    assert added and all(len(r.sweep) == 1 for r in added)
    prof = d4rl.load_profile("sensitivity")
    assert prof["profile"] == "sensitivity" and "extends" not in prof
    assert {e["group"] for e in prof["sensitivity"]} <= set(prof["groups"])
    assert [c["id"] for c in prof["claims"]] == [c["id"] for c in d4rl.load_profile("quick")["claims"]]

    # an extension may not redefine a base group, nor change a setting every base run reads
    monkeypatch.setattr(d4rl_profiles, "PROFILE_DIR", tmp_path)
    (tmp_path / "base.yaml").write_text("steps: 10\nseeds: [0]\ndatasets: {hopper-medium: {id: forged/hopper-medium-v0}}\n"
                                        "groups: {g: {tasks: [hopper-medium], algorithms: [sac]}}\n")
    (tmp_path / "clash.yaml").write_text("extends: base\ngroups: {g: {tasks: [hopper-medium], algorithms: [cql]}}\n")
    (tmp_path / "steps.yaml").write_text("extends: base\nsteps: 20\n")
    with pytest.raises(ValueError, match=r"groups \['g'\] already in profile 'base'"):
        d4rl.load_profile("clash")
    with pytest.raises(ValueError, match=r"sets \['steps'\]"):
        d4rl.load_profile("steps")


def test_data_presence_is_checked_without_reading_the_data(tmp_path, monkeypatch):
    """Planning the full profile must not load 15 datasets: a D4RL file's existence or a Minari
    dataset's metadata decides presence (here both are placeholders no loader could read)."""
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    assert not sources.is_present({"id": "walker2d-medium-v2"}) and not sources.is_present({"id": "mujoco/walker2d/medium-v0"})
    (tmp_path / "d4rl").mkdir()
    (tmp_path / "d4rl" / "walker2d_medium-v2.hdf5").write_bytes(b"not an hdf5 file")
    meta = tmp_path / "minari" / "mujoco" / "walker2d" / "medium-v0" / "data"
    meta.mkdir(parents=True)
    (meta / "metadata.json").write_text("{}")
    assert sources.is_present({"id": "walker2d-medium-v2"}) and sources.is_present({"id": "mujoco/walker2d/medium-v0"})


def test_a_setting_added_later_leaves_recorded_fingerprints_alone_at_its_old_value():
    """deep_configs.ADDED_SETTINGS: a run's settings now carry ``full_batch`` (added after the committed
    runs were made, all with minibatches); at False the fingerprint is the one the settings without it
    hash to, and True (a different run) changes it."""
    from dataclasses import replace

    (run,) = [r for r in d4rl.plan(_profile(g={"tasks": ["hopper-medium"], "algorithms": ["cvp_sac"]}),
                                   resolve_data=False) if r.seed == 0]
    assert run.settings["full_batch"] is False
    without = replace(run, settings={k: v for k, v in run.settings.items() if k != "full_batch"})
    assert run.fingerprint == without.fingerprint and run.work_key == without.work_key
    assert replace(run, settings={**run.settings, "full_batch": True}).fingerprint != run.fingerprint


def test_long_profile_is_table_1s_hopper_row_the_replay_pair_fig_10_and_a_width_check():
    """The long profile (issue 34): the six Table 1 algorithms on hopper-medium, 3 seeds x 100k updates,
    the SAC family at 3 x 128 (the quick profile's width; TD3+BC, IQL and BC at CORL's 2 x 256); CVP-SAC
    and SAC on hopper-medium-replay (3 x 100k); Fig. 10's three alphas on halfcheetah-medium, 2 seeds x
    100k; CVP-SAC and CQL at the paper's 3 x 256 over 20k updates, seed 0."""
    planned = d4rl.plan(d4rl.load_profile("long"), resolve_data=False)
    table1 = [r for r in planned if "table1" in r.groups]
    assert {(r.algorithm, r.seed) for r in table1} == {(a, s) for a in ("bc", "sac", "cql", "td3_bc", "iql", "cvp_sac")
                                                        for s in (0, 1, 2)}
    assert {r.task for r in table1} == {"hopper-medium"} and {r.settings["steps"] for r in table1} == {100_000}
    assert all(list(r.settings["actor_hidden"]) == [128] * 3 and list(r.settings["critic_hidden"]) == [128] * 3
               for r in table1 if r.algorithm in ("cvp_sac", "sac", "cql"))
    assert all(list(r.settings.get("critic_hidden", r.settings.get("hidden"))) == [256, 256]
               for r in table1 if r.algorithm in ("td3_bc", "iql", "bc"))
    replay = [r for r in planned if "table1_replay" in r.groups]
    assert {(r.algorithm, r.seed, r.task) for r in replay} == {(a, s, "hopper-medium-replay") for a in ("sac", "cvp_sac")
                                                                for s in (0, 1, 2)}
    assert all(r.dataset["id"].startswith("forged/") for r in planned)
    fig10 = [r for r in planned if "fig10" in r.groups]
    assert sorted((r.settings["alpha"], r.seed) for r in fig10) == [(a, s) for a in (1e-6, 1e-4, 1e-2) for s in (0, 1)]
    assert {r.task for r in fig10} == {"halfcheetah-medium"} and {r.settings["steps"] for r in fig10} == {100_000}
    width = [r for r in planned if "width_check" in r.groups]
    assert sorted((r.algorithm, r.seed, r.settings["steps"], tuple(r.settings["critic_hidden"])) for r in width) == [
        ("cql", 0, 20_000, (256,) * 3), ("cvp_sac", 0, 20_000, (256,) * 3)]
    assert {(r.settings["eval_every"], r.settings["eval_episodes"]) for r in planned} == {(5000, 10)}   # App. G
    assert len(planned) == 32


def test_seed_major_profiles_start_every_seed_0_run_before_any_seed_1_run():
    prof = _profile(table1={"tasks": ["hopper-medium"], "algorithms": ["sac", "cql"]})
    planned = d4rl.plan(prof, resolve_data=False)
    longest_first = d4rl.execution_order(planned, prof)
    assert [r.algorithm for r in longest_first][:2] == ["cql", "cql"]     # CQL's update costs more than SAC's
    by_seed = d4rl.execution_order(planned, {**prof, "seed_major": True})
    assert [(r.seed, r.algorithm) for r in by_seed] == [(0, "cql"), (0, "sac"), (1, "cql"), (1, "sac")]


def test_only_runs_the_planned_runs_whose_id_matches_and_an_unmatched_pattern_is_an_error(tmp_path, monkeypatch):
    """``reproduce d4rl --only PATTERN``: the runs to do that match one of the shell patterns are handed
    to the executor, no others; a pattern matching nothing is refused before anything runs."""
    from impls.experiments import d4rl_report, runs

    prof = _profile(table1={"tasks": ["hopper-medium"], "algorithms": ["sac", "cql"]})
    monkeypatch.setattr(d4rl, "load_profile", lambda name: dict(prof))
    handed = []
    monkeypatch.setattr(runs, "execute_plan", lambda work, *a, **k: handed.extend(r.run_id for r in work) or [])
    monkeypatch.setattr(runs, "make_executor", lambda *a, **k: None)
    monkeypatch.setattr(d4rl_report, "write", lambda *a, **k: tmp_path / "report.md")
    d4rl.run(tmp_path / "out", profile="quick", only=["cql__*", "*__seed1"], echo=lambda m: None)
    every = [r.run_id for r in d4rl.plan(prof, resolve_data=False)]
    expected = {i for i in every if i.startswith("cql__") or i.endswith("__seed1")}
    assert set(handed) == expected and len(handed) == 3          # cql s0, cql s1, sac s1 of the four
    with pytest.raises(ValueError, match="no planned run"):
        d4rl.run(tmp_path / "out", profile="quick", only=["td3_bc__*"], echo=lambda m: None)


def test_only_is_refused_for_more_than_one_experiment(capsys):
    from impls.experiments import reproduce

    with pytest.raises(SystemExit):
        reproduce.main(["all", "--only", "cql__*"])
    assert "--only selects run ids of one experiment" in capsys.readouterr().err


def test_only_matching_nothing_is_a_usage_error_without_traceback(capsys, tmp_path):
    """``reproduce d4rl --only PATTERN`` that matches no planned id exits 2 with one line naming the
    pattern and where the ids are listed, and runs nothing (the report-only path, so no training)."""
    from impls.experiments import reproduce

    rc = reproduce.main(["d4rl", "--profile", "quick", "--report-only", "--only", "no_such_algorithm__*",
                         "--out", str(tmp_path)])
    err = capsys.readouterr().err
    made = {p.name for p in tmp_path.rglob("*") if p.is_file()}
    assert rc == 2 and made <= {"plan_quick.json"}              # the plan only: no run file, no report
    assert "no_such_algorithm__*" in err and "--plan-only lists them all" in err and "Traceback" not in err
