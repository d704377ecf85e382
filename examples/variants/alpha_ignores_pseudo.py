"""Known-bad: α applied uniformly over state-actions, ignoring the p_pseudo weighting.

Eq. 9 ties the prior variance to α p_pseudo(s, a); a loss α mean_{s,a}(Q - μ_Q)² is the
uniform-p_pseudo special case only. With any other p_pseudo the minimiser is the posterior
under the wrong prior (Claim 5 fails), although the uniform case (Eq. 9's λ = α/|X|) passes.
"""

from __future__ import annotations

import numpy as np

from examples.variants._tabular import design


class AlphaIgnoresPseudo:
    name = "alpha-ignores-pseudo"

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        Phi = design(states, actions, next_states, terminals, policy, gamma, (n_states, n_actions))
        lam = sigma_r2 / sigma_q2
        A = Phi.T @ Phi + lam * np.eye(Phi.shape[1])
        return np.linalg.solve(A, Phi.T @ np.asarray(rewards, float) + lam * mu_q).reshape(n_states, n_actions)

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        shape = np.shape(p_pseudo)
        Phi = design(states, actions, next_states, terminals, policy, gamma, shape)
        weight = alpha / Phi.shape[1]               # uniform: p_pseudo ignored
        A = Phi.T @ Phi + weight * np.eye(Phi.shape[1])
        return np.linalg.solve(A, Phi.T @ np.asarray(rewards, float) + weight * mu_q).reshape(shape)


IMPL = AlphaIgnoresPseudo()
