"""Alg. 2's critic loss in JAX: the single source of truth for the jax deep trainer and the jax
contract's ``alg2_critic_loss`` (``impls.jax_impl.core``), as
``impls.torch_impl.deep.regularisers.cvp_critic_loss`` is for torch. Call it through the module
(``regularisers.cvp_critic_loss``) so that one change reaches both.
"""

from __future__ import annotations


def cvp_critic_loss(q_pred, td_target, q_pseudo, *, alpha, mu_q, n_samples, bellman_reduction="sum",
                    batch_size=None):
    """Alg. 2 for one critic or a stack of critics (leading axes broadcast, last axis = samples).

        L_B   = Σ_B (Q(s,a) - y)²            (bellman_reduction "sum": Eq. 4 / Alg. 2 as printed)
              = mean_B (Q(s,a) - y)²         ("mean": CORL's F.mse_loss, the scale α was tuned at)
        prior = α / (|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q(s_p, a_p) - μ_Q)²

    q_pred, td_target: (..., |B|); q_pseudo: (..., P) with P = 2|B|n pseudo pairs (erratum
    ``alg2-normaliser``). ``td_target`` is used as given (the trainer passes a stopped target
    value; the tabular contract passes r + γ_i Q(s', a') with its gradient). ``batch_size``
    is |B| when the inputs carry padding rows (default: the last axis of ``q_pred``).
    Returns (bellman, prior), each of shape ``q_pred.shape[:-1]``.
    """
    td = q_pred - td_target
    sq = td * td
    bellman = sq.sum(-1) if bellman_reduction == "sum" else sq.mean(-1)
    batch = q_pred.shape[-1] if batch_size is None else batch_size
    dev = q_pseudo - mu_q
    prior = (alpha / (batch * n_samples)) * (dev * dev).sum(-1)
    return bellman, prior
