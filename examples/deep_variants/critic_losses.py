"""Critic losses with the signature of ``regularisers.cvp_critic_loss``, for ``cvp-audit --critic-loss``.

    cvp-audit --critic-loss impls.torch_impl.deep.regularisers:cvp_critic_loss            conforms
    cvp-audit --critic-loss impls.jax_impl.deep.regularisers:cvp_critic_loss              conforms
    cvp-audit --critic-loss examples.deep_variants.critic_losses:half_normaliser          eq:4, alg:2, eq:8, claim:5,
                                                                                          alg:2-target fail
    cvp-audit --critic-loss examples.deep_variants.critic_losses:prior_at_batch_actions   the same five fail
    cvp-audit --critic-loss examples.deep_variants.critic_losses:mean_rescales_prior      the same five fail, under
                                                                                          bellman_reduction "mean" only
    cvp-audit --critic-loss examples.deep_variants.critic_losses:batch_from_leading_axis  alg:2 fails (the twin stack)
    cvp-audit --critic-loss examples.deep_variants.critic_losses:prior_by_vector_norm     conforms
    cvp-audit --critic-loss examples.deep_variants.critic_losses:detached_target          conforms under the
                                                                                          target-network reading
    cvp-audit --critic-loss examples.deep_variants.critic_losses:in_float32               conforms up to float32
                                                                                          rounding (judged at
                                                                                          float32 tolerances)
    cvp-audit --critic-loss examples.deep_variants.critic_losses:half_normaliser_in_float32
                                                                                          eq:4, alg:2, eq:8,
                                                                                          claim:5, alg:2-target
                                                                                          fail: wrong in any
                                                                                          precision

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


def mean_rescales_prior(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                        mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Right with ``bellman_reduction="sum"``; the ``"mean"`` branch (the trainers' default) averages
    the prior term too, α · mean over the 2|B|n pseudo pairs = α/(2|B|n) Σ: half the paper's prior
    weight, and only under the reduction the "sum"-only clauses never called."""
    td = q_pred - td_target
    dev = q_pseudo - mu_q
    if bellman_reduction == "sum":
        return (td * td).sum(-1), alpha / (q_pred.shape[-1] * n_samples) * (dev * dev).sum(-1)
    return (td * td).mean(-1), alpha * (dev * dev).mean(-1)


def batch_from_leading_axis(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                            mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """|B| read as ``len(q_pred)``, the leading axis: right for one critic's (|B|,) vector, wrong for
    the trainers' (2, |B|) stack of twin critics, where it is 2."""
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pseudo - mu_q
    prior = alpha / (len(q_pred) * n_samples) * (dev * dev).sum(-1)
    return bellman, prior


def prior_by_vector_norm(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                         mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Correct: the prior term as a squared Euclidean norm, ‖Q(s_p, a_p) - μ_Q‖². Its second derivative
    is NaN where every Q(s_p, a_p) = μ_Q (the norm is not differentiable twice at 0); training never
    takes second derivatives, and the audit does not need them either."""
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    prior = alpha / (q_pred.shape[-1] * n_samples) * torch.linalg.vector_norm(q_pseudo - mu_q, dim=-1) ** 2
    return bellman, prior


def detached_target(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                    mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Correct for target-network training: the TD target detached, as deep RL code usually writes it.
    In the trainers the target comes from the target critics under no_grad, so the detach changes
    nothing there; as a function of one table its gradient is the semi-gradient."""
    td = q_pred - td_target.detach()
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pseudo - mu_q
    prior = (alpha / (q_pred.shape[-1] * n_samples)) * (dev * dev).sum(-1)
    return bellman, prior


def in_float32(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
               mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Correct, computed in float32 as the trainers run it: its inputs cast to float32 first. Right up to
    float32 rounding (a relative error of ~1e-7, amplified by the fit's conditioning), which the audit's
    float64 tolerances (1e-8) would call wrong; the audit sees that it computes in float32 and judges it
    at float32 tolerances (spec_tests/tolerances.py: FLOAT32_FACTOR): "conforms up to float32 rounding"."""
    q_pred, td_target, q_pseudo = (x.to(torch.float32) for x in (q_pred, td_target, q_pseudo))
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pseudo - mu_q
    prior = (alpha / (q_pred.shape[-1] * n_samples)) * (dev * dev).sum(-1)
    return bellman, prior


def half_normaliser_in_float32(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *,
                               alpha: float, mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """``half_normaliser`` computed in float32: still wrong (an O(1) difference in the prior weight), and
    float32 tolerances do not hide it: the same five clauses fail, "wrong in any precision"."""
    return half_normaliser(*(x.to(torch.float32) for x in (q_pred, td_target, q_pseudo)), alpha=alpha, mu_q=mu_q,
                           n_samples=n_samples, bellman_reduction=bellman_reduction)
