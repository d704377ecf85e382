"""Critic regularisers added to the Bellman loss: CVP-SAC and CQL share the SAC backbone and differ in
exactly this (``sac.py``, step 6 of its walk-through).

:func:`cvp_critic_loss` is the single source of truth for Alg. 2's loss: the deep trainers call
it with network outputs, and the contract's ``alg2_critic_loss`` (``impls.torch_impl``) calls it
with a tabular critic, so ``nox -s audit`` checks the code that trains. Call it through the
module (``regularisers.cvp_critic_loss``), never a copied reference, so that one change reaches
both (a test swaps it and watches ``alg:2`` fail).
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
