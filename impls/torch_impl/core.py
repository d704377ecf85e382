"""The paper's equations as batched float64 torch functions.

Every function takes and returns ``torch.Tensor``s of dtype float64 (indices int64). The
float64 dtype is set per tensor with :func:`as_f64`; the global torch default dtype is
never changed. Linear systems are solved with ``torch.linalg.cholesky`` and
``torch.cholesky_solve`` (never an explicit inverse), and every gradient comes from
autograd.

Notation follows the paper: x = (s, a) is a state-action vector, x'_i = (s'_i, π(s'_i)),
γ_i = γ for a transition into a non-terminal state and 0 into a terminal one (Eq. 1).
"""

from __future__ import annotations

import numpy as np
import torch

from impls.torch_impl.deep import regularisers  # called through the module: one source of truth (a test swaps it)
from reference import validation

F64 = torch.float64
I64 = torch.int64

KERNELS = ("rbf", "delta")


# ------------------------------------------------------------------ conversions

def as_f64(x) -> torch.Tensor:
    """A float64 tensor (copied from NumPy / Python data, or cast from a tensor)."""
    if isinstance(x, torch.Tensor):
        return x.to(F64)
    return torch.from_numpy(np.array(x, dtype=np.float64, order="C"))      # a copy; any strides


def as_i64(x) -> torch.Tensor:
    """An int64 index tensor."""
    if isinstance(x, torch.Tensor):
        return x.to(I64)
    return torch.from_numpy(np.array(x, dtype=np.int64, order="C"))


def as_bool(x) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(torch.bool)
    return torch.from_numpy(np.array(x, dtype=bool, order="C"))


def atleast_2d(x: torch.Tensor) -> torch.Tensor:
    """np.atleast_2d for tensors: a vector becomes one row."""
    return x.reshape(1, -1) if x.dim() < 2 else x


def to_numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


# ------------------------------------------------------------------ Eq. 1

def transition_discounts(terminals: torch.Tensor, gamma: float) -> torch.Tensor:
    """γ_i of Eq. 1: γ into a non-terminal state, 0 into a terminal one."""
    terminals = as_bool(terminals)
    return torch.where(terminals, torch.zeros((), dtype=F64), torch.full((), float(gamma), dtype=F64))


def design_matrix(states, actions, next_states, terminals, policy, *, n_states: int,
                  n_actions: int, gamma: float) -> torch.Tensor:
    """Φ (App. B): row i is e_{x_i} - γ_i e_{x'_i}, x_i = (s_i, a_i), x'_i = (s'_i, π(s'_i)).

    Built by scatter-add, so a self-loop x_i = x'_i gets 1 - γ_i as App. B's case analysis
    says, and a terminal transition (γ_i = 0) reduces to the indicator of x_i.
    """
    s, a, s2 = as_i64(states), as_i64(actions), as_i64(next_states)
    pi = as_i64(policy)
    g = transition_discounts(terminals, gamma)
    n = s.shape[0]
    rows = torch.arange(n, dtype=I64)
    x_src = s * n_actions + a
    x_next = s2 * n_actions + pi[s2]
    phi = torch.zeros((n, n_states * n_actions), dtype=F64)
    phi.index_put_((rows, x_src), torch.ones(n, dtype=F64), accumulate=True)
    phi.index_put_((rows, x_next), -g, accumulate=True)
    return phi


def bellman_residuals(q: torch.Tensor, states, actions, rewards, next_states, terminals, policy,
                      gamma: float) -> torch.Tensor:
    """Eq. 1 solved for the noise: ε_i = r_i - (Q(s_i, a_i) - γ_i Q(s'_i, π(s'_i)))."""
    s, a, s2 = as_i64(states), as_i64(actions), as_i64(next_states)
    pi = as_i64(policy)
    g = transition_discounts(terminals, gamma)
    return as_f64(rewards) - (q[s, a] - g * q[s2, pi[s2]])


# ------------------------------------------------------------------ Eq. 6

