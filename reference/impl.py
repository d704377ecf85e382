"""The reference as an implementation of the contract (``reference/contract.py``).

Each method first checks its arguments with the contract's validation layer
(``reference/validation.py``, NumPy only, shared by every built-in implementation), then
converts arrays to the reference's types and calls the function that states the
equation; the suite checks every other implementation against these.
"""

from __future__ import annotations

import numpy as np

from reference import gp, losses, model, tabular, validation
from reference.mdp import TabularDataset


def _dataset(states, actions, rewards, next_states, terminals, n_states: int, n_actions: int) -> TabularDataset:
    return TabularDataset(
        n_states=int(n_states), n_actions=int(n_actions),
        states=tuple(int(v) for v in states), actions=tuple(int(v) for v in actions),
        rewards=tuple(float(v) for v in rewards), next_states=tuple(int(v) for v in next_states),
        terminals=tuple(bool(v) for v in terminals),
    )


class ReferenceImplementation:
    name = "reference"

    def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, gamma):
        validation.check_bellman_residuals(q, states, actions, rewards, next_states, terminals, policy, gamma=gamma)
        q = np.asarray(q, dtype=float)
        data = _dataset(states, actions, rewards, next_states, terminals, *q.shape)
        return model.bellman_residuals(q, data, np.asarray(policy), gamma)

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        validation.check_tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy,
                                                n_states=n_states, n_actions=n_actions, gamma=gamma, mu_q=mu_q,
                                                sigma_q2=sigma_q2, sigma_r2=sigma_r2)
        data = _dataset(states, actions, rewards, next_states, terminals, n_states, n_actions)
        return tabular.posterior_mean(data, np.asarray(policy), gamma, mu_q, sigma_r2 / sigma_q2)

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales,
                     kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_gp_posterior(x, x_next, rewards, terminals, x_query, kernel=kernel, lengthscales=lengthscales,
                                      kernel_variance=kernel_variance, gamma=gamma, mu_q=mu_q, sigma_r2=sigma_r2)
        k = gp.Kernel(kernel, tuple(lengthscales), kernel_variance)
        gammas = model.discounts(terminals, gamma)
        return gp.posterior(k, np.asarray(x, float), np.asarray(x_next, float), np.asarray(rewards, float),
                            gammas, np.asarray(x_query, float), mu_q, sigma_r2)

    def alg1_objective(self, params, states, actions, rewards, next_states, terminals, *,
                       lengthscales, kernel_variance, gamma, mu_q, sigma_r2):
        validation.check_alg1_objective(params, states, actions, rewards, next_states, terminals,
                                        lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                        mu_q=mu_q, sigma_r2=sigma_r2)
        k = gp.Kernel("rbf", tuple(lengthscales), kernel_variance)
        return gp.alg1_objective(params, states, actions, rewards, next_states, terminals,
                                 kernel=k, gamma=gamma, mu_q=mu_q, sigma_r2=sigma_r2)

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        with np.errstate(over="ignore", invalid="ignore"):
            result = losses.alg2_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                      pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                      alpha=alpha, mu_q=mu_q)
        validation.check_finite_result("alg2_critic_loss", result, q=q, rewards=rewards, mu_q=mu_q, alpha=alpha)
        return result

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        # Eq. 8 solved exactly (a QR least-squares solve), and where its minimiser is not
        # unique the one nearest μ_Q: the contract's choice (erratum eq8-nearest-minimiser).
        p_pseudo = np.asarray(p_pseudo, dtype=float)
        data = _dataset(states, actions, rewards, next_states, terminals, *p_pseudo.shape)
        return losses.eq8_minimiser(data, np.asarray(policy), gamma, p_pseudo, alpha, mu_q)


IMPLEMENTATION = ReferenceImplementation()
