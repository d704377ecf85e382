"""Correct but fragile: Eq. 3 by a Cholesky factorisation of K_R + σ_r²I.

    μ_{Q|D} = μ_Q 1 + K_QRᵀ (K_R + σ_r²I)⁻¹ (r - m_r),   Σ_{Q|D} = K_Q - K_QRᵀ (K_R + σ_r²I)⁻¹ K_QR,

the textbook GP solve: K_R + σ_r²I is symmetric positive definite for every σ_r² > 0, so
factor it (Cholesky) and back-substitute. The formula is the paper's (with the prior mean of Q
leading the mean, erratum ``eq3-prior-mean``), and for σ_r² well above rounding it is right.
But K_R is exactly singular wherever the data repeat a transition (two equal rows) or leave a
delta-kernel tree unsupported, and then K_R + σ_r²I is singular to rounding once σ_r² falls
below ~1e-16 · ‖K_R‖: the factorisation fails (LinAlgError) or returns rounding noise divided
by σ_r², although Eq. 3 is well defined there and tends to the σ_r → 0 limits of App. B.
``cvp-audit`` reports this variant as fragile, not wrong, and
``cvp-audit examples.variants.eq3_cholesky:IMPL --min-lambda 1e-6`` conforms. The reference's
eigendecomposition (``reference.gp.noisy_inverse_factors``) is what an implementation meant
for every σ_r² does instead.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from examples.variants._tabular import kernel_matrix
from reference.validation import validate_inputs


@validate_inputs  # malformed input gets the contract's clear ValueError (reference/validation.py)
class Eq3Cholesky:
    name = "eq3-cholesky"

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales, kernel_variance,
                     gamma, mu_q, sigma_r2):
        X, Xn, Xq = (np.asarray(v, float) for v in (x, x_next, x_query))
        g = np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)
        k = lambda A, B: kernel_matrix(kernel, lengthscales, kernel_variance, A, B)  # noqa: E731
        K_R = k(X, X) - g[None, :] * k(X, Xn) - g[:, None] * k(Xn, X) + np.outer(g, g) * k(Xn, Xn)
        K_QR = k(X, Xq) - g[:, None] * k(Xn, Xq)
        factor = scipy.linalg.cho_factor(K_R + sigma_r2 * np.eye(len(X)))
        mean = mu_q + K_QR.T @ scipy.linalg.cho_solve(factor, np.asarray(rewards, float) - (1 - g) * mu_q)
        cov = k(Xq, Xq) - K_QR.T @ scipy.linalg.cho_solve(factor, K_QR)
        return mean, cov


IMPL = Eq3Cholesky()
