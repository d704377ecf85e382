"""The contract adapter: NumPy in, NumPy out, the equations of ``core`` in between.

Each method checks its arguments with the contract's validation layer
(``reference/validation.py``), converts indices to flat state-action indices x = s·|A| + a,
pads every array up to a bucket size (see ``core``'s docstring: padding is exact), calls
one jitted function and slices the answer back.

Why buckets: XLA compiles per input shape, ≈0.1 s per jitted function (and more for
op-by-op eager code, which compiles every primitive per shape). The spec suite draws a
new small shape almost every call, so without buckets each call would pay a compile;
with them a handful of compiles serve thousands of calls of ≈0.1–1 ms each.
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from impls.jax_impl import core
from reference import validation

# ------------------------------------------------------------------------- padding

def _bucket(n: int, minimum: int = 8) -> int:
    """The padded size for n: a power of two up to 4096 (≤ 2× the work of n), then the
    next multiple of 1024 (≤ 1.25×)."""
    if n <= minimum:
        return minimum
    if n <= 4096:
        return 1 << (n - 1).bit_length()
    return -(-n // 1024) * 1024


def _pad(a: np.ndarray, shape: tuple[int, ...], value=0) -> np.ndarray:
    """``a`` padded at the end of every axis up to ``shape`` with ``value``."""
    a = np.asarray(a)
    return np.pad(a, [(0, t - s) for s, t in zip(a.shape, shape)], constant_values=value)


def _mask(n: int, n_padded: int) -> np.ndarray:
    return (np.arange(n_padded) < n).astype(np.float64)


def _ints(v) -> np.ndarray:
    return np.asarray(v, dtype=np.int64).reshape(-1)


def _floats(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float64)


def _gammas(terminals, gamma: float) -> np.ndarray:
    """γ_i of Eq. 1 (computed in NumPy here only to pad it; core.transition_discounts is the
    same where)."""
    return np.where(np.asarray(terminals, dtype=bool).reshape(-1), 0.0, float(gamma))


# ------------------------------------------------------------------ jitted cores

@jax.jit
def _bellman_residuals(q_flat, x, x_next, rewards, gammas):
    return core.bellman_residuals(q_flat, x, x_next, rewards, gammas)


@partial(jax.jit, static_argnames="n_state_actions")
def _tabular_posterior_mean(x, x_next, rewards, gammas, valid, mu_q, lam, n_state_actions):
    phi = core.design_matrix(x, x_next, gammas, n_state_actions, valid)
    return core.tabular_posterior_mean(phi, rewards, mu_q, lam)


@partial(jax.jit, static_argnames="kernel")
def _gp_posterior(x, x_next, rewards, gammas, x_query, valid, lengthscales, variance, mu_q,
                  sigma_r2, kernel):
    k = core.make_kernel(kernel, lengthscales, variance)
    return core.gp_posterior(k, x, x_next, rewards, gammas, x_query, mu_q, sigma_r2, valid)


@jax.jit
def _alg1_value_and_grad(params, states, actions, rewards, next_states, gammas, valid,
                         lengthscales, variance, mu_q, sigma_r2):
    def objective(p):
        return core.alg1_objective(core.tanh_actor, p, states, actions, rewards, next_states, gammas,
                                   lengthscales=lengthscales, kernel_variance=variance, mu_q=mu_q,
                                   sigma_r2=sigma_r2, valid=valid)
    return jax.value_and_grad(objective)(params)


@jax.jit
def _alg2_value_and_grad(q_flat, x, x_next, rewards, gammas, x_pseudo, valid, valid_pseudo,
                         scale, mu_q):
    def loss(q):
        return core.alg2_critic_loss(q, x, x_next, rewards, gammas, x_pseudo, scale=scale, mu_q=mu_q,
                                     valid=valid, valid_pseudo=valid_pseudo)
    return jax.value_and_grad(loss)(q_flat)


@jax.jit
def _fit_eq8(q0, x, x_next, rewards, gammas, p_pseudo, valid, alpha, mu_q):
    def loss(q):
        return core.eq8_loss(q, x, x_next, rewards, gammas, p_pseudo, alpha=alpha, mu_q=mu_q,
                             valid=valid)
    return core.minimise_quadratic_newton(loss, q0)


# --------------------------------------------------------------- the adapter

class _TabularData:
    """Flat, padded tabular dataset: x_i = s_i|A| + a_i, x'_i = s'_i|A| + π(s'_i), γ_i."""

    def __init__(self, states, actions, rewards, next_states, terminals, policy, n_actions: int,
                 gamma: float):
        s, a, s2 = _ints(states), _ints(actions), _ints(next_states)
        pi = _ints(policy)
        self.n = n = s.size
        n_p = _bucket(n)
        self.valid = _mask(n, n_p)
        self.x = _pad(s * n_actions + a, (n_p,))
        self.x_next = _pad(s2 * n_actions + pi[s2], (n_p,))
        self.rewards = _pad(_floats(rewards).reshape(-1), (n_p,))
        self.gammas = _pad(_gammas(terminals, gamma), (n_p,))


class JaxImplementation:
    """The six contract methods on top of ``impls.jax_impl.core`` (float64 throughout)."""

    name = "jax"

    def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, gamma):
        validation.check_bellman_residuals(q, states, actions, rewards, next_states, terminals, policy,
                                           gamma=gamma)
        q = _floats(q)
        n_sa = q.size
        d = _TabularData(states, actions, rewards, next_states, terminals, policy, q.shape[1], gamma)
        q_flat = _pad(q.reshape(-1), (_bucket(n_sa),))
        eps = _bellman_residuals(q_flat, d.x, d.x_next, d.rewards, d.gammas)
        return np.asarray(eps)[:d.n]

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        validation.check_tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy,
                                                n_states=n_states, n_actions=n_actions, gamma=gamma, mu_q=mu_q,
                                                sigma_q2=sigma_q2, sigma_r2=sigma_r2)
        n_sa = int(n_states) * int(n_actions)
        d = _TabularData(states, actions, rewards, next_states, terminals, policy, int(n_actions), gamma)
        q = _tabular_posterior_mean(d.x, d.x_next, d.rewards, d.gammas, d.valid, float(mu_q),
                                    float(sigma_r2) / float(sigma_q2), n_state_actions=_bucket(n_sa))
        return np.asarray(q)[:n_sa].reshape(int(n_states), int(n_actions))

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales,
                     kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_gp_posterior(x, x_next, rewards, terminals, x_query, kernel=kernel,
                                      lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                      mu_q=mu_q, sigma_r2=sigma_r2)
        x = np.atleast_2d(_floats(x))
        x_next = np.atleast_2d(_floats(x_next))
        x_query = np.atleast_2d(_floats(x_query))
        rewards = _floats(rewards).reshape(-1)
        lengthscales = tuple(float(v) for v in lengthscales)
        (n, dim), m = x.shape, x_query.shape[0]
        n_p, m_p, dim_p = _bucket(n), _bucket(m), _bucket(dim, minimum=4)
        # padded input dimensions are 0 in every vector (and have lengthscale 1): they add
        # nothing to a squared distance and never break an equality
        ell = _pad(np.asarray(lengthscales if kernel == "rbf" else (1.0,) * dim), (dim_p,), 1.0)
        mean, cov, ill_posed, tol = _gp_posterior(_pad(x, (n_p, dim_p)), _pad(x_next, (n_p, dim_p)), _pad(rewards, (n_p,)),
                                  _pad(_gammas(terminals, gamma), (n_p,)), _pad(x_query, (m_p, dim_p)),
                                  _mask(n, n_p), ell, float(kernel_variance), float(mu_q), float(sigma_r2),
                                  kernel=kernel)
        if bool(ill_posed):
            raise validation.sigma_r2_too_small(float(sigma_r2), float(tol))
        return np.asarray(mean)[:m], np.asarray(cov)[:m, :m]

    def alg1_objective(self, params, states, actions, rewards, next_states, terminals, *,
                       lengthscales, kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_alg1_objective(params, states, actions, rewards, next_states, terminals,
                                        lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                        mu_q=mu_q, sigma_r2=sigma_r2)
        W, b = _floats(params["W"]), _floats(params["b"]).reshape(-1)
        d_s, d_a = W.shape
        S = _floats(states).reshape(-1, d_s)
        n = S.shape[0]
        A = _floats(actions).reshape(n, d_a)
        S2 = _floats(next_states).reshape(n, d_s)
        lengthscales = tuple(float(v) for v in lengthscales)
        n_p, ds_p, da_p = _bucket(n), _bucket(d_s, minimum=2), _bucket(d_a, minimum=2)
        # padded state dims are 0 with zero weights, padded action dims are tanh(0) = 0 in every
        # action: both add nothing to the kernel, and get zero gradient (sliced off below)
        ell = np.concatenate([_pad(np.asarray(lengthscales[:d_s]), (ds_p,), 1.0),
                              _pad(np.asarray(lengthscales[d_s:]), (da_p,), 1.0)])
        p = {"W": _pad(W, (ds_p, da_p)), "b": _pad(b, (da_p,))}
        J, grad = _alg1_value_and_grad(p, _pad(S, (n_p, ds_p)), _pad(A, (n_p, da_p)),
                                       _pad(_floats(rewards).reshape(-1), (n_p,)), _pad(S2, (n_p, ds_p)),
                                       _pad(_gammas(terminals, gamma), (n_p,)), _mask(n, n_p), ell,
                                       float(kernel_variance), float(mu_q), float(sigma_r2))
        return float(J), {"W": np.asarray(grad["W"])[:d_s, :d_a], "b": np.asarray(grad["b"])[:d_a]}

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        q = _floats(q)
        n_a = q.shape[1]
        s, a, s2, a2 = _ints(states), _ints(actions), _ints(next_states), _ints(next_actions)
        sp, ap = _ints(pseudo_states), _ints(pseudo_actions)
        scale = alpha / (len(s) * n_samples)            # α/(|B| n), as the reference computes it
        n, n_pseudo = s.size, sp.size
        n_p, pseudo_p = _bucket(n), _bucket(n_pseudo)
        loss, grad = _alg2_value_and_grad(
            _pad(q.reshape(-1), (_bucket(q.size),)), _pad(s * n_a + a, (n_p,)), _pad(s2 * n_a + a2, (n_p,)),
            _pad(_floats(rewards).reshape(-1), (n_p,)), _pad(_gammas(terminals, gamma), (n_p,)),
            _pad(sp * n_a + ap, (pseudo_p,)), _mask(n, n_p), _mask(n_pseudo, pseudo_p),
            float(scale), float(mu_q))
        result = float(loss), np.asarray(grad)[:q.size].reshape(q.shape)
        validation.check_finite_result("alg2_critic_loss", result, q=q, rewards=rewards, mu_q=mu_q, alpha=alpha)
        return result

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        # Our own optimiser: pseudo-inverse Newton in a lax.while_loop, Hessian by jax.hessian of Eq. 8,
        # started at μ_Q, so it returns the minimiser nearest μ_Q (core.minimise_quadratic_newton).
        p_pseudo = _floats(p_pseudo)
        n_sa = p_pseudo.size
        d = _TabularData(states, actions, rewards, next_states, terminals, policy, p_pseudo.shape[1], gamma)
        n_sa_p = _bucket(n_sa)
        q = _fit_eq8(np.full(n_sa_p, float(mu_q)), d.x, d.x_next, d.rewards, d.gammas,
                     _pad(p_pseudo.reshape(-1), (n_sa_p,)), d.valid, float(alpha), float(mu_q))
        return np.asarray(q)[:n_sa].reshape(p_pseudo.shape)