def tabular_posterior_mean(phi: torch.Tensor, rewards: torch.Tensor, mu_q: float, lam: float) -> torch.Tensor:
    """Eq. 6: Q̂_λ(μ) = (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ), λ = σ_r²/σ_Q², in its spectral form.

    With Q = μ1 + δ and the thin SVD Φ = U diag(σ) Vᵀ, δ = V diag(σ/(σ² + λ)) Uᵀ(r - Φμ1): the
    same expression, accurate for every λ ≥ 0 (the normal equations' condition number ‖Φ‖²/λ
    ruins them below λ ≈ 1e-12). Singular values at rounding level (≤ max(shape) ε σ_max) are
    Φ's kernel and are dropped; unobserved state-actions get μ_Q.
    """
    n_x = phi.shape[1]
    mu = torch.full((n_x,), float(mu_q), dtype=F64)
    if phi.shape[0] == 0 or not np.isfinite(lam):
        return mu
    U, sigma, Vh = torch.linalg.svd(phi, full_matrices=False)
    keep = sigma > max(phi.shape) * torch.finfo(F64).eps * sigma[0]
    U, sigma, Vh = U[:, keep], sigma[keep], Vh[keep]
    return mu + Vh.T @ (sigma / (sigma * sigma + lam) * (U.T @ (rewards - phi @ mu)))


# ------------------------------------------------------------------ kernels (Sec. 5.1)

def check_kernel(kernel: str, lengthscales, variance: float) -> None:
    """The same argument checks as the reference's ``gp.Kernel``."""
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; use 'rbf' or 'delta'")
    if kernel == "rbf" and (not tuple(lengthscales) or min(lengthscales) <= 0):
        raise ValueError("the RBF kernel needs positive lengthscales, one per input dimension")
    if variance <= 0:
        raise ValueError("kernel variance must be positive")


def rbf_kernel(X1: torch.Tensor, X2: torch.Tensor, lengthscales: torch.Tensor, variance: float) -> torch.Tensor:
    """k(x, y) = σ_Q² exp(-½ Σ_d ((x_d - y_d)/ℓ_d)²): a product of per-dimension RBFs, so
    k((s1,a1),(s2,a2)) = k_s(s1,s2) k_a(a1,a2) factorises as Section 5.1 requires.

    Computed from pairwise differences (not the ‖x‖² - 2xᵀy + ‖y‖² expansion) so that it is
    exact at x = y and agrees with the reference to rounding, accumulated one input
    dimension at a time (2-d tensors only: no (M1, M2, d) temporary); (M1, M2) result.
    """
    if lengthscales.numel() != X1.shape[1]:
        raise ValueError(f"RBF kernel has {lengthscales.numel()} lengthscales but inputs have {X1.shape[1]} dims")
    sq = None
    for d in range(X1.shape[1]):
        diff = (X1[:, d].unsqueeze(1) - X2[:, d].unsqueeze(0)) / lengthscales[d]
        sq = diff * diff if sq is None else sq + diff * diff
    if sq is None:                                    # zero-dimensional inputs: k ≡ σ_Q²
        sq = torch.zeros((X1.shape[0], X2.shape[0]), dtype=F64)
    return variance * torch.exp(-0.5 * sq)


def delta_kernel(X1: torch.Tensor, X2: torch.Tensor, variance: float) -> torch.Tensor:
    """k(x, y) = σ_Q² [x = y], exact equality of the whole input vector (Sec. 4 as a GP)."""
    equal = (X1.unsqueeze(1) == X2.unsqueeze(0)).all(-1)
    return variance * equal.to(F64)


def kernel_matrix(kernel: str, X1: torch.Tensor, X2: torch.Tensor, lengthscales, variance: float) -> torch.Tensor:
    """k(X1_p, X2_q) for all pairs, kernel "rbf" or "delta"."""
    X1, X2 = atleast_2d(X1), atleast_2d(X2)
    if kernel == "delta":
        return delta_kernel(X1, X2, variance)
    return rbf_kernel(X1, X2, as_f64(lengthscales), variance)


# ------------------------------------------------------------------ Eq. 3

def reward_prior_mean(gammas: torch.Tensor, mu_q: float) -> torch.Tensor:
    """m_r: E(r_i) = (1 - γ_i) μ_Q (Sec. 5.1)."""
    return (1.0 - gammas) * mu_q


def reward_covariance(k_xx: torch.Tensor, k_xxn: torch.Tensor, k_xnxn: torch.Tensor,
                      gammas: torch.Tensor) -> torch.Tensor:
    """K_R (Sec. 5.1): cov(r_i, r_j) = k(x_i,x_j) - γ_j k(x_i,x'_j) - γ_i k(x'_i,x_j) + γ_i γ_j k(x'_i,x'_j).

    Takes the kernel blocks k(X, X), k(X, X') and k(X', X') (k(X', X) = k(X, X')ᵀ for a
    symmetric kernel). Without the noise term; Eq. 3 adds σ_r² I.
    """
    g = gammas
    return (k_xx - k_xxn * g.unsqueeze(0) - g.unsqueeze(1) * k_xxn.T
            + g.unsqueeze(1) * g.unsqueeze(0) * k_xnxn)


