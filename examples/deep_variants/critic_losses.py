"""Critic losses with the signature of ``regularisers.cvp_critic_loss``, for ``cvp-audit --critic-loss``.

    cvp-audit --critic-loss impls.torch_impl.deep.regularisers:cvp_critic_loss            conforms
    cvp-audit --critic-loss impls.jax_impl.deep.regularisers:cvp_critic_loss              conforms
    cvp-audit --critic-loss examples.deep_variants.critic_losses:half_normaliser          eq:4, alg:2, eq:8, claim:5 fail
    cvp-audit --critic-loss examples.deep_variants.critic_losses:prior_at_batch_actions   eq:4, alg:2, eq:8, claim:5 fail

Each is what a deep-variant author would write: network outputs in, loss terms out.
"""

from __future__ import annotations

import torch


def half_normaliser(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                    mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Alg. 2 with the prior term normalised by the number of pseudo pairs, 1/(2|B|n), instead of
    the paper's 1/(|B|n): "the mean over S_B", half the paper's prior weight."""
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pseudo - mu_q
    prior = alpha / (2 * q_pred.shape[-1] * n_samples) * (dev * dev).sum(-1)
    return bellman, prior


def prior_at_batch_actions(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                           mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """The prior term at the batch's own (s, a) instead of the pseudo pairs (a ~ π at s and s'):
    pulls the data's values towards μ_Q, and leaves the actions the data do not cover alone."""
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pred - mu_q
    prior = alpha / q_pred.shape[-1] * 2.0 * (dev * dev).sum(-1)     # 2|B|n terms' weight, at the batch pairs
    return bellman, prior
