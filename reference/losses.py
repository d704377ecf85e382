"""The deep CVP loss (Eq. 4), its tabular form (Eq. 8, Claim 5), the prior variance it
implies (Eq. 9), and the critic loss of Alg. 2 for given pseudo-data.

Bellman terms use Eq. 1's γ_i (0 into a terminal state); Eq. 4 and Eq. 8 print γ, which
is the same thing only under Appendix B's absorbing-terminal convention (erratum
``eq4-terminal-discount``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from reference import model
from reference.mdp import TabularDataset


def eq4_loss(q_sa: np.ndarray, q_next: np.ndarray, rewards: np.ndarray, gammas: np.ndarray,
             q_pseudo: np.ndarray, pseudo_weights: np.ndarray, alpha: float, mu_q: float) -> float:
    """Eq. 4: L = Σ_D (Q(s,a) - r - γ_i Q(s', π(s')))² + α E_{p_pseudo}(Q(s,a) - μ_Q)².

    Takes critic values already evaluated: q_sa at the data, q_next at (s', π(s')), q_pseudo
    at the support of p_pseudo with probabilities ``pseudo_weights`` (summing to 1).
    """
    w = np.asarray(pseudo_weights, dtype=float)
    if np.any(w < 0) or not np.isclose(w.sum(), 1.0):
        raise ValueError("pseudo_weights must be a probability vector (non-negative, summing to 1)")
    td = q_sa - rewards - gammas * q_next
    return float(td @ td + alpha * w @ (q_pseudo - mu_q) ** 2)


def eq8_loss(q: np.ndarray, dataset: TabularDataset, policy, gamma: float,
             p_pseudo: np.ndarray, alpha: float, mu_q: float) -> float:
    """Eq. 8 (Claim 5): Eq. 4 with a tabular Q and p_pseudo a table over all of S × A."""
    q = np.asarray(q, dtype=float).reshape(dataset.n_states, dataset.n_actions)
    pi = np.asarray(policy, dtype=int)
    gammas = model.transition_discounts(dataset, gamma)
    return eq4_loss(q[dataset.s, dataset.a], q[dataset.s_next, pi[dataset.s_next]], dataset.r, gammas,
                    q.ravel(), np.ravel(p_pseudo), alpha, mu_q)


def eq9_prior_variance(p_pseudo: np.ndarray, alpha: float, sigma_r2: float) -> np.ndarray:
    """Eq. 9: σ_Q²(s, a) = σ_r² / (α p_pseudo(s, a))  (infinite where p_pseudo = 0)."""
    p = np.asarray(p_pseudo, dtype=float)
    with np.errstate(divide="ignore"):
        return sigma_r2 / (alpha * p)


def claim5_pseudo_distribution(prior_variance: np.ndarray, sigma_r2: float):
    """Claim 5 read backwards: p_pseudo = (1/α) σ_r²/σ_Q²(s,a), with α = Σ σ_r²/σ_Q² so it normalises.

    Returns (p_pseudo, alpha).
    """
    precision = sigma_r2 / np.asarray(prior_variance, dtype=float)
    alpha = float(precision.sum())
    return precision / alpha, alpha


def alg2_loss(q: np.ndarray, states, actions, rewards, next_states, terminals, next_actions,
              pseudo_states, pseudo_actions, *, n_samples: int, gamma: float, alpha: float, mu_q: float):
    """Alg. 2 for a tabular critic and given pseudo-data; returns (L, ∂L/∂Q).

        L = L_B + α/(|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q(s_p, a_p) - μ_Q)²,
        L_B = Σ_B (Q(s,a) - r - γ_i Q(s', a'))²,   a' = ``next_actions`` (π(s') or a sample).

    S_B holds both s and s' of every transition (2|B| states) and n actions each, so the
    prior sum has 2|B|n terms over a |B|n normaliser (see erratum ``alg2-normaliser``).
    The gradient is the full derivative of L as a function of the table (Eq. 4 read as
    L(θ) with θ = Q), next-state terms included.
    """
    q = np.asarray(q, dtype=float)
    s, a, s2 = (np.asarray(v, dtype=int) for v in (states, actions, next_states))
    a2 = np.asarray(next_actions, dtype=int)
    sp, ap = np.asarray(pseudo_states, dtype=int), np.asarray(pseudo_actions, dtype=int)
    gammas = model.discounts(terminals, gamma)
    td = q[s, a] - np.asarray(rewards, float) - gammas * q[s2, a2]
    dev = q[sp, ap] - mu_q
    scale = alpha / (len(s) * n_samples)
    loss = float(td @ td + scale * dev @ dev)
    grad = np.zeros_like(q)
    np.add.at(grad, (s, a), 2.0 * td)
    np.add.at(grad, (s2, a2), -2.0 * gammas * td)
    np.add.at(grad, (sp, ap), 2.0 * scale * dev)
    return loss, grad


def alg2_pseudo_states(states, next_states) -> np.ndarray:
    """S_B = {s, s' | (s, a, r, s') ∈ B}: every batch state and next state (2|B| entries)."""
    return np.concatenate([np.asarray(states), np.asarray(next_states)])


def alg2_pseudo_actions_stochastic(rng: np.random.Generator, policy_probs: np.ndarray,
                                   pseudo_states: np.ndarray, n_samples: int):
    """Alg. 2, stochastic π: a_p ~ π(·|s_p), n per state. Returns (states, actions) flattened."""
    probs = np.asarray(policy_probs, dtype=float)[np.asarray(pseudo_states, dtype=int)]
    cum = np.cumsum(probs, axis=1)
    u = rng.random((len(pseudo_states), n_samples, 1))
    acts = np.minimum((u > cum[:, None, :]).sum(axis=-1), probs.shape[1] - 1)
    return np.repeat(np.asarray(pseudo_states), n_samples), acts.ravel()


def alg2_pseudo_actions_deterministic(rng: np.random.Generator, policy_actions: np.ndarray,
                                      n_samples: int, sigma_a: float) -> np.ndarray:
    """Alg. 2, deterministic π: a_p = π(s_p) + σ_a z, z ~ N(0, I); shape (|S_B|, n, d_a)."""
    mu = np.atleast_2d(policy_actions)
    return mu[:, None, :] + sigma_a * rng.standard_normal((mu.shape[0], n_samples, mu.shape[1]))


def eq8_minimiser(dataset: TabularDataset, policy, gamma: float, p_pseudo: np.ndarray,
                  alpha: float, mu_q: float) -> np.ndarray:
    """The minimiser of Eq. 8 nearest μ_Q: argmin_Q Σ(ΦQ - r)² + α Σ p (Q - μ_Q)², and among
    several minimisers the one with the smallest ‖Q - μ_Q 1‖ (erratum ``eq8-nearest-minimiser``).

    Eq. 8 is a least-squares problem in δ = Q - μ_Q 1: ‖M δ - b‖² with M = [Φ; diag(√(α p))],
    b = [r - Φ μ_Q 1; 0]. Where α p > 0 everywhere M has full column rank and this is the
    closed form (ΦᵀΦ + α diag(p))⁻¹(Φᵀr + α p μ_Q). Where α = 0 or p has zeros, the
    directions ker M = {δ : δ = 0 where α p > 0, Φ δ = 0} are free: :func:`eq8_free_directions`
    finds them from the SVD of Φ's columns with α p = 0, and they are pinned at δ = 0 by
    appending the rows Nᵀ δ = 0 (which leaves the minimum unchanged: the free part of any
    minimiser can be removed without changing the loss). The stacked system has full column
    rank and is solved by QR (least squares, not the normal equations).
    """
    Phi = model.design_matrix(dataset, policy, gamma)
    weight = np.sqrt(float(alpha) * np.ravel(p_pseudo).astype(float))
    mu = float(mu_q) * np.ones(Phi.shape[1])
    free = eq8_free_directions(Phi, weight == 0.0)
    M = np.vstack([Phi, np.diag(weight), free.T])
    b = np.concatenate([dataset.r - Phi @ mu, np.zeros(Phi.shape[1] + free.shape[1])])
    delta = scipy.linalg.lstsq(M, b, lapack_driver="gelsy")[0]
    return (mu + delta).reshape(dataset.n_states, dataset.n_actions)


def semi_gradient_fixed_point(dataset: TabularDataset, policy, gamma: float, p_pseudo: np.ndarray,
                              alpha: float, mu_q: float) -> np.ndarray:
    """The fixed point of semi-gradient TD on Eq. 8: what Alg. 2's critic update converges to, for
    a tabular critic and a fixed policy, when the bootstrap target comes from a target network
    that tracks the critic (a consequence of Alg. 2, not in the paper: clause ``alg:2-target``).

    With the target Q̄(s', π(s')) held fixed, Eq. 8's gradient in Q is
    2 Eᵀ(E Q - r - Γ N Q̄) + 2α P (Q - μ_Q), where E and N are the one-hot rows of (s_i, a_i) and
    (s'_i, π(s'_i)), Γ = diag(γ_i) (Eq. 1) and P = diag(p_pseudo). A target network that tracks
    the critic stops moving where Q̄ = Q and this vanishes:

        (EᵀΦ + α P) Q = Eᵀ r + α P μ_Q,      Φ = E - Γ N  (App. B's design matrix).

    Eq. 8's minimiser solves (ΦᵀΦ + α P) Q = Φᵀ r + α P μ_Q instead; the two agree when no
    transition bootstraps (every γ_i = 0). A state-action with no data and no pseudo mass gets no
    gradient and keeps its initial value μ_Q; on the others the system is strictly diagonally
    dominant (row x: n_x + α p_x against at most γ n_x off the diagonal, n_x the transitions
    from x), so the fixed point is unique and fitted-Q iteration reaches it at rate γ.
    """
    Phi = model.design_matrix(dataset, policy, gamma)
    n_x = Phi.shape[1]
    x = np.asarray(dataset.s, dtype=int) * dataset.n_actions + np.asarray(dataset.a, dtype=int)
    E = np.zeros((len(dataset), n_x))
    E[np.arange(len(dataset)), x] = 1.0
    p = float(alpha) * np.ravel(p_pseudo).astype(float)
    seen = (E.sum(0) > 0) | (p > 0)                        # the entries the update moves
    A = (E.T @ Phi + np.diag(p))[np.ix_(seen, seen)]
    mu = float(mu_q) * np.ones(n_x)
    rhs = (E.T @ (dataset.r - Phi @ mu))[seen]             # in δ = Q - μ_Q, with δ = 0 where unseen
    q = mu.copy()
    if seen.any():
        q[seen] += np.linalg.solve(A, rhs)
    return q.reshape(dataset.n_states, dataset.n_actions)


def eq8_free_directions(Phi: np.ndarray, zero: np.ndarray) -> np.ndarray:
    """The directions Eq. 8 does not see, as orthonormal columns: ker Φ among the vectors supported
    on the state-actions ``zero`` (a mask: α p = 0 there), embedded in all of X (none when α p > 0
    everywhere)."""
    basis = np.zeros((Phi.shape[1], 0))
    if zero.any():
        sub = Phi[:, zero]
        if sub.shape[0] == 0:
            sub_null = np.eye(int(zero.sum()))
        else:
            sub_null = scipy.linalg.null_space(sub, rcond=max(sub.shape) * np.finfo(float).eps)
        basis = np.zeros((Phi.shape[1], sub_null.shape[1]))
        basis[zero] = sub_null
    return basis


def gaussian_posterior_mean(dataset: TabularDataset, policy, gamma: float, prior_variance: np.ndarray,
                            mu_q: float, sigma_r2: float) -> np.ndarray:
    """Posterior mean for independent priors N(μ_Q, σ_Q²(s,a)) by Gaussian conditioning.

    r = ΦQ + ε, Q ~ N(μ 1, D), D = diag(σ_Q²):  E(Q|r) = μ 1 + D Φᵀ (Φ D Φᵀ + σ_r² I)⁻¹ (r - Φ μ 1).
    This is Eq. 3 with a heteroscedastic delta kernel and the route Claim 5's proof does not
    take, so it checks the claim independently.
    """
    Phi = model.design_matrix(dataset, policy, gamma)
    D = np.diag(np.ravel(prior_variance).astype(float))
    mu = mu_q * np.ones(Phi.shape[1])
    K = Phi @ D @ Phi.T + sigma_r2 * np.eye(Phi.shape[0])
    q = mu + D @ Phi.T @ np.linalg.solve(K, dataset.r - Phi @ mu)
    return q.reshape(dataset.n_states, dataset.n_actions)
