"""The paper's equations as pure JAX functions (float64; see the package docstring).

Every function here is pure and shape-polymorphic: no Python-side state, no NumPy, so it
can be jitted, differentiated and vmapped. The contract adapter (``__init__.py``) and the
Alg. 1 training loop (``alg1.py``) are thin shells around them.

Padding. The spec suite calls the contract thousands of times on many small shapes, and
XLA compiles once per shape (≈0.1–1 s each, eager or jitted alike). The adapter therefore
pads inputs up to a few bucket sizes and passes a ``valid`` mask (1 for a real row, 0 for
a padding row). The masks are written so that padding is *exact*, not approximate:

* a padded transition contributes a zero row to Φ and a zero reward (Eq. 6 unchanged);
* a padded GP observation gets a block of K_R + σ_r²I equal to the identity and no
  cross-covariance with anything, so the Cholesky factor of the real block, the weights
  and the posterior are those of the real data alone (Eq. 3 unchanged);
* padded state-actions of a Q table have no data and no prior mass; the optimiser never
  moves them (their gradient is zero) and they are sliced off.

``valid=None`` means "every row is real" (the Alg. 1 loop, which has fixed shapes).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from impls.jax_impl.deep import regularisers  # called through the module: one source of truth (a test swaps it)


def _all_valid(n: int, valid):
    return jnp.ones(n) if valid is None else valid


# --------------------------------------------------------------------------- Eq. 1

def transition_discounts(terminals, gamma):
    """γ_i of Eq. 1: γ into a non-terminal next state, 0 into a terminal one."""
    return jnp.where(terminals, 0.0, gamma)


def bellman_residuals(q_flat, x, x_next, rewards, gammas):
    """Eq. 1 solved for the noise: ε_i = r_i − (Q(x_i) − γ_i Q(x'_i)), x'_i = (s'_i, π(s'_i)).

    A self-loop x_i = x'_i is written as App. B's row entry (1 − γ_i) Q(x_i) so that the
    rounding is that of r − ΦQ exactly (the two forms differ in the last bit).
    """
    q_x, q_next = q_flat[x], q_flat[x_next]
    predicted = jnp.where(x == x_next, (1.0 - gammas) * q_x, q_x - gammas * q_next)
    return rewards - predicted


def design_matrix(x, x_next, gammas, n_state_actions: int, valid=None):
    """Φ of App. B (|D| × |S||A|): row i is e_{x_i} − γ_i e_{x'_i}, so Eq. 1 reads r = ΦQ + ε.

    Built by scatter-add, so a self-loop x_i = x'_i gets 1 − γ_i as in App. B. Padding rows
    (valid = 0) are zero rows.
    """
    n = x.shape[0]
    w = _all_valid(n, valid)
    rows = jnp.arange(n)
    phi = jnp.zeros((n, n_state_actions))
    return phi.at[rows, x].add(w).at[rows, x_next].add(-gammas * w)


# --------------------------------------------------------------------------- Eq. 6

def tabular_posterior_mean(phi, rewards, mu_q, lam):
    """Eq. 6: Q̂_λ(μ) = (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ), λ = σ_r²/σ_Q², in its spectral form.

    With Q = μ1 + δ and the SVD Φ = U diag(σ) Vᵀ, δ = V diag(σ/(σ² + λ)) Uᵀ(r − Φμ1): the same
    expression, accurate for every λ ≥ 0 (the normal equations lose all accuracy below
    λ ≈ 1e-12). Singular values at rounding level (≤ max(shape) ε σ_max: Φ's kernel, padding
    included) are dropped, so unobserved state-actions get μ_Q. Returns the flat vector over X.
    """
    mu = mu_q * jnp.ones(phi.shape[1])
    u, sigma, vt = jnp.linalg.svd(phi, full_matrices=False)
    keep = sigma > max(phi.shape) * jnp.finfo(phi.dtype).eps * jnp.max(sigma, initial=0.0)
    gain = jnp.where(keep, sigma / jnp.where(keep, sigma * sigma + lam, 1.0), 0.0)
    gain = jnp.where(jnp.isfinite(lam), gain, 0.0)          # λ = ∞: the prior alone
    return mu + vt.T @ (gain * (u.T @ (rewards - phi @ mu)))


# ------------------------------------------------------------- Sec. 5.1: kernels

def rbf_kernel(x1, x2, lengthscales, variance):
    """k(x, y) = σ_Q² exp(−½ Σ_d ((x_d − y_d)/ℓ_d)²): a product of per-dimension RBFs over
    the concatenated (s, a), so k_Q = k_s · k_a factorises (Sec. 5.1)."""
    # One N1 x N2 plane per input dimension (d is small and static), summed in the order
    # NumPy sums ((x - y)/ℓ)² over the last axis. XLA vectorises these planes; the
    # broadcast (N1, N2, d) form with a reduction over the tiny minor axis runs ~3x slower.
    sq = jnp.zeros((x1.shape[0], x2.shape[0]), x1.dtype)
    for d in range(x1.shape[1]):
        sq = sq + ((x1[:, d, None] - x2[None, :, d]) / lengthscales[d]) ** 2
    return variance * jnp.exp(-0.5 * sq)


def delta_kernel(x1, x2, variance):
    """k(x, y) = σ_Q² [x = y], exact equality of the whole vector: the tabular model of
    Sec. 4 (Eq. 6) as a GP."""
    equal = jnp.ones((x1.shape[0], x2.shape[0]), bool)
    for d in range(x1.shape[1]):                      # per-dimension planes, as in rbf_kernel
        equal = equal & (x1[:, d, None] == x2[None, :, d])
    return variance * equal.astype(x1.dtype)


def make_kernel(name: str, lengthscales, variance):
    """The kernel as a function k(X1, X2) -> Gram matrix. ``name`` is static ("rbf"/"delta")."""
    if name == "rbf":
        return partial(rbf_kernel, lengthscales=lengthscales, variance=variance)
    if name == "delta":
        return partial(delta_kernel, variance=variance)
    raise ValueError(f"unknown kernel {name!r}; use 'rbf' or 'delta'")


# -------------------------------------------------------------------------- Eq. 3

def reward_prior_mean(gammas, mu_q):
    """m_r: E(r_i) = (1 − γ_i) μ_Q (Sec. 5.1)."""
    return (1.0 - gammas) * mu_q


def reward_covariance(kernel, x, x_next, gammas):
    """K_R: cov(r_i, r_j) = k(x_i,x_j) − γ_j k(x_i,x'_j) − γ_i k(x'_i,x_j) + γ_iγ_j k(x'_i,x'_j)
    (Sec. 5.1; without the noise, which Eq. 3 adds as σ_r² I)."""
    k_x_next = kernel(x, x_next)  # k(x'_i, x_j) = k(x_j, x'_i) bit for bit: reuse the transpose
    return (kernel(x, x)
            - k_x_next * gammas[None, :]
            - gammas[:, None] * k_x_next.T
            + gammas[:, None] * gammas[None, :] * kernel(x_next, x_next))


def cross_covariance(kernel, x, x_next, gammas, x_query, valid=None):
    """K_QR (N × M): cov(Q(x_q), r_i) = k(x_q, x_i) − γ_i k(x_q, x'_i) (Sec. 5.1).

    Padding observations (valid = 0) have no covariance with anything.
    """
    k_qr = kernel(x, x_query) - gammas[:, None] * kernel(x_next, x_query)
    return k_qr if valid is None else jnp.where(valid[:, None] > 0, k_qr, 0.0)


def reward_system(kernel, x, x_next, rewards, gammas, mu_q, sigma_r2, valid=None):
    """Factor K_R + σ_r² I once (Cholesky) and solve for w = (K_R + σ_r² I)⁻¹(r − m_r).

    Returns (factor, w). A padding observation's row and column of K_R + σ_r² I are those
    of the identity and its residual is 0, so its weight is 0 and the real block is
    factorised exactly as without it.
    """
    n = x.shape[0]
    k_r = reward_covariance(kernel, x, x_next, gammas)
    residual = rewards - reward_prior_mean(gammas, mu_q)
    if valid is None:
        k_r = k_r + sigma_r2 * jnp.eye(n)
    else:
        real = (valid[:, None] > 0) & (valid[None, :] > 0)
        k_r = jnp.where(real, k_r, 0.0) + jnp.diag(jnp.where(valid > 0, sigma_r2, 1.0))
        residual = jnp.where(valid > 0, residual, 0.0)
    factor = cho_factor(k_r)
    return factor, cho_solve(factor, residual)


def posterior_mean(kernel, x, x_next, gammas, weights, x_query, mu_q, valid=None):
    """Eq. 3 (mean): μ_{Q|D} = μ_Q 1 + K_QRᵀ (K_R + σ_r² I)⁻¹ (r − m_r).

    The leading term is the prior mean of Q at the queries, μ_Q 1; the paper prints m_r
    (erratum ``eq3-prior-mean`` in reference/errata.py).
    """
    return mu_q + cross_covariance(kernel, x, x_next, gammas, x_query, valid).T @ weights


def gp_posterior(kernel, x, x_next, rewards, gammas, x_query, mu_q, sigma_r2, valid=None):
    """Eq. 3: posterior mean (M,) and covariance (M, M) of Q at ``x_query``.

        μ_{Q|D} = μ_Q 1 + K_QRᵀ (K_R + σ_r² I)⁻¹ (r − m_r)
        Σ_{Q|D} = K_Q − K_QRᵀ (K_R + σ_r² I)⁻¹ K_QR

    K_Q holds k(x_p, x_q) for every pair of queries (the paper lists only the diagonal).

    (K_R + σ_r² I)⁻¹ is applied through the eigendecomposition of the noise-free K_R, so σ_r²
    may be as small as floating point allows: eigen-directions with w ≤ n ε max(w) along which
    K_QRᵀ v is at rounding level are K_R's exact null space (duplicate transitions, the delta
    kernel's unsupported trees, padding), which K_QR annihilates, and are dropped. Returns
    (mean, cov, ill_posed, tol): ``ill_posed`` is True when a null-to-rounding direction the
    queries depend on meets σ_r² < 1e3 · tol, where no accurate answer exists (the adapter
    raises a ValueError naming sigma_r2; jitted code cannot raise).
    """
    n = x.shape[0]
    k_r = reward_covariance(kernel, x, x_next, gammas)
    residual = rewards - reward_prior_mean(gammas, mu_q)
    if valid is not None:
        real = (valid[:, None] > 0) & (valid[None, :] > 0)
        k_r = jnp.where(real, k_r, 0.0)                 # padding: zero rows, silent directions
        residual = jnp.where(valid > 0, residual, 0.0)
    k_qr = cross_covariance(kernel, x, x_next, gammas, x_query, valid)
    w, v = jnp.linalg.eigh(0.5 * (k_r + k_r.T))
    eps = jnp.finfo(w.dtype).eps
    tol = n * eps * jnp.maximum(jnp.max(w), 0.0)
    near_null = w <= tol
    proj = k_qr.T @ v                                   # K_QRᵀ V, (M, n)
    influence = jnp.max(jnp.abs(proj), axis=0)
    silent = near_null & (influence <= 1e3 * n * eps * jnp.maximum(1.0, jnp.max(jnp.abs(k_qr))))
    ill_posed = jnp.any(near_null & ~silent) & (sigma_r2 < 1e3 * tol)
    inv = jnp.where(silent, 0.0, 1.0 / (jnp.maximum(w, 0.0) + sigma_r2))
    mean = mu_q + proj @ (inv * (v.T @ residual))
    cov = kernel(x_query, x_query) - (proj * inv) @ proj.T
    return mean, cov, ill_posed, tol


def gp_posterior_mean_var(kernel, x, x_next, gammas, factor, weights, x_query, mu_q, valid=None):
    """Eq. 3 at many queries given the factor of K_R + σ_r² I: mean and marginal variance
    diag(Σ_{Q|D}) = k(x_q, x_q) − Σ_i (K_QR)_iq ((K_R + σ_r² I)⁻¹ K_QR)_iq, without the M × M
    covariance."""
    k_qr = cross_covariance(kernel, x, x_next, gammas, x_query, valid)
    mean = mu_q + k_qr.T @ weights
    prior_var = jax.vmap(lambda xq: kernel(xq[None, :], xq[None, :])[0, 0])(x_query)
    var = prior_var - jnp.sum(k_qr * cho_solve(factor, k_qr), axis=0)
    return mean, var


# -------------------------------------------------------------------------- Alg. 1

def tanh_actor(params, states):
    """The contract's probe actor π_θ(s) = tanh(s W + b), params = {"W": (d_s, d_a), "b": (d_a,)}."""
    return jnp.tanh(states @ params["W"] + params["b"])


def mlp_actor(params, states):
    """App. D's deep actor: ReLU hidden layers, tanh output (layout of impls/common/actors.py:
    a list of (W, b) with W of shape (fan_in, fan_out))."""
    h = states
    for w, b in params[:-1]:
        h = jax.nn.relu(h @ w + b)
    w, b = params[-1]
    return jnp.tanh(h @ w + b)


def alg1_objective(actor, params, states, actions, rewards, next_states, gammas, *,
                   lengthscales, kernel_variance, mu_q, sigma_r2, valid=None):
    """Alg. 1: J(θ) = (1/|D|) Σ_{s ∈ D} Q̂(s, π_θ(s)), Q̂ the Eq. 3 posterior mean (RBF kernel).

    App. D: the next-state actions π_θ(s'_i) are stop-gradients (as target networks are),
    so they enter K_R, K_QR and the weights but ∇_θ J flows only through the query actions
    π_θ(s) of the objective. ``jax.grad`` of this function is Alg. 1's ascent direction.
    """
    kernel = make_kernel("rbf", lengthscales, kernel_variance)
    a_next = jax.lax.stop_gradient(actor(params, next_states))          # App. D
    x = jnp.concatenate([states, actions], axis=1)
    x_next = jnp.concatenate([next_states, a_next], axis=1)
    _, weights = reward_system(kernel, x, x_next, rewards, gammas, mu_q, sigma_r2, valid)
    x_query = jnp.concatenate([states, actor(params, states)], axis=1)  # (s_j, π_θ(s_j))
    q_hat = posterior_mean(kernel, x, x_next, gammas, weights, x_query, mu_q, valid)
    if valid is None:
        return jnp.mean(q_hat)                                          # Eq. 2
    return jnp.sum(jnp.where(valid > 0, q_hat, 0.0)) / jnp.sum(valid)


# ------------------------------------------------------------------ Alg. 2, Eq. 8

def alg2_critic_loss(q_flat, x, x_next_sampled, rewards, gammas, x_pseudo, *, scale, mu_q,
                     valid=None, valid_pseudo=None):
    """Alg. 2 for a tabular critic: L = Σ_B (Q(s,a) − r − γ_i Q(s',a'))² + α/(|B| n) Σ_p (Q(s_p,a_p) − μ_Q)².

    ``scale`` = α/(|B| n); the prior sum runs over the given pseudo pairs (2|B|n of them,
    erratum ``alg2-normaliser``). ``jax.grad`` w.r.t. ``q_flat`` is the full derivative,
    next-state terms included.

    The loss itself is :func:`impls.jax_impl.deep.regularisers.cvp_critic_loss`, the function
    the jax CVP-SAC trains with (one source of truth, as in torch). Padding rows are made exact
    zeros of the loss: a padded transition gets Q = target = 0, a padded pseudo pair Q = μ_Q;
    the normaliser is passed as ``alpha = scale`` with |B| n = 1.
    """
    q_pred = q_flat[x]
    td_target = rewards + gammas * q_flat[x_next_sampled]
    q_pseudo = q_flat[x_pseudo]
    if valid is not None:
        q_pred = jnp.where(valid > 0, q_pred, 0.0)
        td_target = jnp.where(valid > 0, td_target, 0.0)
    if valid_pseudo is not None:
        q_pseudo = jnp.where(valid_pseudo > 0, q_pseudo, mu_q)
    bellman, prior = regularisers.cvp_critic_loss(q_pred, td_target, q_pseudo, alpha=scale, mu_q=mu_q,
                                                  n_samples=1, batch_size=1, bellman_reduction="sum")
    return bellman + prior


def eq8_loss(q_flat, x, x_next, rewards, gammas, p_pseudo, *, alpha, mu_q, valid=None):
    """Eq. 8 (App. E, Claim 5): Σ_D (Q(s,a) − r − γ_i Q(s',π(s')))² + α Σ_{s,a} p(s,a)(Q(s,a) − μ_Q)².

    With Eq. 1's γ_i (erratum ``eq4-terminal-discount``).
    """
    td = q_flat[x] - rewards - gammas * q_flat[x_next]
    if valid is not None:
        td = jnp.where(valid > 0, td, 0.0)
    return td @ td + alpha * (p_pseudo @ (q_flat - mu_q) ** 2)


def minimise_quadratic_newton(loss, q0, *, rtol=1e-14, max_iter=20):
    """Minimise a convex quadratic ``loss`` by pseudo-inverse Newton steps in a ``lax.while_loop``.

    The Hessian H comes from ``jax.hessian`` (constant for a quadratic) and is diagonalised
    once, H = V diag(w) Vᵀ (``eigh``). Each step is q ← q − V₊ diag(1/w₊) V₊ᵀ ∇L(q) over the
    eigenvalues w₊ above rounding (> n · ε · max w); the directions below it are the ones the
    loss does not see (state-actions with no data and no pseudo mass, combinations of them
    the data leave free, padding), and the step never has a component along them. So the
    answer is the minimiser nearest q0, exactly as far as rounding goes: what gradient descent
    started at q0 converges to, and what the contract asks of ``fit_tabular_q``. The first
    step lands on the minimiser up to rounding; later ones refine it. Stops when the step is
    below rtol · (1 + ‖q‖∞) or after ``max_iter`` steps.
    """
    grad = jax.grad(loss)
    hess = jax.hessian(loss)(q0)
    w, v = jnp.linalg.eigh(hess)
    keep = w > q0.shape[0] * jnp.finfo(w.dtype).eps * jnp.maximum(jnp.max(w), 0.0)
    inv_w = jnp.where(keep, 1.0 / jnp.where(keep, w, 1.0), 0.0)

    def keep_going(state):
        q, step_size, k = state
        return (k < max_iter) & (step_size > rtol * (1.0 + jnp.max(jnp.abs(q))))

    def newton_step(state):
        q, _, k = state
        step = v @ (inv_w * (v.T @ grad(q)))
        return q - step, jnp.max(jnp.abs(step)), k + 1

    q, _, _ = jax.lax.while_loop(keep_going, newton_step, (q0, jnp.inf, 0))
    return q
