"""The GP experiment's run plan (impls/experiments/gp.py): the extended mountain-car study of
--profile full, and that the runs committed in reports/gp/runs stay valid (same fingerprints)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from impls.experiments import gp

RUNS = Path(__file__).resolve().parents[1] / "reports" / "gp" / "runs"


@pytest.fixture(scope="module")
def configs():
    return gp.load_config("mountain_car", smoke=False), gp.load_config("maze", smoke=False)


def test_committed_default_runs_keep_their_fingerprints(configs):
    """A change to the plan must not make the committed default runs stale (they would all be redone)."""
    checked = 0
    for spec, cfg in gp.plan(*configs, profile="default"):
        path = RUNS / f"{spec.run_id}.json"
        if path.exists():
            assert json.loads(path.read_text())["fingerprint"] == spec.fingerprint(cfg), spec.run_id
            checked += 1
    assert checked > 0


def test_default_profile_has_no_extended_runs(configs):
    specs = [s for s, _ in gp.plan(*configs, profile="default")]
    assert not [s for s in specs if s.params.get("actor_init") == "bc" or s.params.get("td3")]
    assert not [s for s in specs if s.kind == "mc_td3" and s.params.get("variant")]


def test_default_profile_is_the_short_one_and_full_has_every_seed(configs):
    """The default profile (about 20 min on 2 cores): the deep rows at deep.default_seeds, our
    configuration of the SAC rows with them, no other variant, no mountain-car naive TD3 (50,000
    full-batch updates); profile full: every deep seed, every variant, naive TD3 with full.td3_seeds."""
    mc, maze = configs
    deep = maze["deep"]
    default = [s for s, _ in gp.plan(*configs, profile="default")]
    full = [s for s, _ in gp.plan(*configs, profile="full")]
    ours = {f"{alg}_{deep['entropy_study']['our_configuration']}" for alg in deep["entropy_study"]["algorithms"]}
    main = [s for s in default if s.kind == "maze_deep" and not s.params.get("variant")]
    assert Counter(s.params["algorithm"] for s in main) == {alg: len(deep["default_seeds"]) for alg in deep["algorithms"]}
    assert {s.seed for s in default if s.kind == "maze_deep"} == set(deep["default_seeds"])
    assert {s.params.get("variant") for s in default if s.kind == "maze_deep"} - {None} == ours
    assert not [s for s in default if s.kind == "mc_td3"] and mc["td3_seeds"] == []
    main_full = [s for s in full if s.kind == "maze_deep" and not s.params.get("variant")]
    assert Counter(s.params["algorithm"] for s in main_full) == {alg: len(deep["seeds"]) for alg in deep["algorithms"]}
    for name, variant in deep["variants"].items():
        assert {s.seed for s in full if s.params.get("variant") == name} == set(variant.get("seeds", deep["seeds"]))
    assert {s.seed for s in full if s.kind == "mc_td3" and not s.params.get("variant")} == set(mc["full"]["td3_seeds"])
    assert {s.run_id for s in default} <= {s.run_id for s in full}


def test_full_profile_covers_every_cell_with_the_configured_seeds(configs):
    mc, _ = configs
    full, sens = mc["full"], mc["sensitivity"]
    specs = [s for s, _ in gp.plan(*configs, profile="full")]
    cvp = [s for s in specs if s.kind == "mc_cvp" and s.framework == "torch"]
    # actor initialisation x expert x actor input at kappa = 1: every configured seed in every cell
    cells = Counter((s.params["expert"], s.params["actor_input"], s.params.get("actor_init", "random"))
                    for s in cvp if s.params["kappa"] == 1.0 and s.seed in full["sensitivity_seeds"])
    for expert in sens["experts"]:
        for actor_input in sens["actor_inputs"]:
            for actor_init in full["actor_inits"]:
                assert cells[(expert, actor_input, actor_init)] == len(full["sensitivity_seeds"])
    # the sweep: every kappa, both input scalings, every sweep seed, random initialisation
    for actor_input in full["sweep_actor_inputs"]:
        for kappa in mc["sweep_kappas"]:
            seeds = {s.seed for s in cvp if s.params["kappa"] == float(kappa) and s.params["actor_input"] == actor_input
                     and s.params["expert"] == mc["expert"] and "actor_init" not in s.params}
            assert set(full["sweep_seeds"]) <= seeds, (actor_input, kappa)
    # naive TD3: App. D's settings with td3_seeds, each variant with its override and td3_variant_seeds
    td3 = [s for s in specs if s.kind == "mc_td3"]
    assert {s.seed for s in td3 if "variant" not in s.params} == set(full["td3_seeds"]) | set(mc["td3_seeds"])
    for name, variant in full["td3_variants"].items():
        rs = [s for s in td3 if s.params.get("variant") == name]
        assert {s.seed for s in rs} == set(full["td3_variant_seeds"])
        assert all(s.params["steps"] == variant["steps"] and s.params["td3"] == variant.get("overrides", {}) for s in rs)
        assert all(s.params.get("n_trajectories", mc["n_trajectories"]) == variant.get("n_trajectories", mc["n_trajectories"])
                   for s in rs)
    assert len({s.run_id for s in specs}) == len(specs)      # every run has its own file name


def test_smoke_config_runs_the_extended_kinds_in_the_default_profile():
    mc, maze = gp.load_config("mountain_car", smoke=True), gp.load_config("maze", smoke=True)
    specs = [s for s, _ in gp.plan(mc, maze, profile="default")]
    assert any(s.params.get("actor_init") == "bc" for s in specs)
    assert {s.params.get("variant") for s in specs if s.kind == "mc_td3"} >= set(mc["full"]["td3_variants"])
    assert all(s.params["steps"] <= 200 for s in specs if s.kind == "mc_td3")


def test_unknown_settings_are_refused(configs):
    mc, maze = configs
    bad = {**mc, "full": {**mc["full"], "actor_inits": ["random", "pretrained"]}}
    with pytest.raises(ValueError, match="unknown actor_init 'pretrained'"):
        gp.plan(bad, maze, profile="full")
    bad = {**mc, "full": {**mc["full"], "td3_variants": {"x": {"steps": 10, "lr": 1.0}}}}
    with pytest.raises(ValueError, match="unknown keys"):
        gp.plan(bad, maze, profile="full")
    spec = gp.RunSpec("mc_cvp", "jax", 0, {"kappa": 1.0, "expert": "proportional", "actor_input": "raw",
                                           "actor_init": "bc", "bc_steps": 5, "bc_lr": 1e-3})
    with pytest.raises(ValueError, match="'bc' with torch"):
        gp._mc_actor_init(spec, mc, None, None)


def test_a_maze_runs_estimate_counts_the_steps_it_trains_with():
    """The estimate's step count is the run's own: common, then per-algorithm, then variant settings
    (the same merge the run trains with)."""
    cfg = {"deep": {"common": {"steps": 1000}, "per_algorithm": {"cvp_td3": {"steps": 3000}},
                    "variants": {"long": {"algorithm": "cvp_sac", "overrides": {"steps": 5000}}}}}
    rate = gp.MAZE_DEEP_S_PER_UPDATE

    def spec(algorithm, variant=None):
        return gp.RunSpec("maze_deep", "torch", 0, {"algorithm": algorithm, "dataset": "goal_directed",
                                                     **({"variant": variant} if variant else {})})

    assert gp.estimated_core_s(spec("cvp_sac"), cfg) == pytest.approx(rate["cvp_sac"] * 1000)
    assert gp.estimated_core_s(spec("cvp_td3"), cfg) == pytest.approx(rate["cvp_td3"] * 3000)
    assert gp.estimated_core_s(spec("cvp_sac", "long"), cfg) == pytest.approx(rate["cvp_sac"] * 5000)
    assert gp.maze_deep_settings(spec("cvp_td3"), cfg) == {"steps": 3000}
