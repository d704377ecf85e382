"""Known-bad: a CQL(H)-style penalty α E_s[log Σ_a exp Q(s,a) - Q(s, a_D)] in place of the
CVP prior term α E_{p_pseudo}(Q - μ_Q)².

CQL's penalty pushes values down relative to the dataset action instead of towards a prior
mean: the critic no longer regresses to a posterior mean (Claim 5 / Eq. 8 fail) and the
loss is not Alg. 2's (Eq. 4 / Alg. 2 fail).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize
from scipy.special import logsumexp, softmax

from examples.variants._tabular import bellman_loss_and_grad


def _penalty(q, states, actions, alpha):
    s, a = np.asarray(states, dtype=int), np.asarray(actions, dtype=int)
    value = alpha * np.mean(logsumexp(q[s], axis=1) - q[s, a])
    grad = np.zeros_like(q)
    np.add.at(grad, s, alpha * softmax(q[s], axis=1) / len(s))
    np.add.at(grad, (s, a), -alpha / len(s))
    return value, grad


class CQLPenaltyVariant:
    name = "cql-penalty"

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        q = np.asarray(q, dtype=float)
        l_b, g_b = bellman_loss_and_grad(q, states, actions, rewards, next_states, terminals, next_actions, gamma)
        l_p, g_p = _penalty(q, states, actions, alpha)
        return l_b + l_p, g_b + g_p

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        shape = np.shape(p_pseudo)
        next_actions = np.asarray(policy, dtype=int)[np.asarray(next_states, dtype=int)]

        def objective(flat):
            q = flat.reshape(shape)
            l_b, g_b = bellman_loss_and_grad(q, states, actions, rewards, next_states, terminals, next_actions, gamma)
            l_p, g_p = _penalty(q, states, actions, alpha)
            return l_b + l_p, (g_b + g_p).ravel()

        start = np.full(int(np.prod(shape)), float(mu_q))
        result = scipy.optimize.minimize(objective, start, jac=True, method="L-BFGS-B", options={"maxiter": 2000})
        return result.x.reshape(shape)


IMPL = CQLPenaltyVariant()
