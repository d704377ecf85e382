"""Errata and open choices of the deep half (Sec. 6, App. G), in one place.

Unlike ``reference/errata.py`` (each erratum of Eq. 1-9 has a spec test that shows the printed
form is wrong), these are places where the paper's description of its deep runs is
inconsistent or silent; each names the setting that makes it a choice and what decides it.
docs/errata.md ("The deep runs", generated from this module) lists them, and docs/deep-agents.md
("Choices") sets each beside CORL's choice.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DeepErratum:
    id: str
    where: str
    text_says: str
    we_do: str
    setting: str
    decided_by: str


DEEP_ERRATA: tuple[DeepErratum, ...] = (
    DeepErratum(
        "deep-entropy-optimiser", "Sec. 6.2 and Table 3 vs App. G",
        "Sec. 6.2: Adam on the entropy coefficient 'presented convergence issues ... so we used stochastic "
        "gradient descent'; Table 3: entropy coefficient optimiser SGD; App. G: the only change from CORL "
        "was 'changing the optimiser of the entropy coefficient loss to Adam' -- but CORL already uses Adam.",
        "default Adam (CORL's code, and App. G's literal words: no change to CORL); SGD is one setting away. "
        "Two of the paper's three statements say SGD, so the reproduction measures both on one task.",
        "SACConfig.alpha_optimizer = 'adam' | 'sgd'",
        "the D4RL reproduction's entropy-optimiser comparison (quick profile)"),
    DeepErratum(
        "deep-bellman-scale", "Eq. 4 / Alg. 2 vs CORL",
        "Eq. 4 and Alg. 2 write L_B as a sum over the batch; CORL's critic loss (which the paper modified) "
        "is F.mse_loss, the batch mean. The two differ by a factor |B| = 256 in what a given α means.",
        "default 'mean' (CORL's scale, the scale the paper's Table 4 α were tuned at, since it built on CORL); "
        "'sum' is Eq. 4 as printed. The tabular contract (alg2_critic_loss) uses the sum.",
        "SACConfig.bellman_reduction / TD3Config.bellman_reduction = 'mean' | 'sum'",
        "reading: App. G says no base-algorithm change but the regulariser"),
    DeepErratum(
        "deep-pseudo-next-state", "Alg. 2 vs CORL's CQL term",
        "Alg. 2 evaluates the prior term at (s', a ~ π(·|s')); CORL's CQL code, which the paper modified, "
        "evaluates Q(s, a ~ π(·|s')) (next-state actions at the current state).",
        "default Alg. 2's Q(s', a ~ π(·|s')); 'state' reproduces CORL's placement.",
        "SACConfig.pseudo_next_eval = 'next_state' | 'state'",
        "reading of Alg. 2 (S_B = {s, s'})"),
    DeepErratum(
        "deep-alg2-normaliser", "Alg. 2, last line (see reference erratum alg2-normaliser)",
        "α/(|B| n) over S_B = {s, s'}: 2|B|n terms, so the prior term is 2α E_pseudo(Q - μ_Q)².",
        "kept literal: the trainers' prior term is exactly Alg. 2's (the same function as the contract's).",
        "-", "spec_tests/test_errata.py::test_alg2_normaliser_is_twice_eq4"),
    DeepErratum(
        "deep-sigma-a", "Alg. 2 / App. F (CVP-TD3)",
        "σ_a, the pseudo-action noise of a deterministic actor, is not stated; nor whether a_p is clipped.",
        "σ_a = 0.2 (TD3's target-policy noise scale), a_p = π(s_p) + σ_a z not clipped (Alg. 2 as written).",
        "TD3Config.sigma_a", "ours"),
    DeepErratum(
        "deep-table1-baselines", "Table 1",
        "the BC, SAC, CQL, TD3+BC and IQL columns are copied from Lyu et al. (2022), not run by the authors "
        "on their backbone.",
        "the suite runs every baseline on one data path and training loop, each with CORL's defaults and "
        "per-task settings (SAC: CORL's CQL backbone with α = 0, CVP-SAC's own backbone less the prior term; "
        "CORL's plain offline SAC, sac_n.py with num_critics 2, has a backbone of its own).",
        "impls/experiments/configs/deep/<algorithm>/<task>.yaml", "the D4RL reproduction"),
    DeepErratum(
        "deep-base-per-task", "App. G vs CORL's per-task CQL yamls",
        "App. G: 'the results presented do not require any additional hyperparameter tuning to the base "
        "algorithm beyond changing the optimiser of the entropy coefficient loss'; the base algorithm, CORL's "
        "CQL, has per-task settings (configs/offline/cql/<env>/<dataset>_v2.yaml), and App. G does not say "
        "whether CVP-SAC took them. Of the 15 locomotion yamls' non-CQL keys only hopper-medium's "
        "normalize_reward: true changes training (rewards x 1000 / episode-return range).",
        "CVP-SAC and naive SAC take CORL's per-task base settings, i.e. its CQL yaml less the cql_* keys: "
        "reward_normalization 'corl' on hopper-medium (written by configs/deep/generate.py, CORL_BASE), as "
        "CQL does; 'none' is the setting the runs before had.",
        "SACConfig.reward_normalization = 'none' | 'corl' in configs/deep/{cvp_sac,sac}/<task>.yaml",
        "the sensitivity profile's reward-normalisation A/B on hopper-medium"),
)
