"""CORL's per-task base settings for CVP-SAC / naive SAC (erratum deep-base-per-task) and the
initialisation scheme as a setting (SACConfig.init_scheme: CORL's code since 52aa3cf, "corl_2023",
or before it, "corl_2022")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from impls.common import deep_configs as dc
from impls.common.deep_errata import DEEP_ERRATA
from impls.common.preprocess import prepare
from impls.common.sac_init import sac_initial_parameters
from impls.data.offline import OfflineDataset
from impls.experiments import d4rl
from impls.experiments.configs.deep import generate
from impls.torch_impl.deep import networks
from impls.torch_impl.deep.agents import make_agent

OBS, ACT = 5, 3
#: widths with layers that widen (out > in: WᵀW = 2I) and narrow (out < in: WWᵀ = 2I)
SMALL = {"actor_hidden": (24, 20, 16), "critic_hidden": (32, 16, 8)}


def small_cfg(**extra) -> dc.SACConfig:
    return dc.apply_overrides(dc.algorithm_config("cvp_sac"), {**SMALL, **extra})


def small_data() -> OfflineDataset:
    rng = np.random.default_rng(0)
    n = 64
    s, a = rng.normal(size=(n, OBS)), rng.uniform(-1, 1, (n, ACT))
    return OfflineDataset(s, a, rng.normal(size=n), s + 0.1, np.zeros(n), np.zeros(n), name="random")


def torch_agent_params(cfg) -> dict[str, np.ndarray]:
    return make_agent("cvp_sac", cfg, prepare(small_data(), cfg), 0, 10).parameters_numpy()


def linear_layers(params: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, W (out, in), b) of every Linear layer of the actor and of each critic."""
    out = []
    for i in range(4):
        out.append((f"actor.{2 * i}", params[f"actor.base.{2 * i}.weight"], params[f"actor.base.{2 * i}.bias"]))
    for l in range(4):
        W, b = params[f"critics.weights.{l}"], params[f"critics.biases.{l}"]      # (C, in, out), (C, 1, out)
        out += [(f"critic{c}.{l}", W[c].T, b[c, 0]) for c in range(W.shape[0])]
    return out


def assert_orthogonal_sqrt2(W: np.ndarray, name: str) -> None:
    W = W.astype(np.float64)
    out_dim, in_dim = W.shape
    gram = W @ W.T if out_dim <= in_dim else W.T @ W       # the smaller dimension's Gram matrix
    np.testing.assert_allclose(gram, 2.0 * np.eye(min(out_dim, in_dim)), atol=1e-5, err_msg=name)


# ----------------------------------------------------------------------------------------------
# corl_2022: every Linear layer, actor and critics, output layers too, orthogonal √2, bias 0


def check_corl_2022(params):
    layers = linear_layers(params)
    assert len(layers) == 4 + 2 * 4
    for name, W, b in layers:
        assert_orthogonal_sqrt2(W, name)
        assert not b.any(), name


def test_corl_2022_numpy_parameters_are_orthogonal_sqrt2_everywhere():
    check_corl_2022(sac_initial_parameters(OBS, ACT, small_cfg(init_scheme="corl_2022"), seed=0))


def test_corl_2022_torch_networks_are_orthogonal_sqrt2_everywhere():
    cfg = small_cfg(init_scheme="corl_2022")
    critics, actor = networks.build_with_seed(0, lambda: networks.sac_networks(OBS, ACT, cfg))
    params = {**{f"actor.{k}": v for k, v in networks.to_numpy_state(actor).items()},
              **{f"critics.{k}": v for k, v in networks.to_numpy_state(critics).items()}}
    check_corl_2022(params)


def test_corl_2022_torch_agent_is_orthogonal_sqrt2_everywhere():
    check_corl_2022(torch_agent_params(small_cfg(init_scheme="corl_2022")))


def test_corl_2022_without_orthogonal_init_resets_only_the_last_weights():
    """CORL 2022 with the flag off: the last layer's weight xavier_uniform(1e-2), its bias and the
    hidden layers nn.Linear's default -- for the actor as for the critics."""
    p = sac_initial_parameters(OBS, ACT, small_cfg(init_scheme="corl_2022", orthogonal_init=False), seed=0)
    for name, W, b in linear_layers(p):
        bound = 1.0 / np.sqrt(W.shape[1])
        assert np.abs(b).max() <= bound + 1e-7 and np.abs(b).max() > 0, name
        if name.endswith((".6", ".3")):           # the last layers
            assert np.abs(W).max() <= 1e-2 * np.sqrt(6.0 / sum(W.shape)) + 1e-8, name


