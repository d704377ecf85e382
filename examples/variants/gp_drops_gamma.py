"""Known-bad: a GP posterior whose K_R keeps only k(x_i, x_j), dropping the γ-terms.

Treating the rewards as if they were noisy observations of Q(x_i) itself ignores the TD
structure of Eq. 1: the posterior no longer equals the tabular model with a delta kernel,
nor Gaussian conditioning of Eq. 1's joint distribution (Eq. 3 fails).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from examples.variants._tabular import kernel_matrix


class GPDropsGamma:
    name = "gp-drops-gamma"

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales, kernel_variance,
                     gamma, mu_q, sigma_r2):
        X, Xn, Xq = (np.asarray(v, float) for v in (x, x_next, x_query))
        g = np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)
        k = lambda A, B: kernel_matrix(kernel, lengthscales, kernel_variance, A, B)  # noqa: E731
        K_R = k(X, X) + sigma_r2 * np.eye(len(X))          # the γ-terms of K_R dropped
        K_QR = k(X, Xq) - g[:, None] * k(Xn, Xq)
        factor = scipy.linalg.cho_factor(K_R)
        mean = mu_q + K_QR.T @ scipy.linalg.cho_solve(factor, np.asarray(rewards, float) - (1 - g) * mu_q)
        cov = k(Xq, Xq) - K_QR.T @ scipy.linalg.cho_solve(factor, K_QR)
        return mean, cov


IMPL = GPDropsGamma()
