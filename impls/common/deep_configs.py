"""Typed configs of the deep agents (Sec. 6, App. F deep rows, App. G), framework-free.

One dataclass per algorithm family, every field commented with where its default comes from:
``paper`` (Table 3 / App. G / Alg. 2), ``CORL`` (the code the paper built on: CORL's
``algorithms/offline/cql.py``, ``td3_bc.py``, ``iql.py``, ``any_percent_bc.py``) or ``ours``
(the paper and CORL leave it open). The same configs drive the torch and jax trainers.

Algorithms (``ALGORITHMS``) map to a family and a fixed set of overrides:

    cvp_sac   SAC + the CVP prior term of Alg. 2 (the paper's D4RL agent)
    sac       naive offline SAC: CVP-SAC with α = 0 (Table 1's SAC column)
    cql       CORL's CQL: the same SAC backbone with CQL's critic term
    cvp_td3   TD3 + the CVP prior term with pseudo actions π(s) + σ_a z (App. F)
    td3       naive offline TD3: CVP-TD3 with α = 0
    td3_bc    TD3+BC (α = 2.5), CORL's defaults
    iql       IQL (expectile 0.7, temperature 3.0), CORL's defaults
    bc        behaviour cloning, CORL's defaults

``apply_overrides`` implements ``--set key=value``: unknown keys are rejected with the list of
valid ones, values are parsed as YAML and checked against the field's type. ``build_configs``
layers defaults, a task file and overrides into the two configs of one run.

Keys are names in run files: a run's fingerprint hashes its settings by key (``fingerprint_dict``),
so a key is never renamed, even where the code's name for the thing differs. ``alpha`` is Alg. 2's
α, the prior weight (the agents' ``prior_weight``); SAC's entropy coefficient keeps CORL's keys
``alpha_lr``, ``alpha_optimizer``, ``alpha_multiplier`` (the agents' ``ent_coef``); ``cql_alpha`` is
CQL's weight; ``adaptive_alpha`` / ``adaptive_alpha_lr`` adapt the prior weight.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from impls.common.cli_text import did_you_mean

# ----------------------------------------------------------------------------------------------
# run-level settings (the training loop), shared by every algorithm


@dataclass
class RunConfig:
    steps: int = 1_000_000            # paper (Table 3): 1e6 training steps
    seed: int = 0                     # ours: seeds 0..4 for the paper's 5 seeds
    log_every: int = 1_000            # ours: Appendix H diagnostics every k updates
    eval_every: int = 5_000           # CORL: eval_freq 5e3
    eval_episodes: int = 10           # CORL: n_episodes 10
    checkpoint_every: int = 10_000    # ours: a checkpoint every 10k updates (and at the end)
    num_threads: int = 1              # ours: torch intra-op threads (1: several runs share a machine)
    divergence_stop: bool = True      # ours: stop on NaN/inf or |Q| beyond divergence_q_bound
    divergence_q_factor: float = 100.0  # ours: |Q| bound = factor * max(|r|) / (1 - γ) (+ |μ_Q|)
    progress: bool = True             # ours: a progress bar on stderr
    framework: str = "torch"          # ours: "torch" (the jax trainer plugs in through the same loop)


# ----------------------------------------------------------------------------------------------
# SAC family: cvp_sac, sac, cql (CORL's CQL backbone, App. G)


@dataclass
class SACConfig:
    # --- backbone (Table 3 / CORL cql.py TrainConfig)
    batch_size: int = 256             # paper (Table 3) = CORL
    full_batch: bool = False          # ours: every update on the whole dataset, no index draw (the
                                      # agent audit's setting; batch_size is then unused)
    gamma: float = 0.99               # paper (Table 3) = CORL discount
    actor_lr: float = 3e-5            # paper (Table 3) = CORL policy_lr
    critic_lr: float = 3e-4           # paper (Table 3) = CORL qf_lr
    tau: float = 5e-3                 # paper (Table 3) = CORL soft_target_update_rate, every step
    target_update_period: int = 1     # CORL
    actor_hidden: tuple = (256, 256, 256)   # paper: 3 hidden layers of 256 = CORL's actor
    critic_hidden: tuple = (256, 256, 256)  # paper: 3 x 256 = CORL q_n_hidden_layers 3
    orthogonal_init: bool = True      # CORL: critics orthogonal (gain √2, last layer 1e-2); the actor
                                      # ignores the flag in CORL's code (see networks.py) and so do we
                                      # (init_scheme "corl_2023"; "corl_2022"'s actor honours it)
    init_scheme: str = "corl_2023"    # CORL, which version: "corl_2023" = CORL's cql.py since 52aa3cf
                                      # (2023-06-14; f099cca's code crashed with orthogonal_init), the
                                      # current behaviour: critics' hidden layers orthogonal √2, last 1e-2,
                                      # actor nn.Linear default with a xavier 1e-2 last layer; "corl_2022" =
                                      # CORL 12a5fc1 (2022-10-24) .. a89ebb5 (2023-05-23): every Linear layer
                                      # orthogonal gain √2, bias 0, actor and critics, output layers too.
                                      # The paper's CORL version is unknown (sac_init.py, networks.py)
    log_std_multiplier: float = 1.0   # CORL policy_log_std_multiplier (a learned scalar, init 1)
    log_std_offset: float = -1.0      # CORL TanhGaussianPolicy log_std_offset (a learned scalar, init -1)
    log_std_min: float = -20.0        # CORL ReparameterizedTanhGaussian clamp
    log_std_max: float = 2.0          # CORL
    max_action: float = 1.0           # CORL: env.action_space.high[0] (1 for every task used here)
    normalize_states: bool = True     # CORL normalize: (s - mean) / (std + 1e-3) from the dataset
    state_norm_eps: float = 1e-3      # CORL compute_mean_std eps
    reward_normalization: str = "none"  # CORL normalize_reward: "none" or "corl" (r * 1000 / (max_ret -
                                      # min_ret) for locomotion); CORL's default False; of CORL's 15 CQL
                                      # locomotion yamls only hopper-medium turns it on (its cvp_sac, sac
                                      # and cql yamls too: erratum deep-base-per-task)
    # --- entropy coefficient c of SAC (Haarnoja et al. 2018b). Its keys keep CORL's names (alpha_lr,
    #     alpha_optimizer, alpha_multiplier), but c is no α in code: the agents' ent_coef, log_ent_coef
    use_automatic_entropy_tuning: bool = True  # CORL
    alpha_lr: float = 3e-5            # paper (Table 3) = CORL (the policy lr)
    alpha_optimizer: str = "adam"     # "adam" (App. G's text, CORL) or "sgd" (Table 3, Sec. 6.2);
                                      # the paper contradicts itself: erratum deep-entropy-optimiser
    target_entropy: float | None = None  # CORL: -|A| (None means -action_dim)
    alpha_multiplier: float = 1.0     # CORL
    backup_entropy: bool = False      # CORL: no entropy term in the target
    # --- critic regulariser. alpha is Alg. 2's α, the prior weight: the agents' prior_weight
    #     (impls/torch_impl/deep/regularisers.py PriorWeight) and the loss's keyword alpha
    regulariser: str = "cvp"          # "cvp" (Alg. 2), "none" (naive SAC), "cql" (CORL's CQL)
    alpha: float = 1e-4               # paper: α of Alg. 2, the prior weight (Table 4 per task); 0 = naive SAC
    mu_q: float | str = 0.0           # paper: μ_Q (Table 4): a number, or "rp" = reward preprocessing
                                      # r -> r - min_D r with μ_Q = 0 (App. C, reference.priors); the
                                      # agents use Prepared.mu_q (impls/common/preprocess.py decides "rp")
    n_samples: int = 10               # paper (App. G): n = 10 pseudo actions per state
    adaptive_alpha: bool = False      # ours (App. H's open idea): the prior weight α by dual ascent so that the mean Q
                                      # at the pseudo actions stays below the data's mean return-to-go
                                      # (impls/torch_impl/deep/regularisers.py PriorWeight); alpha is its starting value
    adaptive_alpha_lr: float = 1e-3   # ours: the dual step on log α per update, per unit of (excess / max|r|/(1-γ))
    bellman_reduction: str = "mean"   # ours = CORL: "mean" (F.mse_loss over the batch, the scale the
                                      # paper's α were tuned at) or "sum" (Eq. 4 as printed)
    pseudo_next_eval: str = "next_state"  # paper (Alg. 2): Q(s', a ~ π(·|s')); "state" evaluates
                                      # Q(s, a ~ π(·|s')) as CORL's CQL term does
    update_path: str = "faithful"     # ours, torch only: "faithful" (sac.py, CORL's structure), "fused"
                                      # (sac.py FastSACAgent: the same update with fewer passes, float32; for
                                      # regulariser cvp and cql, none runs the faithful update) or
                                      # "fused_bf16" (its sampled-action pass in bfloat16) or "bf16" (every
                                      # hidden layer in bfloat16, Q and losses float32; evidence for both
                                      # in reports/bench). The jax trainer always runs its own fused update
    # --- CQL (CORL cql.py; per-task values in configs/cql/*.yaml)
    cql_alpha: float = 10.0           # CORL per-task yamls (TrainConfig default 10.0): CQL's weight, no prior weight
    cql_n_actions: int = 10           # CORL
    cql_importance_sample: bool = True  # CORL
    cql_temp: float = 1.0             # CORL
    cql_lagrange: bool = False        # CORL
    cql_target_action_gap: float = -1.0  # CORL
    cql_clip_diff_min: float = float("-inf")  # CORL
    cql_clip_diff_max: float = float("inf")   # CORL
    cql_max_target_backup: bool = False  # CORL


# ----------------------------------------------------------------------------------------------
# TD3 family: cvp_td3, td3, td3_bc


@dataclass
class TD3Config:
    batch_size: int = 256             # CORL td3_bc = Fujimoto's TD3
    full_batch: bool = False          # App. D: the GP experiments' naive TD3 trains full-batch (every
                                      # update on the whole dataset; batch_size is then unused)
    gamma: float = 0.99               # CORL
    actor_lr: float = 3e-4            # CORL td3_bc / TD3
    critic_lr: float = 3e-4           # CORL
    tau: float = 5e-3                 # CORL
    policy_noise: float = 0.2         # TD3: target policy smoothing noise (× max_action)
    noise_clip: float = 0.5           # TD3 (× max_action)
    policy_freq: int = 2              # TD3: delayed actor and target updates
    actor_hidden: tuple = (256, 256)  # CORL td3_bc / TD3 (App. D: 2 x 256 for the GP-experiment TD3)
    critic_hidden: tuple = (256, 256)  # CORL td3_bc / TD3
    max_action: float = 1.0           # CORL
    normalize_states: bool = True     # CORL td3_bc normalize
    state_norm_eps: float = 1e-3      # CORL
    reward_normalization: str = "none"  # CORL td3_bc normalize_reward False
    regulariser: str = "cvp"          # "cvp" (Alg. 2, deterministic π), "none" (naive TD3)
    alpha: float = 1e-3               # paper App. F: α = 0.001 on the maze
    mu_q: float | str = 0.0           # paper App. F: μ_Q = 0
    n_samples: int = 10               # paper (App. G's n)
    sigma_a: float = 0.2              # ours: σ_a of Alg. 2 is unstated; TD3's target-noise scale
    adaptive_alpha: bool = False      # ours: the prior weight α by dual ascent (see SACConfig)
    adaptive_alpha_lr: float = 1e-3   # ours (see SACConfig)
    bellman_reduction: str = "mean"   # ours = CORL (see SACConfig)
    bc_alpha: float = 0.0             # TD3+BC's α (2.5 for td3_bc, CORL); 0 = no BC term


# ----------------------------------------------------------------------------------------------
# IQL, BC (CORL defaults)


@dataclass
class IQLConfig:
    batch_size: int = 256             # CORL iql.py
    gamma: float = 0.99               # CORL
    actor_lr: float = 3e-4            # CORL
    critic_lr: float = 3e-4           # CORL qf_lr
    value_lr: float = 3e-4            # CORL vf_lr
    tau: float = 5e-3                 # CORL
    expectile: float = 0.7            # CORL iql_tau (locomotion)
    temperature: float = 3.0          # CORL beta (locomotion)
    exp_adv_max: float = 100.0        # CORL EXP_ADV_MAX
    hidden: tuple = (256, 256)        # CORL: 2 x 256 for actor, twin Q and V
    max_action: float = 1.0           # CORL
    log_std_min: float = -20.0        # CORL GaussianPolicy
    log_std_max: float = 2.0          # CORL
    actor_cosine_schedule: bool = True  # CORL: CosineAnnealingLR over max_timesteps for the actor
    deterministic_actor: bool = False  # CORL iql_deterministic (True in the hopper-medium(-replay) yamls):
                                      # tanh actor, loss exp-weighted Σ_d (π(s) - a)²
    normalize_states: bool = True     # CORL
    state_norm_eps: float = 1e-3      # CORL
    reward_normalization: str = "none"  # CORL default False (True in the hopper-medium(-replay) yamls)


@dataclass
class BCConfig:
    batch_size: int = 256             # CORL any_percent_bc
    gamma: float = 0.99               # unused by BC (kept so every config has γ for the divergence bound)
    actor_lr: float = 3e-4            # CORL
    hidden: tuple = (256, 256)        # CORL
    max_action: float = 1.0           # CORL
    normalize_states: bool = True     # CORL
    state_norm_eps: float = 1e-3      # CORL
    reward_normalization: str = "none"  # unused


FAMILIES = {"sac": SACConfig, "td3": TD3Config, "iql": IQLConfig, "bc": BCConfig}

#: algorithm -> (family, fixed settings that define it)
ALGORITHMS: dict[str, tuple[str, dict]] = {
    "cvp_sac": ("sac", {"regulariser": "cvp"}),
    "sac": ("sac", {"regulariser": "none", "alpha": 0.0}),
    "cql": ("sac", {"regulariser": "cql"}),
    "cvp_td3": ("td3", {"regulariser": "cvp"}),
    "td3": ("td3", {"regulariser": "none", "alpha": 0.0}),
    "td3_bc": ("td3", {"regulariser": "none", "alpha": 0.0, "bc_alpha": 2.5}),
    "iql": ("iql", {}),
    "bc": ("bc", {}),
}

#: the algorithms the jax trainer implements (the rest train with --framework torch); here, not in
#: impls.jax_impl, so that a planner can ask without importing jax (impls.jax_impl turns on x64 globally)
JAX_ALGORITHMS = ("cvp_sac", "sac")

_CHOICES = {
    "regulariser": {"sac": ("cvp", "none", "cql"), "td3": ("cvp", "none")},
    "alpha_optimizer": ("adam", "sgd"),
    "bellman_reduction": ("mean", "sum"),
    "pseudo_next_eval": ("next_state", "state"),
    "update_path": ("faithful", "fused", "fused_bf16", "bf16"),
    "reward_normalization": ("none", "corl"),
    "init_scheme": ("corl_2023", "corl_2022"),
    "framework": ("torch", "jax"),
}

#: SACConfig.init_scheme's choices (the initialisers in sac_init.py and networks.py check against it)
INIT_SCHEMES: tuple[str, ...] = _CHOICES["init_scheme"]


def algorithm_config(algorithm: str):
    """The default config of ``algorithm`` (its family's defaults plus its fixed settings)."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {sorted(ALGORITHMS)}")
    family, fixed = ALGORITHMS[algorithm]
    cfg = FAMILIES[family](**fixed)
    validate(cfg, family)
    return cfg


def family_of(algorithm: str) -> str:
    return ALGORITHMS[algorithm][0]


def _coerce(name: str, value: Any, default: Any, annotation: str):
    """Parse/check one override against the field's type (from its annotation and default)."""
    if isinstance(value, str) and not isinstance(default, str) and "str" not in annotation:
        import yaml  # here, not at the top: pyyaml is the optional `reports` extra; it parses a --set value

        parsed = yaml.safe_load(value)
        value = parsed if parsed is not None else value
    if "Union[float, str]" in annotation or "float | str" in annotation:  # μ_Q: a number or "rp"
        if isinstance(value, str):
            if value.lower() == "rp":
                return "rp"
            try:
                return float(value)
            except ValueError:
                raise ValueError(f"{name} must be a number or 'rp', got {value!r}") from None
        return float(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return value
    if isinstance(default, float) or annotation.startswith("float"):
        if value is None and "None" in annotation:
            return None
        if isinstance(value, str):                  # YAML reads "1e-3" (no dot) as a string
            try:
                return float(value.replace(".inf", "inf"))
            except ValueError:
                raise ValueError(f"{name} must be a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, int) and v > 0 for v in value):
            raise ValueError(f"{name} must be a list of positive integers, got {value!r}")
        return tuple(value)
    if isinstance(default, str):
        return str(value)
    return value


def apply_overrides(cfg, overrides: dict, *, what: str = "config"):
    """A copy of dataclass ``cfg`` with ``overrides`` applied; unknown keys raise ValueError."""
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"unknown {what} key(s) {unknown} for {type(cfg).__name__}; valid keys: "
                         f"{sorted(fields)}")
    changes = {k: _coerce(k, v, getattr(cfg, k), str(fields[k].type)) for k, v in overrides.items()}
    return dataclasses.replace(cfg, **changes)


# ----------------------------------------------------------------------------------------------
# validation: the range of every setting

#: numeric settings -> (rule, what the rule says). Every int/float field of every config above has
#: a rule (tests/test_train_validation.py checks that a new field gets one). Rules:
#: "pos" finite > 0, "nonneg" finite >= 0, "finite", "int>=1", "int>=0", "unit" 0 < x <= 1,
#: "discount" 0 <= x < 1, "open01" 0 < x < 1, "finite|none", "finite|rp", "not_nan" (±inf allowed).
_RULES: dict[str, str] = {
    # learning rates, scales and bounds that must be positive
    "actor_lr": "pos", "critic_lr": "pos", "value_lr": "pos", "alpha_lr": "pos", "max_action": "pos",
    "adaptive_alpha_lr": "pos",
    "state_norm_eps": "pos", "cql_temp": "pos", "exp_adv_max": "pos", "divergence_q_factor": "pos",
    # rates in (0, 1]
    "tau": "unit",
    # weights and noise scales that may be 0 (0 switches the term off)
    "alpha": "nonneg", "alpha_multiplier": "nonneg", "cql_alpha": "nonneg", "policy_noise": "nonneg",
    "noise_clip": "nonneg", "sigma_a": "nonneg", "bc_alpha": "nonneg", "temperature": "nonneg",
    # any finite number
    "log_std_multiplier": "finite", "log_std_offset": "finite", "log_std_min": "finite", "log_std_max": "finite",
    "cql_target_action_gap": "finite", "target_entropy": "finite|none", "mu_q": "finite|rp",
    "cql_clip_diff_min": "not_nan", "cql_clip_diff_max": "not_nan",
    # probabilities / discounts
    "gamma": "discount", "expectile": "open01",
    # counts
    "batch_size": "int>=1", "n_samples": "int>=1", "cql_n_actions": "int>=1", "policy_freq": "int>=1",
    "target_update_period": "int>=1", "steps": "int>=1", "log_every": "int>=1", "eval_every": "int>=1",
    "checkpoint_every": "int>=1", "num_threads": "int>=1", "eval_episodes": "int>=0", "seed": "int>=0",
}

_RULE_TEXT = {
    "pos": "finite and > 0", "nonneg": "finite and >= 0", "finite": "finite", "unit": "in (0, 1]",
    "discount": "in [0, 1) (the |Q| bound divides by 1 - gamma)", "open01": "in (0, 1)",
    "finite|none": "finite (or null for the default)", "finite|rp": "a finite number or 'rp'",
    "not_nan": "a number (not NaN; +-inf allowed)", "int>=1": "an integer >= 1", "int>=0": "an integer >= 0",
}

#: pairs (low, high) of settings where low must be below high
_ORDERED = (("log_std_min", "log_std_max"), ("cql_clip_diff_min", "cql_clip_diff_max"))

_HIDDEN = ("actor_hidden", "critic_hidden", "hidden")


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _rule_holds(rule: str, v) -> bool:
    if rule == "finite|none" and v is None:
        return True
    if rule == "finite|rp" and isinstance(v, str):
        return v.lower() == "rp"
    if rule.startswith("int"):
        if not isinstance(v, numbers.Integral) or isinstance(v, bool):
            return False
        return v >= int(rule[-1])
    if not _is_real(v) or math.isnan(v):
        return False
    if rule == "not_nan":
        return True
    if not math.isfinite(v):
        return False
    return {"pos": v > 0, "nonneg": v >= 0, "unit": 0 < v <= 1, "discount": 0 <= v < 1, "open01": 0 < v < 1}.get(
        rule, True)


def validate(cfg, family: str | None = None) -> None:
    """Check every setting of ``cfg`` (an algorithm config or a RunConfig): choices, types and the
    range of every numeric setting (``_RULES``), and the ordered pairs (``log_std_min <
    log_std_max``, ...). Raises ValueError naming the first bad key and quoting its value.

    Called by :func:`algorithm_config`, ``cvp-train`` (before anything is built) and the training
    loop (``impls.common.training``), so library users who make configs by hand get it too."""
    if not dataclasses.is_dataclass(cfg):
        raise TypeError(f"validate expects a config dataclass, got {type(cfg).__name__}")
    for name, choices in _CHOICES.items():
        if not hasattr(cfg, name):
            continue
        allowed = choices.get(family, ()) if isinstance(choices, dict) else choices
        if allowed and getattr(cfg, name) not in allowed:
            raise ValueError(f"{name} must be one of {list(allowed)}, got {getattr(cfg, name)!r}")
    for f in dataclasses.fields(cfg):
        name, value = f.name, getattr(cfg, f.name)
        if name in _RULES:
            rule = _RULES[name]
            if not _rule_holds(rule, value):
                raise ValueError(f"{name} must be {_RULE_TEXT[rule]}, got {value!r}")
        elif name in _HIDDEN:
            if not (isinstance(value, (tuple, list)) and len(value) > 0
                    and all(isinstance(w, numbers.Integral) and not isinstance(w, bool) and w > 0 for w in value)):
                raise ValueError(f"{name} must be a non-empty list of positive integers (layer widths), got {value!r}")
        elif isinstance(f.default, bool) and not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
    for low, high in _ORDERED:
        if hasattr(cfg, low) and hasattr(cfg, high) and not getattr(cfg, low) < getattr(cfg, high):
            raise ValueError(f"{low} must be below {high}, got {low}={getattr(cfg, low)!r} "
                             f"and {high}={getattr(cfg, high)!r}")


#: what a user may try as a setting that is chosen elsewhere: the sentence that says where
NOT_A_SETTING = {
    **dict.fromkeys(("size", "data_size", "dataset_size", "n_transitions"),
                    " The dataset's size is chosen with the dataset, not as a setting: cvp-train --data-size N "
                    "(the forged copy of that size, found by its id), or size: in a profile's datasets."),
    **dict.fromkeys(("dataset", "env", "env_id"),
                    " The dataset (and its environment) is chosen with cvp-train --dataset ID, not as a setting."),
}


def build_configs(algorithm: str, yaml_settings: dict, sets: dict):
    """(algorithm config, run config) of one run: the defaults of ``algorithm``, then
    ``yaml_settings`` (a task file), then ``sets`` (``--set key=value``); algorithm and run keys
    together. An unknown key, or a change to a setting that defines the algorithm (``sac``'s α = 0),
    is a ValueError; both configs are validated. What ``cvp-train`` and every experiment build."""
    algo_cfg = algorithm_config(algorithm)
    run_cfg = RunConfig()
    merged = {**yaml_settings, **sets}
    run_keys = {f.name for f in dataclasses.fields(run_cfg)}
    algo_keys = {f.name for f in dataclasses.fields(algo_cfg)}
    unknown = sorted(set(merged) - run_keys - algo_keys)
    if unknown:
        hints = "".join(NOT_A_SETTING.get(k, "") or did_you_mean(k, run_keys | algo_keys) for k in unknown)
        raise ValueError(f"unknown setting(s) {unknown} for {algorithm}.{hints} Valid algorithm keys: "
                         f"{sorted(algo_keys)}; valid run keys: {sorted(run_keys)}")
    fixed = ALGORITHMS[algorithm][1]
    clash = sorted(k for k in merged if k in fixed and str(merged[k]) != str(fixed[k]))
    if clash:
        raise ValueError(f"{algorithm} fixes {', '.join(f'{k}={fixed[k]!r}' for k in clash)}; "
                         f"choose another algorithm instead of overriding it")
    algo_cfg = apply_overrides(algo_cfg, {k: v for k, v in merged.items() if k in algo_keys},
                               what=f"{algorithm} setting")
    run_cfg = apply_overrides(run_cfg, {k: v for k, v in merged.items() if k in run_keys}, what="run setting")
    validate(algo_cfg, family_of(algorithm))
    validate(run_cfg)
    return algo_cfg, run_cfg


def to_dict(cfg) -> dict:
    d = dataclasses.asdict(cfg)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


#: Settings added after runs were recorded, each with the value every earlier run had. A run's
#: fingerprint leaves such a setting out while it holds that value, so that adding a setting does
#: not make every recorded run (reports/*/runs) and checkpoint stale; any other value enters it.
ADDED_SETTINGS = {"full_batch": False, "init_scheme": "corl_2023", "adaptive_alpha": False,
                  "adaptive_alpha_lr": 1e-3}


def fingerprint_dict(settings: dict) -> dict:
    """``settings`` (a :func:`to_dict` or a run's resolved settings) as fingerprints hash them."""
    def at_recorded_value(key, value):
        return key in ADDED_SETTINGS and type(value) is type(ADDED_SETTINGS[key]) and value == ADDED_SETTINGS[key]

    return {k: v for k, v in settings.items() if not at_recorded_value(k, v)}


__all__ = [
    "ADDED_SETTINGS",
    "ALGORITHMS",
    "FAMILIES",
    "INIT_SCHEMES",
    "JAX_ALGORITHMS",
    "BCConfig",
    "IQLConfig",
    "RunConfig",
    "SACConfig",
    "TD3Config",
    "algorithm_config",
    "apply_overrides",
    "build_configs",
    "family_of",
    "field",
    "fingerprint_dict",
    "to_dict",
    "validate",
]