# ----------------------------------------------------------------------------------------------
# corl_2023 (the default): the initial parameters of before the setting existed


#: (sum, first element) of each initial parameter at seed 0 with SMALL widths, computed by the code
#: before init_scheme existed (sac_init.py and the torch agent of commit 7e8ddbd)
BEFORE_NUMPY = {
    "actor.base.0.bias": (-1.377053, 0.118748), "actor.base.0.weight": (-3.724611, 0.369108),
    "actor.base.2.bias": (-0.289610, 0.184968), "actor.base.2.weight": (-1.618585, 0.026992),
    "actor.base.4.bias": (0.743987, 0.218785), "actor.base.4.weight": (-3.105569, -0.158206),
    "actor.base.6.bias": (0.0, 0.0), "actor.base.6.weight": (0.065168, 0.000981),
    "critics.weights.0": (0.786585, 0.036613), "critics.weights.1": (-2.754791, -0.149239),
    "critics.weights.2": (-7.793930, -0.211990), "critics.weights.3": (0.011614, 0.004607),
}
BEFORE_TORCH = {
    "actor.base.0.bias": (2.224647, 0.173336), "actor.base.0.weight": (0.294889, 0.191155),
    "actor.base.2.bias": (-0.577352, -0.200241), "actor.base.2.weight": (-1.370418, -0.044990),
    "actor.base.4.bias": (-0.248972, -0.217410), "actor.base.4.weight": (-0.152605, 0.005565),
    "actor.base.6.bias": (0.0, 0.0), "actor.base.6.weight": (-0.048836, -0.003360),
    "critics.weights.0": (-5.603281, 0.206903), "critics.weights.1": (8.634742, 0.005008),
    "critics.weights.2": (9.635176, -0.035093), "critics.weights.3": (-0.021598, 0.002448),
}


def check_corl_2023(params, before):
    for k, (total, first) in before.items():
        v = params[k].astype(np.float64)
        np.testing.assert_allclose([v.sum(), v.flat[0]], [total, first], atol=1e-5, err_msg=k)
    for l in range(4):
        assert not params[f"critics.biases.{l}"].any()
    for c in range(2):
        for l in range(3):
            assert_orthogonal_sqrt2(params[f"critics.weights.{l}"][c].T, f"critic{c}.{l}")
        np.testing.assert_allclose(np.linalg.svd(params["critics.weights.3"][c].astype(np.float64),
                                                 compute_uv=False), [1e-2], atol=1e-7)
    for i in range(3):                                     # the actor's hidden layers: nn.Linear's default
        W = params[f"actor.base.{2 * i}.weight"].astype(np.float64)
        gram = W @ W.T if W.shape[0] <= W.shape[1] else W.T @ W
        assert not np.allclose(gram, 2.0 * np.eye(len(gram)), atol=0.1)
        assert params[f"actor.base.{2 * i}.bias"].any()
    assert not params["actor.base.6.bias"].any()


def test_corl_2023_numpy_parameters_are_unchanged():
    default = sac_initial_parameters(OBS, ACT, small_cfg(), seed=0)
    explicit = sac_initial_parameters(OBS, ACT, small_cfg(init_scheme="corl_2023"), seed=0)
    assert default.keys() == explicit.keys() and all(np.array_equal(default[k], explicit[k]) for k in default)
    check_corl_2023(default, BEFORE_NUMPY)


def test_corl_2023_torch_agent_is_unchanged_and_sac_networks_builds_it():
    cfg = small_cfg()
    params = torch_agent_params(cfg)
    check_corl_2023(params, BEFORE_TORCH)
    # networks.sac_networks (what sac.py can call) builds the agent's networks bit for bit
    critics, actor = networks.build_with_seed(0, lambda: networks.sac_networks(OBS, ACT, cfg))
    for prefix, module in (("actor", actor), ("critics", critics)):
        for k, v in networks.to_numpy_state(module).items():
            np.testing.assert_array_equal(v, params[f"{prefix}.{k}"], err_msg=k)


