"""Correct: the same equations in different but equivalent forms. It must pass.

* Eq. 6 in its function-space (push-through) form  μ + Φᵀ(ΦΦᵀ + λI)⁻¹(r - Φμ1),
  which equals (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ1), with (ΦΦᵀ + λI)⁻¹ applied on the range of ΦΦᵀ (its
  null space is Φᵀ's, so it contributes nothing): accurate down to λ = 1e-300;
* Eq. 3 with K_R + σ_r²I applied through a symmetric eigendecomposition instead of a Cholesky
  factorisation, K_R's exact null space (which K_QR annihilates) left out, and a ValueError
  where σ_r² is too small for a direction the queries depend on;
* Alg. 2's prior term summed over distinct pseudo pairs with their counts;
* Eq. 8 minimised by one Newton step on the reparametrised table u = Q - μ_Q (exact for
  a quadratic), scaled by 1/2 -- a different objective with the same minimiser; the step is
  the least-norm solution of the Newton system (``lstsq``), so where Eq. 8 leaves directions
  free u stays 0 there: the minimiser nearest μ_Q, as the contract asks.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from examples.variants._tabular import bellman_loss_and_grad, design, kernel_matrix
from reference.validation import validate_inputs


@validate_inputs  # malformed input gets the contract's clear ValueError (reference/validation.py)
class ReparametrisedVariant:
    name = "reparametrised"

    def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, gamma):
        Phi = design(states, actions, next_states, terminals, policy, gamma, np.shape(q))
        return np.asarray(rewards, float) - Phi @ np.ravel(q)

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        Phi = design(states, actions, next_states, terminals, policy, gamma, (n_states, n_actions))
        lam = sigma_r2 / sigma_q2
        mu = np.full(Phi.shape[1], float(mu_q))
        resid = np.asarray(rewards, float) - Phi @ mu
        if Phi.shape[0] == 0:
            return mu.reshape(n_states, n_actions)
        w, U = np.linalg.eigh(Phi @ Phi.T)
        keep = w > Phi.shape[0] * np.finfo(float).eps * max(w.max(), 0.0)
        U, w = U[:, keep], w[keep]
        q = mu + Phi.T @ (U @ ((U.T @ resid) / (w + lam)))
        return q.reshape(n_states, n_actions)

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales, kernel_variance,
                     gamma, mu_q, sigma_r2):
        X, Xn, Xq = (np.asarray(v, float) for v in (x, x_next, x_query))
        k = lambda A, B: kernel_matrix(kernel, lengthscales, kernel_variance, A, B)  # noqa: E731
        if len(X) == 0:  # no data: Eq. 3 is the prior (K_R is 0 x 0, its eigenvalues have no max)
            return np.full(len(Xq), float(mu_q)), k(Xq, Xq)
        g = np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)
        K_R = k(X, X) - g[None, :] * k(X, Xn) - g[:, None] * k(Xn, X) + np.outer(g, g) * k(Xn, Xn)
        K_QR = k(X, Xq) - g[:, None] * k(Xn, Xq)
        w, U = scipy.linalg.eigh(K_R)
        eps, n = np.finfo(float).eps, len(X)
        rounding = w <= n * eps * max(w.max(), 0.0)
        seen = np.abs(K_QR.T @ U).max(axis=0) > 1e3 * n * eps * max(1.0, np.abs(K_QR).max())
        if np.any(rounding & seen) and sigma_r2 < 1e3 * n * eps * max(w.max(), 0.0):
            raise ValueError(f"sigma_r2 = {sigma_r2!r} is too small: K_R is singular to rounding along a "
                             "direction the queries depend on; increase sigma_r2")
        keep = ~rounding | seen
        U, inv = U[:, keep], 1.0 / (np.maximum(w[keep], 0.0) + sigma_r2)
        proj = K_QR.T @ U
        resid = np.asarray(rewards, float) - (1 - g) * mu_q
        return mu_q + proj @ (inv * (U.T @ resid)), k(Xq, Xq) - (proj * inv) @ proj.T

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        q = np.asarray(q, dtype=float)
        l_b, grad = bellman_loss_and_grad(q, states, actions, rewards, next_states, terminals, next_actions, gamma)
        flat = np.asarray(pseudo_states, dtype=int) * q.shape[1] + np.asarray(pseudo_actions, dtype=int)
        counts = np.bincount(flat, minlength=q.size).reshape(q.shape)
        scale = alpha / (len(states) * n_samples)
        prior = scale * float(np.sum(counts * (q - mu_q) ** 2))
        return l_b + prior, grad + 2 * scale * counts * (q - mu_q)

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        shape = np.shape(p_pseudo)
        Phi = design(states, actions, next_states, terminals, policy, gamma, shape)
        w = alpha * np.ravel(p_pseudo)
        # half of Eq. 8 in u = Q - μ: ½|Φu - (r - Φμ)|² + ½ Σ w u²; Newton from u = 0 is exact
        target = np.asarray(rewards, float) - Phi @ np.full(Phi.shape[1], float(mu_q))
        hessian = Phi.T @ Phi + np.diag(w)
        gradient_at_zero = -Phi.T @ target
        u = -np.linalg.lstsq(hessian, gradient_at_zero, rcond=None)[0]   # least norm: free directions stay 0
        return (u + mu_q).reshape(shape)


IMPL = ReparametrisedVariant()
