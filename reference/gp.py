"""GP off-policy evaluation (Eq. 2, Eq. 3) and the Alg. 1 objective.

Inputs are state-action vectors x = (s, a) of dimension d_s + d_a. With the prior
Q ~ GP(μ_Q, k) and Eq. 1, the rewards r_i = Q(x_i) - γ_i Q(x'_i) + ε_i, x'_i = (s'_i, π(s'_i)),
are jointly Gaussian with Q, and Eq. 3 is ordinary Gaussian conditioning.

The delta kernel k(x, y) = σ_Q² [x = y] recovers the tabular model of Section 4 (Eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from reference import model, validation


@dataclass(frozen=True)
class Kernel:
    """k_Q((s1,a1),(s2,a2)) = k_s(s1,s2) k_a(a1,a2) (Section 5.1).

    name         -- "rbf": σ² exp(-½ Σ_d ((x_d - y_d)/ℓ_d)²) over the concatenated (s, a)
                    (a product of per-dimension RBFs, so k_s·k_a factorises);
                    "delta": σ² [x = y] (exact equality of the whole vector).
    lengthscales -- one per input dimension (state dims first, then action dims); RBF only.
    variance     -- the prior variance σ_Q² = k(x, x).
    """

    name: str
    lengthscales: tuple[float, ...] = ()
    variance: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in ("rbf", "delta"):
            raise ValueError(f"unknown kernel {self.name!r}; use 'rbf' or 'delta'")
        if self.name == "rbf" and (not self.lengthscales or min(self.lengthscales) <= 0):
            raise ValueError("the RBF kernel needs positive lengthscales, one per input dimension")
        if self.variance <= 0:
            raise ValueError("kernel variance must be positive")


def kernel_matrix(kernel: Kernel, X1: np.ndarray, X2: np.ndarray) -> np.ndarray:
    """k(X1_p, X2_q) for all pairs."""
    X1, X2 = np.atleast_2d(X1), np.atleast_2d(X2)
    if kernel.name == "delta":
        return kernel.variance * np.all(X1[:, None, :] == X2[None, :, :], axis=-1).astype(float)
    ell = np.asarray(kernel.lengthscales, dtype=float)
    if ell.size != X1.shape[1]:
        raise ValueError(f"RBF kernel has {ell.size} lengthscales but inputs have {X1.shape[1]} dims")
    diff = (X1[:, None, :] - X2[None, :, :]) / ell
    return kernel.variance * np.exp(-0.5 * np.sum(diff**2, axis=-1))


def reward_prior_mean(gammas: np.ndarray, mu_q: float) -> np.ndarray:
    """m_r: E(r_i) = (1 - γ_i) μ_Q   (Section 5.1)."""
    return (1.0 - gammas) * mu_q


def reward_covariance(kernel: Kernel, X: np.ndarray, X_next: np.ndarray, gammas: np.ndarray) -> np.ndarray:
    """K_R: cov(r_i, r_j) = k(x_i,x_j) - γ_j k(x_i,x'_j) - γ_i k(x'_i,x_j) + γ_i γ_j k(x'_i,x'_j).

    (Without the noise term; Eq. 3 adds σ_r² I.)
    """
    g = np.asarray(gammas, dtype=float)
    return (kernel_matrix(kernel, X, X)
            - kernel_matrix(kernel, X, X_next) * g[None, :]
            - g[:, None] * kernel_matrix(kernel, X_next, X)
            + g[:, None] * g[None, :] * kernel_matrix(kernel, X_next, X_next))


def cross_covariance(kernel: Kernel, X: np.ndarray, X_next: np.ndarray, gammas: np.ndarray,
                     X_query: np.ndarray) -> np.ndarray:
    """K_QR (N x M): cov(Q(x_q), r_i) = k(x_q, x_i) - γ_i k(x_q, x'_i)."""
    g = np.asarray(gammas, dtype=float)
    return kernel_matrix(kernel, X, X_query) - g[:, None] * kernel_matrix(kernel, X_next, X_query)


def posterior(kernel: Kernel, X: np.ndarray, X_next: np.ndarray, rewards: np.ndarray,
              gammas: np.ndarray, X_query: np.ndarray, mu_q: float, sigma_r2: float):
    """Eq. 3: posterior mean and covariance of Q at the query state-actions.

        μ_{Q|D} = μ_Q 1 + K_QRᵀ (K_R + σ_r² I)⁻¹ (r - m_r)
        Σ_{Q|D} = K_Q - K_QRᵀ (K_R + σ_r² I)⁻¹ K_QR

    The paper prints m_r as the leading term of the mean; the prior mean of Q at the
    query points, μ_Q 1, is what Gaussian conditioning gives (erratum ``eq3-prior-mean``).
    K_Q holds k(x_p, x_q) for all query pairs (the paper lists only the diagonal).

    (K_R + σ_r² I)⁻¹ is applied through the eigendecomposition of the noise-free K_R
    (:func:`noisy_inverse_factors`), so σ_r² may be as small as floating point allows: the
    directions in which K_R is exactly singular (duplicate transitions, the delta kernel's
    unsupported trees) are the ones K_QR annihilates, and they are dropped instead of being
    divided by σ_r². Where K_R is singular to rounding in a direction the queries do depend
    on, no finite answer can be computed at that σ_r², and a ValueError says so.
    """
    rewards = np.asarray(rewards, dtype=float)
    if not np.all(np.isfinite(rewards)):
        raise ValueError("rewards contain NaN or inf; clean the dataset before inference")
    K_R = reward_covariance(kernel, X, X_next, gammas)
    K_QR = cross_covariance(kernel, X, X_next, gammas, X_query)
    U, proj, inv = noisy_inverse_factors(K_R, K_QR, sigma_r2)
    mean = mu_q + proj @ (inv * (U.T @ (rewards - reward_prior_mean(gammas, mu_q))))
    cov = kernel_matrix(kernel, X_query, X_query) - (proj * inv) @ proj.T
    return mean, cov


def noisy_inverse_factors(K_R: np.ndarray, K_QR: np.ndarray, sigma_r2: float):
    """(U, P, d) with K_QRᵀ (K_R + σ_r² I)⁻¹ = P diag(d) Uᵀ, P = K_QRᵀ U, from K_R = V diag(w) Vᵀ.

    Eigenvalues w ≤ n ε max(w) are K_R's null space to rounding. Along an exact null direction v
    of K_R = C K Cᵀ, K^{1/2} Cᵀ v = 0, so K_QRᵀ v = 0 too: such a direction contributes nothing at
    any σ_r² and is dropped (keeping it would divide rounding noise by σ_r²). A null-to-rounding
    direction along which K_QRᵀ v is not at rounding level (a genuinely tiny eigenvalue) is kept
    when σ_r² ≥ 1e3 n ε max(w), where the division is accurate, and is a ValueError otherwise
    (``validation.sigma_r2_too_small``).
    """
    n, m = K_R.shape[0], K_QR.shape[1]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((m, 0)), np.zeros(0)
    w, V = np.linalg.eigh(0.5 * (K_R + K_R.T))
    eps = np.finfo(float).eps
    tol = n * eps * max(float(w.max()), 0.0)
    near_null = w <= tol
    proj = K_QR.T @ V                                                   # K_QRᵀ V, (M, n)
    influence = np.abs(proj).max(axis=0) if proj.size else np.zeros(n)
    silent = near_null & (influence <= 1e3 * n * eps * max(1.0, float(np.abs(K_QR).max(initial=0.0))))
    loud = near_null & ~silent
    if np.any(loud) and sigma_r2 < 1e3 * tol:
        raise validation.sigma_r2_too_small(sigma_r2, tol, float(w[loud].max()))
    keep = ~silent
    return V[:, keep], proj[:, keep], 1.0 / (np.maximum(w[keep], 0.0) + sigma_r2)


def objective_estimate(q_at_dataset_states_under_pi: np.ndarray) -> float:
    """Eq. 2: J(π) ≈ (1/|D|) Σ_{s ∈ D} Q^π(s, π(s)).

    The posterior mean of J is this average of posterior means (J is linear in Q).
    """
    return float(np.mean(q_at_dataset_states_under_pi))


# ----------------------------------------------------------------------- Alg. 1

def tanh_actor(params: dict, states: np.ndarray) -> np.ndarray:
    """The probe actor of the contract: π_θ(s) = tanh(s W + b), θ = (W, b).

    A one-layer actor keeps the reference's gradient a readable chain rule; the deep
    actors of the experiments live in impls/.
    """
    return np.tanh(np.atleast_2d(states) @ params["W"] + params["b"])


def alg1_objective(params: dict, states, actions, rewards, next_states, terminals, *,
                   kernel: Kernel, gamma: float, mu_q: float, sigma_r2: float):
    """Alg. 1's J(θ) = (1/|D|) Σ_{s ∈ D} Q̂(s, π_θ(s)) and ∇_θ J, with Q̂ from Eq. 3.

    As in Appendix D, the next-state terms Q^π(s', π(s')) are stop-gradients: π_θ(s'_i)
    enters K_R, K_QR and the weights (K_R + σ_r²I)⁻¹(r - m_r), but ∇_θ flows only through
    the query actions π_θ(s) of the objective. RBF kernel only (the delta kernel has no
    useful gradient). Returns (J, {"W": dJ/dW, "b": dJ/db}).
    """
    if kernel.name != "rbf":
        raise ValueError("alg1_objective needs an RBF kernel (the delta kernel is not differentiable)")
    S, A = np.atleast_2d(states), np.atleast_2d(actions)
    S2 = np.atleast_2d(next_states)
    gammas = model.discounts(terminals, gamma)
    X = np.hstack([S, A])
    X_next = np.hstack([S2, tanh_actor(params, S2)])            # stop-gradient
    K_R = reward_covariance(kernel, X, X_next, gammas) + sigma_r2 * np.eye(len(S))
    weights = scipy.linalg.cho_solve(scipy.linalg.cho_factor(K_R),
                                     np.asarray(rewards, float) - reward_prior_mean(gammas, mu_q))
    a_query = tanh_actor(params, S)
    Xq = np.hstack([S, a_query])
    K_QR = cross_covariance(kernel, X, X_next, gammas, Xq)     # N x M (M = N queries)
    q_query = mu_q + K_QR.T @ weights
    J = float(np.mean(q_query))

    # dQ̂(x_q)/da_q = Σ_i w_i [∂_a k(x_q, x_i) - γ_i ∂_a k(x_q, x'_i)],
    # ∂_a k(x_q, y) = -k(x_q, y) (a_q - a_y) / ℓ_a²  (RBF, action dims only)
    d_s = S.shape[1]
    ell_a = np.asarray(kernel.lengthscales, float)[d_s:]
    k_data = kernel_matrix(kernel, Xq, X)                        # M x N
    k_next = kernel_matrix(kernel, Xq, X_next)                   # M x N
    diff_data = (a_query[:, None, :] - A[None, :, :]) / ell_a**2
    diff_next = (a_query[:, None, :] - X_next[None, :, d_s:]) / ell_a**2
    dq_da = (-(k_data * weights[None, :])[..., None] * diff_data
             + ((k_next * (gammas * weights)[None, :])[..., None] * diff_next)).sum(axis=1)
    g_pre = dq_da * (1.0 - a_query**2) / len(S)                  # through tanh, mean over D
    return J, {"W": S.T @ g_pre, "b": g_pre.sum(axis=0)}