# ----------------------------------------------------------------------------------------------
# the setting: choices, fingerprints


def test_unknown_init_scheme_is_an_error_naming_the_choices():
    msg = r"init_scheme must be one of \['corl_2023', 'corl_2022'\], got 'corl_2021'"
    with pytest.raises(ValueError, match=msg):
        dc.build_configs("cvp_sac", {"init_scheme": "corl_2021"}, {})
    bad = dataclasses.replace(small_cfg(), init_scheme="corl_2021")          # a config made by hand
    with pytest.raises(ValueError, match=msg):
        dc.validate(bad, "sac")
    with pytest.raises(ValueError, match=msg):
        sac_initial_parameters(OBS, ACT, bad, seed=0)
    with pytest.raises(ValueError, match=msg):
        networks.sac_networks(OBS, ACT, bad)


def test_init_scheme_at_its_default_leaves_fingerprints_alone():
    assert dc.ADDED_SETTINGS["init_scheme"] == "corl_2023" == dc.SACConfig().init_scheme
    settings = dc.to_dict(small_cfg())
    before = {k: v for k, v in settings.items() if k != "init_scheme"}
    assert dc.fingerprint_dict(settings) == dc.fingerprint_dict(before)
    assert dc.fingerprint_dict({**settings, "init_scheme": "corl_2022"})["init_scheme"] == "corl_2022"


# ----------------------------------------------------------------------------------------------
# CORL's per-task base settings (Task: deep-base-per-task)


def test_committed_deep_yamls_are_what_generate_writes(monkeypatch):
    written = {}
    monkeypatch.setattr(generate, "write", lambda algo, task, lines: written.__setitem__(
        (algo, task), "\n".join(lines) + "\n"))
    generate.main()
    assert len(written) == 6 * 15
    for (algo, task), text in written.items():
        assert (generate.HERE / algo / f"{task}.yaml").read_text() == text, (algo, task)


def test_cvp_sac_and_sac_take_corls_per_task_base_settings():
    for algo in ("cvp_sac", "sac", "cql"):
        for env in generate.ENVS:
            for kind in generate.KINDS:
                task = f"{env}-{kind}"
                settings = yaml.safe_load((generate.HERE / algo / f"{task}.yaml").read_text()) or {}
                algo_cfg, _ = dc.build_configs(algo, settings, {})
                expected = "corl" if task == "hopper-medium" else "none"
                assert algo_cfg.reward_normalization == expected, (algo, task)
    line = generate.base_lines("hopper", "medium")[0]
    assert line.startswith("reward_normalization: corl")
    assert ("# CORL: normalize_reward true in configs/offline/cql/hopper/medium_v2.yaml "
            "(App. G: the base algorithm's settings)") in line


def test_deep_base_per_task_erratum():
    (e,) = [e for e in DEEP_ERRATA if e.id == "deep-base-per-task"]
    assert "do not require any additional hyperparameter tuning to the base algorithm" in e.text_says
    assert "reward_normalization" in e.setting
    assert e.decided_by == "the sensitivity profile's reward-normalisation A/B on hopper-medium"


def test_sensitivity_profile_ab_tests_reward_normalisation_and_init_scheme():
    prof = d4rl.load_profile("sensitivity")
    runs = {r.run_id: r for r in d4rl.plan(prof, resolve_data=False)}
    default = [runs[f"cvp_sac__hopper-medium__default__seed{s}"] for s in (0, 1)]
    assert all({"table1", "sens_reward_norm", "sens_init_scheme"} <= set(r.groups) for r in default)
    assert all(r.settings["reward_normalization"] == "corl" and r.settings["init_scheme"] == "corl_2023"
               for r in default)
    for label, key, value in (("reward_normalization=none", "reward_normalization", "none"),
                              ("init_scheme=corl_2022", "init_scheme", "corl_2022")):
        study = [runs[f"cvp_sac__hopper-medium__{label}__seed{s}"] for s in (0, 1)]
        assert all(r.settings[key] == value for r in study)
        assert all(r.fingerprint != d.fingerprint for r, d in zip(study, default))
    ids = {e["id"]: e for e in prof["sensitivity"]}
    assert ids["reward_norm"]["group"] == "sens_reward_norm" and ids["init_scheme"]["key"] == "init_scheme"