def cross_covariance(k_xq: torch.Tensor, k_xnq: torch.Tensor, gammas: torch.Tensor) -> torch.Tensor:
    """K_QR (N, M) (Sec. 5.1): cov(Q(x_q), r_i) = k(x_q, x_i) - γ_i k(x_q, x'_i)."""
    return k_xq - gammas.unsqueeze(1) * k_xnq


def cholesky(K: torch.Tensor) -> torch.Tensor:
    """Lower Cholesky factor; a non-positive-definite K raises numpy.linalg.LinAlgError, as
    the reference's scipy.linalg.cho_factor does."""
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) != 0:
        raise np.linalg.LinAlgError(
            f"K_R + σ_r² I is not positive definite (leading minor {int(info)}); increase sigma_r2")
    return L


def reward_weights(L: torch.Tensor, rewards: torch.Tensor, gammas: torch.Tensor, mu_q: float) -> torch.Tensor:
    """(K_R + σ_r² I)⁻¹ (r - m_r) of Eq. 3, by a Cholesky solve with the factor L."""
    resid = rewards - reward_prior_mean(gammas, mu_q)
    return torch.cholesky_solve(resid.unsqueeze(-1), L).squeeze(-1)


def gp_posterior(X: torch.Tensor, X_next: torch.Tensor, rewards: torch.Tensor, gammas: torch.Tensor,
                 X_query: torch.Tensor, *, kernel: str, lengthscales, variance: float, mu_q: float,
                 sigma_r2: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 3: posterior mean (M,) and covariance (M, M) of Q at the query state-actions.

        μ_{Q|D} = μ_Q 1 + K_QRᵀ (K_R + σ_r² I)⁻¹ (r - m_r)
        Σ_{Q|D} = K_Q - K_QRᵀ (K_R + σ_r² I)⁻¹ K_QR

    The leading term of the mean is the prior mean of Q at the queries, μ_Q 1 (the paper
    prints m_r; erratum ``eq3-prior-mean``). K_Q holds k for all query pairs.
    """
    if not bool(torch.isfinite(rewards).all()):
        raise ValueError("rewards contain NaN or inf; clean the dataset before inference")

    def k(A, B):
        return kernel_matrix(kernel, A, B, lengthscales, variance)

    X, X_next, X_query = atleast_2d(X), atleast_2d(X_next), atleast_2d(X_query)
    K_R = reward_covariance(k(X, X), k(X, X_next), k(X_next, X_next), gammas)
    K_QR = cross_covariance(k(X, X_query), k(X_next, X_query), gammas)
    U, proj, inv = noisy_inverse_factors(K_R, K_QR, sigma_r2)
    mean = mu_q + proj @ (inv * (U.T @ (rewards - reward_prior_mean(gammas, mu_q))))
    cov = k(X_query, X_query) - (proj * inv) @ proj.T
    return mean, cov


def noisy_inverse_factors(K_R: torch.Tensor, K_QR: torch.Tensor, sigma_r2: float):
    """(U, P, d) with K_QRᵀ (K_R + σ_r² I)⁻¹ = P diag(d) Uᵀ, P = K_QRᵀ U, from the eigendecomposition of
    the noise-free K_R, so that σ_r² may be as small as floating point allows.

    Eigen-directions with w ≤ n ε max(w) along which K_QRᵀ v is at rounding level are K_R's exact
    null space (duplicate transitions, the delta kernel's unsupported trees), which K_QR
    annihilates: dropped. A null-to-rounding direction the queries do depend on is kept when
    σ_r² ≥ 1e3 n ε max(w) and is a ValueError naming sigma_r2 otherwise (no accurate answer).
    """
    n = K_R.shape[0]
    w, V = torch.linalg.eigh(0.5 * (K_R + K_R.T))
    eps = torch.finfo(F64).eps
    # An empty dataset (n = 0) has no eigenvalue, and torch's max() of nothing raises; the largest is
    # then taken as 0 (tol = 0, nothing kept), so the factors are empty and Eq. 3 gives the prior
    # μ_Q 1, K_Q of Q ~ GP(μ_Q, k) (Sec. 5.1), as the reference does. For n ≥ 1 this is w.max().
    w_max = float(w.max()) if n else 0.0
    tol = n * eps * max(w_max, 0.0)
    near_null = w <= tol
    proj = K_QR.T @ V                                          # K_QRᵀ V, (M, n)
    influence = proj.abs().amax(dim=0) if proj.numel() else torch.zeros(n, dtype=F64)
    k_scale = max(1.0, float(K_QR.abs().max())) if K_QR.numel() else 1.0
    silent = near_null & (influence <= 1e3 * n * eps * k_scale)
    loud = near_null & ~silent
    if bool(loud.any()) and sigma_r2 < 1e3 * tol:
        raise validation.sigma_r2_too_small(sigma_r2, tol, float(w[loud].max()))
    keep = ~silent
    return V[:, keep], proj[:, keep], 1.0 / (w[keep].clamp(min=0.0) + sigma_r2)


# ------------------------------------------------------------------ Alg. 1 (probe actor)

def tanh_actor(W: torch.Tensor, b: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
    """The contract's probe actor π_θ(s) = tanh(s W + b), θ = (W, b)."""
    return torch.tanh(atleast_2d(states) @ W + b)


def alg1_objective(actor, S: torch.Tensor, A: torch.Tensor, rewards: torch.Tensor, S_next: torch.Tensor,
                   gammas: torch.Tensor, *, lengthscales, variance: float, mu_q: float,
                   sigma_r2: float) -> torch.Tensor:
    """Alg. 1: J(θ) = (1/|D|) Σ_{s ∈ D} Q̂(s, π_θ(s)), Q̂ the Eq. 3 posterior mean (RBF kernel).

    ``actor`` maps states to actions differentiably. As in App. D, the next-state actions
    π_θ(s'_i) are stop-gradients (``.detach()``, like a target network): they enter K_R,
    K_QR and the weights, but ∇_θ J flows only through the query actions π_θ(s).
    Returns J as a 0-d tensor; call ``.backward()`` for ∇_θ J.
    """
    ell = as_f64(lengthscales)
    X = torch.cat([S, A], dim=1)
    X_next = torch.cat([S_next, actor(S_next).detach()], dim=1)    # App. D: stop-gradient
    n = rewards.shape[0]
    K_R = reward_covariance(rbf_kernel(X, X, ell, variance), rbf_kernel(X, X_next, ell, variance),
                            rbf_kernel(X_next, X_next, ell, variance), gammas)
    L = cholesky(K_R + sigma_r2 * torch.eye(n, dtype=F64))
    w = reward_weights(L, rewards, gammas, mu_q)                     # Eq. 3 weights
    X_query = torch.cat([S, actor(S)], dim=1)                        # (s, π_θ(s)), s ∈ D
    K_QR = cross_covariance(rbf_kernel(X, X_query, ell, variance),
                            rbf_kernel(X_next, X_query, ell, variance), gammas)
    q_query = mu_q + K_QR.T @ w                                      # Eq. 3 mean
    return q_query.mean()                                            # Eq. 2


# ------------------------------------------------------------------ Eq. 4 / 8, Alg. 2

def alg2_loss(q: torch.Tensor, states, actions, rewards, next_states, gammas: torch.Tensor,
              next_actions, pseudo_states, pseudo_actions, *, n_samples: int, alpha: float,
              mu_q: float) -> torch.Tensor:
    """Alg. 2 (Eq. 4) for a tabular critic and given pseudo-data:

        L = Σ_B (Q(s,a) - r - γ_i Q(s', a'))² + α/(|B| n) Σ_p (Q(s_p, a_p) - μ_Q)²,

    γ_i from Eq. 1 (erratum ``eq4-terminal-discount``); the pseudo sum runs over the 2|B|n
    pairs given with a |B|n normaliser (erratum ``alg2-normaliser``).

    The loss itself is :func:`impls.torch_impl.deep.regularisers.cvp_critic_loss`, the function
    the deep CVP trainers (CVP-SAC, CVP-TD3) train with: here Q is the table, the Bellman term is
    Eq. 4's sum, and the target r + γ_i Q(s', a') keeps its gradient (Eq. 4 as a function of Q).
    """
    s, a, s2, a2 = (as_i64(v) for v in (states, actions, next_states, next_actions))
    sp, ap = as_i64(pseudo_states), as_i64(pseudo_actions)
    td_target = as_f64(rewards) + gammas * q[s2, a2]
    bellman, prior = regularisers.cvp_critic_loss(q[s, a], td_target, q[sp, ap], alpha=alpha, mu_q=mu_q,
                                                  n_samples=n_samples, bellman_reduction="sum")
    return bellman + prior


def eq8_loss(q: torch.Tensor, s: torch.Tensor, a: torch.Tensor, rewards: torch.Tensor, s2: torch.Tensor,
             a2: torch.Tensor, gammas: torch.Tensor, p_pseudo: torch.Tensor, alpha: float,
             mu_q: float) -> torch.Tensor:
    """Eq. 8 (App. E, Claim 5): Σ_D (Q(s,a) - r - γ_i Q(s', π(s')))² + α Σ_{s,a} p(s,a) (Q(s,a) - μ_Q)²."""
    td = q[s, a] - rewards - gammas * q[s2, a2]
    return td @ td + alpha * (p_pseudo * (q - mu_q) ** 2).sum()


def minimise_eq8(s: torch.Tensor, a: torch.Tensor, rewards: torch.Tensor, s2: torch.Tensor,
                 a2: torch.Tensor, gammas: torch.Tensor, p_pseudo: torch.Tensor, alpha: float,
                 mu_q: float, *, grad_tol: float = 1e-13, inner_tol: float = 1e-5,
                 max_rounds: int = 30) -> torch.Tensor:
    """Minimise Eq. 8 over the Q table with torch.optim.LBFGS (strong-Wolfe line search).

    Starts at Q ≡ μ_Q. Eq. 8 is a convex quadratic whose gradient always lies in the range
    of its Hessian H = 2(ΦᵀΦ + α diag(p)), so directions the loss does not see (p = 0 and
    not in D) stay at μ_Q: the same minimiser the reference's L-BFGS finds.

    Run to convergence in rounds. A single LBFGS run stalls near the optimum in float64:
    torch's LBFGS drops curvature pairs with sᵀy ≤ 1e-10 and its line search compares
    loss values whose changes fall below rounding of the O(1) loss, long before Q is
    accurate to 1e-8. So round k re-centres and rescales: with Q_k the current table,
    g_k = ∇L(Q_k) (autograd) and c = max|g_k|, it minimises over δ

        f(δ) = (L(Q_k + c δ) - L(Q_k)) / c² = (g_k / c)·δ + ‖Φδ‖² + α Σ p δ²

    (exact, Eq. 8 being quadratic; the second part is Eq. 8 itself with r = 0, μ_Q = 0)
    until |∇f| ≤ inner_tol, then sets Q_{k+1} = Q_k + c δ. f is O(1) in every round, and
    rounds stop once max|∇L| ≤ grad_tol · scale, scale = max(1, max|Φᵀr + α p μ_Q|).
    Three rounds are typical; the result matches the closed-form minimiser to ~1e-11.
    """
    with torch.no_grad():
        b = torch.zeros_like(p_pseudo)                  # Φᵀr as a table
        b.index_put_((s, a), rewards, accumulate=True)
        b.index_put_((s2, a2), -gammas * rewards, accumulate=True)
        scale = max(1.0, float((b + alpha * p_pseudo * mu_q).abs().max()))
    tol = grad_tol * scale
    zero_r = torch.zeros_like(rewards)
    q = torch.full(p_pseudo.shape, float(mu_q), dtype=F64)
    best, best_g = q, float("inf")
    for _ in range(max_rounds):
        q_req = q.clone().requires_grad_(True)
        (g_k,) = torch.autograd.grad(eq8_loss(q_req, s, a, rewards, s2, a2, gammas, p_pseudo, alpha, mu_q),
                                     q_req)                                  # ∇ Eq. 8 at Q_k
        g_max = float(g_k.abs().max())
        if not np.isfinite(g_max) or g_max >= best_g:
            break                                                            # no further progress
        best, best_g = q, g_max
        if g_max <= tol:
            break
        c = g_max
        g_hat = g_k / c
        delta = torch.zeros_like(q, requires_grad=True)
        opt = torch.optim.LBFGS([delta], lr=1.0, max_iter=1000, history_size=100,
                                tolerance_grad=inner_tol, tolerance_change=1e-15,
                                line_search_fn="strong_wolfe")

        def closure(opt=opt, g_hat=g_hat, delta=delta):     # this round's optimiser and offset
            opt.zero_grad()
            f = (g_hat * delta).sum() + eq8_loss(delta, s, a, zero_r, s2, a2, gammas, p_pseudo, alpha, 0.0)
            f.backward()
            return f

        opt.step(closure)
        q = q + c * delta.detach()
    return best
