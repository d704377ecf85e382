"""Known-bad: the prior term applied only at the dataset's own (s, a) pairs.

Regularising only observed pairs leaves every unobserved action -- exactly where a
conservative prior matters -- without a prior: Alg. 2's pseudo-actions are ignored
(Eq. 4 / Alg. 2 fail) and Eq. 8's minimiser is no longer the posterior mean (Claim 5 fails).
"""

from __future__ import annotations

import numpy as np

from examples.variants._tabular import bellman_loss_and_grad, design


class PriorAtDatasetActions:
    name = "prior-at-dataset-actions"

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        q = np.asarray(q, dtype=float)
        l_b, grad = bellman_loss_and_grad(q, states, actions, rewards, next_states, terminals, next_actions, gamma)
        s, a = np.asarray(states, dtype=int), np.asarray(actions, dtype=int)
        dev = q[s, a] - mu_q                       # dataset actions instead of pseudo-actions
        scale = alpha / len(s)
        np.add.at(grad, (s, a), 2 * scale * dev)
        return l_b + scale * float(dev @ dev), grad

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        shape = np.shape(p_pseudo)
        Phi = design(states, actions, next_states, terminals, policy, gamma, shape)
        observed = np.zeros(int(np.prod(shape)), dtype=bool)
        observed[np.asarray(states, dtype=int) * shape[1] + np.asarray(actions, dtype=int)] = True
        weight = np.where(observed, np.ravel(p_pseudo), 0.0)
        weight = alpha * weight / weight.sum()
        A = np.vstack([Phi, np.diag(np.sqrt(weight))])
        b = np.concatenate([np.asarray(rewards, float), np.sqrt(weight) * mu_q])
        return np.linalg.lstsq(A, b, rcond=None)[0].reshape(shape)


IMPL = PriorAtDatasetActions()
