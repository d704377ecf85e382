"""Correct but fragile: Eq. 6 by the normal equations and a Cholesky factor.

    Q̂ = (ΦᵀΦ + λI)⁻¹ (Φᵀr + λμ1),   λ = σ_r²/σ_Q²,

solved exactly as printed: form ΦᵀΦ + λI, factor it (Cholesky, it is symmetric positive
definite for every λ > 0) and back-substitute. The formula is the paper's, and where the
problem is well conditioned the answer is right to ~1e-13. But forming ΦᵀΦ squares Φ's
condition number: the system's is ‖Φ‖²/λ once Φ has a (near) null direction (an unobserved
or unsupported state-action), so float64 rounding (~1e-16 · ‖Φ‖²/λ) exceeds the suite's 1e-8
tolerance for λ below ~1e-8, and at λ ≲ 1e-16 the factorisation itself fails. The paper's
σ_r → 0 limits (Lemmas 3 and 4) need λ far below that, which is why the contract asks for
every λ ∈ [1e-300, 1e3]. ``cvp-audit`` reports this variant as fragile, not wrong, and
``cvp-audit examples.variants.eq6_normal_equations:IMPL --min-lambda 1e-6`` (the range such a
variant is meant for) conforms. The reference's SVD form (``reference.tabular.ridge_solution``)
is what an implementation meant for every λ does instead.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from examples.variants._tabular import design
from reference.validation import validate_inputs


@validate_inputs  # malformed input gets the contract's clear ValueError (reference/validation.py)
class Eq6NormalEquations:
    name = "eq6-normal-equations"

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        Phi = design(states, actions, next_states, terminals, policy, gamma, (n_states, n_actions))
        lam = sigma_r2 / sigma_q2
        normal = Phi.T @ Phi + lam * np.eye(Phi.shape[1])
        rhs = Phi.T @ np.asarray(rewards, float) + lam * float(mu_q)
        q = scipy.linalg.cho_solve(scipy.linalg.cho_factor(normal), rhs)
        return q.reshape(n_states, n_actions)


IMPL = Eq6NormalEquations()
