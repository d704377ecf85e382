"""Critic regularisers added to the Bellman loss: CVP-SAC and CQL share the SAC backbone and differ in
exactly this (``sac.py``, step 6 of its walk-through), and the prior weight α the CVP term uses.

:func:`cvp_critic_loss` is the single source of truth for Alg. 2's loss: the deep trainers call
it with network outputs, and the contract's ``alg2_critic_loss`` (``impls.torch_impl``) calls it
with a tabular critic, so ``nox -s audit`` checks the code that trains. Call it through the
module (``regularisers.cvp_critic_loss``), never a copied reference, so that one change reaches
both (a test swaps it and watches ``alg:2`` fail).

:class:`PriorWeight` is the α that an agent hands that loss at every update: the config's
``alpha``, or, with ``adaptive_alpha``, α by dual ascent. Names: the prior weight is ``alpha`` as
a config key and as the loss's keyword (the run fingerprints hash the keys; ``cvp-audit
--critic-loss`` checks the keyword) and ``prior_weight`` in the agents; the entropy coefficient
of SAC is never called α in code (``ent_coef``, its log ``log_ent_coef``), although its config
keys keep CORL's names (``alpha_lr``, ``alpha_optimizer``, ``alpha_multiplier``).
"""

from __future__ import annotations

import math

import torch


def cvp_critic_loss(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *,
                    alpha: float, mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Alg. 2 for one critic or a stack of critics (leading axes broadcast, last axis = samples).

        L_B   = Σ_B (Q(s,a) - y)²            (bellman_reduction "sum": Eq. 4 / Alg. 2 as printed)
              = mean_B (Q(s,a) - y)²         ("mean": CORL's F.mse_loss, the scale α was tuned at)
        prior = α / (|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q(s_p, a_p) - μ_Q)²

    ``alpha`` is the prior weight α (an agent's ``prior_weight.value``), ``mu_q`` the prior mean μ_Q
    after reward preprocessing (``Prepared.mu_q``: 0 under RP).
    q_pred, td_target: (..., |B|); q_pseudo: (..., P) with P = 2|B|n pseudo pairs (S_B holds s and
    s' of every transition; erratum ``alg2-normaliser``: the prior term is 2α E_pseudo(...)).
    ``td_target`` is used as given: the trainer passes a target-network value (no gradient); the
    tabular contract passes r + γ_i Q(s', a') with its gradient (Eq. 4 as a function of Q).
    Returns (bellman, prior), each of shape ``q_pred.shape[:-1]``.
    """
    td = q_pred - td_target
    sq = td * td
    bellman = sq.sum(-1) if bellman_reduction == "sum" else sq.mean(-1)
    batch = q_pred.shape[-1]
    dev = q_pseudo - mu_q
    prior = (alpha / (batch * n_samples)) * (dev * dev).sum(-1)
    return bellman, prior


class PriorWeight:
    """The prior weight α of Alg. 2 line 5 that an agent's next update uses (``value``).

    Off (``adaptive_alpha`` false, every profile's runs): α is the config's ``alpha``, exactly, for
    the whole run. On: α by dual ascent (ours; App. H leaves "an automated tuning of α" open). The
    constraint, from the data: the mean Q at the pseudo actions, above μ_Q, stays below the data's
    mean discounted return-to-go above μ_Q -- the actor's out-of-data actions are on average worth
    no more than the data's own behaviour -- g = mean(Q(s_p, a_p)) - μ_Q <= b = RTG - μ_Q. After
    each update (:meth:`step`), log α <- log α + η (g - b) / V with V = max|r| / (1 - γ) (the value
    scale, so that η = ``adaptive_alpha_lr`` does not depend on the reward units), clipped to
    [log 1e-8, log 1e2]: α grows while the critic overvalues the pseudo actions and decays while it
    does not. ``state_dict`` keeps α across a resume (an agent checkpoints it only when adaptive).
    """

    LOG_MIN, LOG_MAX = math.log(1e-8), math.log(1e2)

    def __init__(self, cfg, data):
        self.adaptive = bool(getattr(cfg, "adaptive_alpha", False))
        self.lr = float(getattr(cfg, "adaptive_alpha_lr", 1e-3))
        if self.adaptive and not cfg.alpha > 0:
            raise ValueError("adaptive_alpha starts from alpha and moves log(alpha): set alpha > 0 (e.g. 1e-4)")
        self.value = float(cfg.alpha)          # exactly the config's until a dual step moves it
        self.bound = float(data.mean_return_to_go) - float(data.mu_q)
        self.scale = max(float(data.value_scale), 1e-12)
        self.mu_q = float(data.mu_q)

    def step(self, q_pseudo_mean: float) -> None:
        """One dual step from this update's mean Q at the pseudo actions (no-op when not adaptive)."""
        if self.adaptive:
            excess = (float(q_pseudo_mean) - self.mu_q) - self.bound
            log_value = min(max(math.log(self.value) + self.lr * excess / self.scale, self.LOG_MIN), self.LOG_MAX)
            self.value = math.exp(log_value)

    def state_dict(self) -> dict:
        return {"value": self.value}

    def load_state_dict(self, sd: dict) -> None:
        self.value = float(sd["value"])


def cql_penalty(q_pred: torch.Tensor, q_rand: torch.Tensor, q_current: torch.Tensor, q_next: torch.Tensor,
                log_pi_current: torch.Tensor, log_pi_next: torch.Tensor, *, action_dim: int,
                importance_sample: bool, temp: float, clip_min: float, clip_max: float):
    """CORL's CQL(H) term (cql.py ``_q_loss``), per critic, before multiplying by cql_alpha.

    q_pred (C, B); q_rand / q_current / q_next (C, B, n): Q at uniform random actions, at
    a ~ π(·|s) and at a ~ π(·|s') (CORL evaluates the latter at s, not s'); log_pi_* (B, n).
    With importance sampling: logsumexp over [Q_rand - log(0.5^|A|), Q_next - log π, Q_cur - log π]
    (temperature ``temp``), minus Q(s, a) of the data, clipped, batch mean. Returns
    (penalty (C,), std of the concatenated Q values (C,) as CORL logs it).
    """
    cat = torch.cat([q_rand, q_pred.unsqueeze(-1), q_next, q_current], dim=-1)
    std = torch.std(cat, dim=-1).mean(-1)
    if importance_sample:
        random_density = math.log(0.5 ** action_dim)
        cat = torch.cat([q_rand - random_density, q_next - log_pi_next, q_current - log_pi_current], dim=-1)
    ood = torch.logsumexp(cat / temp, dim=-1) * temp
    diff = torch.clamp(ood - q_pred, clip_min, clip_max).mean(-1)
    return diff, std
