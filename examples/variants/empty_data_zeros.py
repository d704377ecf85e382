"""Known-bad: Eq. 8 fitted right everywhere except on an empty dataset, where it returns zeros.

A plausible shortcut: "no data, nothing learned: return an all-zero table" (the usual
initialisation). Eq. 8 without data is α Σ p (Q - μ_Q)², minimised by Q ≡ μ_Q, and Claim 5's
posterior without data is the prior mean. Everything else is the reference's.
"""

from __future__ import annotations

import numpy as np

from reference.impl import IMPLEMENTATION as REFERENCE


class EmptyDataZeros:
    name = "empty-data-zeros"

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        q = REFERENCE.fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                    gamma=gamma, alpha=alpha, mu_q=mu_q)
        if np.size(states) == 0:
            return np.zeros(np.shape(p_pseudo))
        return q


IMPL = EmptyDataZeros()
