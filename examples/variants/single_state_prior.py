"""Known-bad: Eq. 6 right everywhere except on single-state MDPs, where it returns μ_Q.

A plausible shortcut: "with one state there is nothing to propagate, so return the prior".
But a single state's transitions are self-loops, each a row (1 - γ) e_{(0,a)} of Φ, and the
posterior moves to the data like anywhere else. Everything else is the reference's.
"""

from __future__ import annotations

import numpy as np

from reference.impl import IMPLEMENTATION as REFERENCE


class SingleStatePrior:
    name = "single-state-prior"

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        q = REFERENCE.tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy,
                                             n_states=n_states, n_actions=n_actions, gamma=gamma, mu_q=mu_q,
                                             sigma_q2=sigma_q2, sigma_r2=sigma_r2)
        if n_states == 1:
            return np.full((1, n_actions), float(mu_q))
        return q


IMPL = SingleStatePrior()
