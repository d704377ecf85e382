"""Known-bad: Eq. 8 minimised by the minimum-norm least-squares solution, nearest 0 instead of μ_Q.

The stacked system [Φ; √(α p)] Q = [r; √(α p) μ_Q] solved with ``np.linalg.lstsq`` is Eq. 8's
minimiser wherever that is unique (α p > 0 everywhere), so the usual Claim 5 test passes. Where
α = 0 or p_pseudo has zeros, lstsq returns the minimiser with the smallest ‖Q‖, which moves the
free directions toward 0: a state-action that neither the data nor the prior term touch ends up
at 0 instead of at the prior mean μ_Q, against Claim 5 read as the limit of proper priors
(erratum eq8-nearest-minimiser).
"""

from __future__ import annotations

import numpy as np

from examples.variants._tabular import design
from reference.validation import validate_inputs


@validate_inputs  # malformed input gets the contract's clear ValueError (reference/validation.py)
class Eq8NearestZero:
    name = "eq8-nearest-zero"

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        shape = np.shape(p_pseudo)
        Phi = design(states, actions, next_states, terminals, policy, gamma, shape)
        weight = np.sqrt(alpha * np.ravel(p_pseudo))
        M = np.vstack([Phi, np.diag(weight)])
        b = np.concatenate([np.asarray(rewards, float), weight * mu_q])
        return np.linalg.lstsq(M, b, rcond=None)[0].reshape(shape)


IMPL = Eq8NearestZero()
