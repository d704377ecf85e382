"""PyTorch implementation of the CVP contract (``reference/contract.py``), in float64.

Each method first checks its arguments with the contract's validation layer
(``reference/validation.py``, shared by every built-in implementation), then converts the NumPy arguments to float64 / int64 tensors, calls the torch
function in :mod:`impls.torch_impl.core` that states the equation, and returns NumPy
arrays. Gradients (Alg. 1, Alg. 2) come from autograd; Eq. 8 is minimised with
``torch.optim.LBFGS``. The Alg. 1 training loop with a deep actor is in
:mod:`impls.torch_impl.alg1`.
"""

from __future__ import annotations

import numpy as np
import torch

from impls.torch_impl import core
from reference import validation


def _tabular_arrays(states, actions, rewards, next_states, terminals):
    """The dataset as int / float / bool NumPy arrays (already checked by reference.validation)."""
    s, a, s2 = (np.asarray(v, dtype=np.int64).reshape(-1) for v in (states, actions, next_states))
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    done = np.asarray(terminals, dtype=bool).reshape(-1)
    return s, a, r, s2, done


class TorchImplementation:
    """The contract in PyTorch (float64 tensors, CPU)."""

    name = "torch"

    # Eq. 1
    def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, gamma):
        validation.check_bellman_residuals(q, states, actions, rewards, next_states, terminals, policy,
                                           gamma=gamma)
        q_t = core.as_f64(q)
        s, a, r, s2, done = _tabular_arrays(states, actions, rewards, next_states, terminals)
        eps = core.bellman_residuals(q_t, s, a, r, s2, done, policy, gamma)
        return core.to_numpy(eps)

    # Eq. 6
    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        validation.check_tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy,
                                                n_states=n_states, n_actions=n_actions, gamma=gamma, mu_q=mu_q,
                                                sigma_q2=sigma_q2, sigma_r2=sigma_r2)
        s, a, r, s2, done = _tabular_arrays(states, actions, rewards, next_states, terminals)
        phi = core.design_matrix(s, a, s2, done, policy, n_states=int(n_states),
                                 n_actions=int(n_actions), gamma=gamma)
        lam = float(sigma_r2) / float(sigma_q2)                      # λ = σ_r²/σ_Q² (Eq. 5)
        q = core.tabular_posterior_mean(phi, core.as_f64(r), float(mu_q), lam)
        return core.to_numpy(q).reshape(int(n_states), int(n_actions))

    # Eq. 3
    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales,
                     kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_gp_posterior(x, x_next, rewards, terminals, x_query, kernel=kernel,
                                      lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                      mu_q=mu_q, sigma_r2=sigma_r2)
        gammas = core.transition_discounts(np.asarray(terminals, dtype=bool).reshape(-1), gamma)
        mean, cov = core.gp_posterior(
            core.as_f64(x), core.as_f64(x_next), core.as_f64(rewards).reshape(-1), gammas,
            core.as_f64(x_query), kernel=kernel, lengthscales=tuple(lengthscales),
            variance=float(kernel_variance), mu_q=float(mu_q), sigma_r2=float(sigma_r2))
        return core.to_numpy(mean), core.to_numpy(cov)

    # Alg. 1 with the probe actor π_θ(s) = tanh(s W + b)
    def alg1_objective(self, params, states, actions, rewards, next_states, terminals, *,
                       lengthscales, kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_alg1_objective(params, states, actions, rewards, next_states, terminals,
                                        lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                        mu_q=mu_q, sigma_r2=sigma_r2)
        W = core.as_f64(params["W"]).clone().requires_grad_(True)
        b = core.as_f64(params["b"]).clone().requires_grad_(True)
        S = core.atleast_2d(core.as_f64(states))
        A = core.atleast_2d(core.as_f64(actions))
        S2 = core.atleast_2d(core.as_f64(next_states))
        gammas = core.transition_discounts(np.asarray(terminals, dtype=bool).reshape(-1), gamma)
        J = core.alg1_objective(lambda s: core.tanh_actor(W, b, s), S, A,
                                core.as_f64(rewards).reshape(-1), S2, gammas,
                                lengthscales=tuple(lengthscales), variance=float(kernel_variance),
                                mu_q=float(mu_q), sigma_r2=float(sigma_r2))
        gW, gb = torch.autograd.grad(J, (W, b))                      # ∇_θ J by autograd
        return float(J.detach()), {"W": core.to_numpy(gW), "b": core.to_numpy(gb)}

    # Alg. 2 / Eq. 4
    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        q_t = core.as_f64(q).clone().requires_grad_(True)
        gammas = core.transition_discounts(np.asarray(terminals, dtype=bool).reshape(-1), gamma)
        loss = core.alg2_loss(q_t, states, actions, rewards, next_states, gammas, next_actions,
                              pseudo_states, pseudo_actions, n_samples=int(n_samples),
                              alpha=float(alpha), mu_q=float(mu_q))
        (grad,) = torch.autograd.grad(loss, q_t)                     # full ∂L/∂Q, next-state terms included
        result = float(loss.detach()), core.to_numpy(grad)
        validation.check_finite_result("alg2_critic_loss", result, q=q, rewards=rewards, mu_q=mu_q, alpha=alpha)
        return result

    # Eq. 8 (App. E, Claim 5)
    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        p = core.as_f64(p_pseudo)
        s, a, r, s2, done = _tabular_arrays(states, actions, rewards, next_states, terminals)
        pi = np.asarray(policy, dtype=np.int64)
        gammas = core.transition_discounts(done, gamma)
        q = core.minimise_eq8(core.as_i64(s), core.as_i64(a), core.as_f64(r), core.as_i64(s2),
                              core.as_i64(pi[s2]), gammas, p, float(alpha), float(mu_q))
        return core.to_numpy(q)


IMPLEMENTATION = TorchImplementation()

__all__ = ["IMPLEMENTATION", "TorchImplementation"]
