"""cvp-train's input validation (issue 22): every setting's range is checked before anything is
built or trained, by ``deep_configs.validate`` (which ``cvp-train`` and the training loop both
call), and a dataset's actions are checked against its environment's action space. ``cvp-train``
turns each into a one-line error naming the key and exits 2."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from impls.common import deep_configs as dc
from impls.common.training import train
from impls.data.offline import OfflineDataset, check_env_compatible
from impls.train import main

TINY = ["steps=20", "log_every=10", "eval_episodes=0", "checkpoint_every=10", "progress=false", "batch_size=16"]
NETS = {"iql": ["hidden=[8,8]"], "bc": ["hidden=[8,8]"]}


def maze_like(n: int = 100, actions=None, env: str | None = "cvp/ContinuousMaze-v0", seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 3, (n, 2))
    a = rng.uniform(-1, 1, (n, 2)) if actions is None else actions
    r = (rng.uniform(size=n) < 0.1).astype(float)
    out = dict(observations=s, actions=a, rewards=r, next_observations=s + 0.1, terminals=np.zeros(n),
               timeouts=np.zeros(n))
    if env is not None:
        out["env_id"] = np.array(env)
    return out


@pytest.fixture
def data_npz(tmp_path):
    path = tmp_path / "tiny.npz"
    np.savez(path, **maze_like())
    return path


def cli(args, data, out, capsys):
    algorithm = args[0]
    nets = NETS.get(algorithm, ["actor_hidden=[8,8]", "critic_hidden=[8,8]"])
    code = main([algorithm, "--dataset", str(data), "--set", *TINY, *nets, *args[1:], "--out", str(out)])
    return code, capsys.readouterr().err


# ---------------------------------------------------------------- the settings issue 22 lists

ISSUE_CASES = [
    # (cvp-train settings, the key the message must name, the value it must quote)
    (["cvp_sac", "alpha=inf"], "alpha", "inf"),
    (["cvp_sac", "mu_q=nan"], "mu_q", "nan"),
    (["cvp_sac", "mu_q=-inf"], "mu_q", "-inf"),
    (["cvp_sac", "tau=2"], "tau", "2.0"),
    (["cvp_sac", "tau=0"], "tau", "0.0"),
    (["cvp_sac", "divergence_q_factor=-1"], "divergence_q_factor", "-1.0"),
    (["cvp_sac", "divergence_q_factor=nan"], "divergence_q_factor", "nan"),
    (["cvp_sac", "log_std_min=5", "log_std_max=-5"], "log_std_min", "5.0"),
    (["iql", "log_std_min=2", "log_std_max=2"], "log_std_min", "2.0"),
    (["cvp_td3", "alpha=inf"], "alpha", "inf"),
]


@pytest.mark.parametrize("args,key,value", ISSUE_CASES, ids=[" ".join(c[0]) for c in ISSUE_CASES])
def test_cvp_train_rejects_the_issues_settings_before_training(args, key, value, data_npz, tmp_path, capsys):
    out = tmp_path / "run"
    code, err = cli(args, data_npz, out, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err                              # one line, no traceback
    assert lines[0].startswith("cvp-train: error: ")
    assert f"{key} must be" in lines[0]
    assert lines[0].endswith(f"got {value}") or f"got {key}={value} and " in lines[0], lines[0]
    assert not out.exists()                                  # nothing was built or written


def test_cvp_train_rejects_dataset_actions_outside_the_action_space(tmp_path, capsys):
    acts = np.random.default_rng(1).uniform(-1, 1, (100, 2))
    acts[37, 1] = 5.0                                        # the maze's action space is [-1, 1]^2
    path = tmp_path / "actions5.npz"
    np.savez(path, **maze_like(actions=acts))
    out = tmp_path / "run"
    code, err = cli(["cvp_sac"], path, out, capsys)
    assert code == 2
    line, = err.strip().splitlines()
    assert str(path) in line and "'actions'" in line and "index 37" in line and "actions[37][1] = 5.0" in line
    assert "[-1.0, 1.0]" in line
    assert not out.exists()


def test_dataset_actions_on_the_bounds_are_inside():
    acts = np.random.default_rng(1).uniform(-1, 1, (100, 2))
    acts[0] = [-1.0, 1.0]
    check_env_compatible(OfflineDataset(**maze_like(actions=acts, env=None), env_id="cvp/ContinuousMaze-v0"))


def test_dataset_without_an_environment_is_not_checked_against_one():
    check_env_compatible(OfflineDataset(**maze_like(actions=np.full((100, 2), 5.0), env=None)))


def test_dataset_dimension_mismatch_with_the_environment_is_named():
    arrays = maze_like(env=None)
    arrays["actions"] = np.zeros((100, 3))
    with pytest.raises(ValueError, match="field 'actions' has dimension 3, but the environment's actions have dimension 2"):
        check_env_compatible(OfflineDataset(**arrays, env_id="cvp/ContinuousMaze-v0"))


def test_max_action_beyond_the_environments_action_space_is_refused(data_npz, tmp_path, capsys):
    code, err = cli(["cvp_sac", "max_action=2"], data_npz, tmp_path / "run", capsys)
    assert code == 2 and "max_action must keep the actor inside cvp/ContinuousMaze-v0's action space" in err
    assert "got 2.0" in err


def test_a_valid_tiny_run_still_trains(data_npz, tmp_path, capsys):
    code, err = cli(["cvp_sac", "tau=1", "alpha=0", "gamma=0"], data_npz, tmp_path / "run", capsys)
    assert code == 0, err
    assert (tmp_path / "run" / "checkpoint.pt").exists()


# ---------------------------------------------------------------- validate(): every rule

FAMILY_OF_CONFIG = {dc.SACConfig: "sac", dc.TD3Config: "td3", dc.IQLConfig: "iql", dc.BCConfig: "bc"}

BAD = [
    # (config class, key, bad value, what the message must say)
    (dc.SACConfig, "actor_lr", 0.0, "finite and > 0"), (dc.SACConfig, "actor_lr", math.inf, "finite and > 0"),
    (dc.SACConfig, "critic_lr", -1e-3, "> 0"), (dc.SACConfig, "alpha_lr", math.nan, "> 0"),
    (dc.IQLConfig, "value_lr", 0.0, "> 0"), (dc.SACConfig, "max_action", -1.0, "> 0"),
    (dc.SACConfig, "state_norm_eps", 0.0, "> 0"), (dc.SACConfig, "cql_temp", 0.0, "> 0"),
    (dc.IQLConfig, "exp_adv_max", 0.0, "> 0"), (dc.RunConfig, "divergence_q_factor", 0.0, "> 0"),
    (dc.SACConfig, "tau", 1.5, "in (0, 1]"), (dc.IQLConfig, "tau", -0.1, "in (0, 1]"),
    (dc.TD3Config, "tau", math.nan, "in (0, 1]"),
    (dc.SACConfig, "alpha", -1e-4, ">= 0"), (dc.SACConfig, "alpha", math.inf, ">= 0"),
    (dc.SACConfig, "alpha_multiplier", -1.0, ">= 0"), (dc.SACConfig, "cql_alpha", -1.0, ">= 0"),
    (dc.TD3Config, "policy_noise", -0.2, ">= 0"), (dc.TD3Config, "noise_clip", math.inf, ">= 0"),
    (dc.TD3Config, "sigma_a", math.nan, ">= 0"), (dc.TD3Config, "bc_alpha", -2.5, ">= 0"),
    (dc.IQLConfig, "temperature", -3.0, ">= 0"),
    (dc.SACConfig, "log_std_multiplier", math.inf, "finite"), (dc.SACConfig, "log_std_offset", math.nan, "finite"),
    (dc.SACConfig, "cql_target_action_gap", math.nan, "finite"), (dc.SACConfig, "target_entropy", math.nan, "finite"),
    (dc.SACConfig, "mu_q", math.nan, "a finite number or 'rp'"), (dc.TD3Config, "mu_q", -math.inf, "finite"),
    (dc.SACConfig, "mu_q", "prior", "a finite number or 'rp'"),
    (dc.SACConfig, "cql_clip_diff_min", math.nan, "not NaN"),
    (dc.SACConfig, "gamma", 1.0, "in [0, 1)"), (dc.BCConfig, "gamma", -0.1, "in [0, 1)"),
    (dc.IQLConfig, "expectile", 1.0, "in (0, 1)"),
    (dc.SACConfig, "batch_size", 0, ">= 1"), (dc.SACConfig, "batch_size", 2.5, "an integer"),
    (dc.SACConfig, "n_samples", 0, ">= 1"), (dc.TD3Config, "n_samples", -1, ">= 1"),
    (dc.SACConfig, "cql_n_actions", 0, ">= 1"), (dc.TD3Config, "policy_freq", 0, ">= 1"),
    (dc.SACConfig, "target_update_period", 0, ">= 1"),
    (dc.RunConfig, "steps", 0, ">= 1"), (dc.RunConfig, "log_every", 0, ">= 1"), (dc.RunConfig, "eval_every", 0, ">= 1"),
    (dc.RunConfig, "checkpoint_every", 0, ">= 1"), (dc.RunConfig, "num_threads", 0, ">= 1"),
    (dc.RunConfig, "eval_episodes", -1, ">= 0"), (dc.RunConfig, "seed", -1, ">= 0"),
    (dc.SACConfig, "actor_hidden", (), "non-empty list of positive integers"),
    (dc.IQLConfig, "hidden", (256, 0), "positive integers"),
    (dc.SACConfig, "orthogonal_init", 1, "true or false"), (dc.RunConfig, "progress", "yes", "true or false"),
    (dc.SACConfig, "regulariser", "l2", "must be one of"), (dc.RunConfig, "framework", "tf", "must be one of"),
]


@pytest.mark.parametrize("cls,key,value,says", BAD, ids=[f"{c.__name__}.{k}={v!r}" for c, k, v, _ in BAD])
def test_validate_names_the_key_and_quotes_the_value(cls, key, value, says):
    cfg = dataclasses.replace(cls(), **{key: value})
    with pytest.raises(ValueError) as err:
        dc.validate(cfg, FAMILY_OF_CONFIG.get(cls))
    msg = str(err.value)
    assert msg.startswith(f"{key} must be") and says in msg and msg.endswith(f"got {value!r}"), msg


ORDERED = [(dc.SACConfig, "log_std_min", 5.0, "log_std_max", -5.0), (dc.IQLConfig, "log_std_min", 2.0, "log_std_max", 2.0),
           (dc.SACConfig, "cql_clip_diff_min", 1.0, "cql_clip_diff_max", -1.0)]


@pytest.mark.parametrize("cls,low,lv,high,hv", ORDERED, ids=[f"{c.__name__}.{lo}" for c, lo, *_ in ORDERED])
def test_validate_orders_the_pairs(cls, low, lv, high, hv):
    with pytest.raises(ValueError, match=rf"^{low} must be below {high}, got {low}={lv!r} and {high}={hv!r}$"):
        dc.validate(dataclasses.replace(cls(), **{low: lv, high: hv}), FAMILY_OF_CONFIG[cls])


GOOD = [(dc.SACConfig, {"tau": 1.0, "alpha": 0.0, "gamma": 0.0, "cql_clip_diff_min": -math.inf,
                        "cql_clip_diff_max": math.inf, "target_entropy": None, "mu_q": "rp", "alpha_multiplier": 0.0}),
        (dc.SACConfig, {"mu_q": "RP", "target_entropy": -3.0}), (dc.SACConfig, {"mu_q": -50.0}),
        (dc.TD3Config, {"sigma_a": 0.0, "policy_noise": 0.0, "noise_clip": 0.0, "bc_alpha": 0.0}),
        (dc.IQLConfig, {"temperature": 0.0, "expectile": 0.5, "hidden": [64]}),
        (dc.RunConfig, {"eval_episodes": 0, "seed": 0, "divergence_q_factor": 1e-3})]


@pytest.mark.parametrize("cls,values", GOOD, ids=[c.__name__ for c, _ in GOOD])
def test_validate_accepts_the_edges_of_every_range(cls, values):
    dc.validate(dataclasses.replace(cls(), **values), FAMILY_OF_CONFIG.get(cls))


def test_every_numeric_setting_has_a_range_rule():
    """A new int/float field must say its range (deep_configs._RULES), or validate() would let any value through."""
    missing = []
    for cls in (dc.RunConfig, *dc.FAMILIES.values()):
        for f in dataclasses.fields(cls):
            numeric = isinstance(f.default, (int, float)) and not isinstance(f.default, bool)
            if (numeric or "float" in str(f.type)) and f.name not in dc._RULES:
                missing.append(f"{cls.__name__}.{f.name}")
    assert not missing, f"no range rule for {missing}"


def test_every_default_config_is_valid():
    dc.validate(dc.RunConfig())
    for algorithm in dc.ALGORITHMS:
        dc.validate(dc.algorithm_config(algorithm), dc.family_of(algorithm))


def test_the_library_entry_point_validates_too(tmp_path):
    """train() with a hand-made config (no cvp-train in between) refuses it before writing anything."""
    cfg = dataclasses.replace(dc.algorithm_config("cvp_sac"), alpha=math.inf, actor_hidden=(8,), critic_hidden=(8,))
    run = dataclasses.replace(dc.RunConfig(), steps=10, progress=False, eval_episodes=0)
    with pytest.raises(ValueError, match=r"^alpha must be finite and >= 0, got inf$"):
        train("cvp_sac", cfg, run, OfflineDataset(**maze_like(env=None)), tmp_path / "run", echo=lambda m: None)
    assert not (tmp_path / "run").exists()
    bad_actions = OfflineDataset(**maze_like(actions=np.full((100, 2), -5.0), env=None), env_id="cvp/ContinuousMaze-v0",
                                 name="minus5")
    with pytest.raises(ValueError, match=r"dataset 'minus5' .*'actions' lies outside .* at index 0: actions\[0\]\[0\] = -5.0"):
        train("cvp_sac", dataclasses.replace(cfg, alpha=0.0), run, bad_actions, tmp_path / "run", echo=lambda m: None)
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------- the bad-input table's cases

def test_the_bad_input_cases_run_and_now_fail_cleanly():
    """spec_tests/tools/train_bad_inputs (the cvp-train rows of spec_tests.tools.bad_inputs): every case has its
    measured before; two run end to end in a subprocess."""
    from spec_tests.tools import train_bad_inputs as tbi

    cases = {c["name"]: c for c in tbi.cases()}
    assert len(cases) == len(tbi.cases()) and all(c["before"].startswith("exit ") for c in cases.values())
    for listed in ("alpha=inf", "mu_q=nan", "mu_q=-inf", "tau=2", "divergence_q_factor=-1",
                   "log_std_min=5 log_std_max=-5", "dataset actions 5.0, action space [-1, 1]"):
        assert listed in cases
    assert tbi.run_case(cases["alpha=inf"]) == "exit 2: cvp-train: error: alpha must be finite and >= 0, got inf"
    resumed = tbi.run_case(cases["checkpoint.pt cut in half"])
    assert resumed.startswith("exit 0: [train] warning: <tmp>/run/checkpoint.pt is damaged"), resumed
    assert "checkpoint.prev.pt at step 10" in resumed and "40 updates" in resumed
