"""The observation model (Eq. 1) and the MAP objective it implies (Eq. 5).

Eq. 1:  r_i = Q(s_i, a_i) - γ_i Q(s'_i, π(s'_i)) + ε_i,   ε_i ~ N(0, σ_r²),
        γ_i = γ if s'_i is not terminal and 0 otherwise.

Appendix B writes the same relation as a row φ_i of a design matrix Φ, so that Eq. 1 reads
r = Φ Q + ε for the vector Q over all state-actions X = S × A.
"""

from __future__ import annotations

import numpy as np

from reference.mdp import TabularDataset, sa_index


def discounts(terminals, gamma: float) -> np.ndarray:
    """γ_i of Eq. 1: γ for a transition into a non-terminal state, 0 into a terminal one.

    The one place the reference turns terminal flags into discounts (Eq. 1, 3, 4, 8, Alg. 1, 2).
    """
    return np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)


def transition_discounts(dataset: TabularDataset, gamma: float) -> np.ndarray:
    """γ_i of Eq. 1 for every transition of a tabular dataset."""
    return discounts(dataset.done, gamma)


def phi_row(dataset: TabularDataset, i: int, policy, gamma: float) -> np.ndarray:
    """Row φ_i of Appendix B, over all |S||A| state-actions, written case by case.

        (φ_i)_(s,a) = +1      if (s,a) = (s_i,a_i) ≠ (s'_i, π(s'_i))
                      -γ_i    if (s,a) = (s'_i, π(s'_i)) ≠ (s_i, a_i)
                      1 - γ_i if (s,a) = (s_i,a_i) = (s'_i, π(s'_i))   (a self-loop)
                      0       otherwise.

    Appendix B writes γ for γ_i because it models terminal states as absorbing self-loops;
    with Eq. 1's γ_i = 0 at terminals the row reduces to the indicator of (s_i, a_i).
    """
    n_a = dataset.n_actions
    gamma_i = transition_discounts(dataset, gamma)[i]
    x = int(sa_index(dataset.states[i], dataset.actions[i], n_a))
    s2 = dataset.next_states[i]
    x_next = int(sa_index(s2, policy[s2], n_a))
    row = np.zeros(dataset.n_state_actions)
    if x != x_next:
        row[x] = 1.0
        row[x_next] = -gamma_i
    else:
        row[x] = 1.0 - gamma_i
    return row


def design_matrix(dataset: TabularDataset, policy, gamma: float) -> np.ndarray:
    """Φ (|D| x |S||A|): the rows φ_i stacked, so that Eq. 1 reads r = Φ Q + ε."""
    rows = [phi_row(dataset, i, policy, gamma) for i in range(len(dataset))]
    return np.array(rows).reshape(len(dataset), dataset.n_state_actions)


def bellman_residuals(q: np.ndarray, dataset: TabularDataset, policy, gamma: float) -> np.ndarray:
    """ε_i = r_i - (Q(s_i, a_i) - γ_i Q(s'_i, π(s'_i)))   (Eq. 1 solved for the noise).

    ``q`` is an |S| x |A| table (or its flattening).
    """
    return dataset.r - design_matrix(dataset, policy, gamma) @ np.ravel(q)


def map_objective(q: np.ndarray, dataset: TabularDataset, policy, gamma: float,
                  mu_q: float, lam: float) -> float:
    """Eq. 5: Σ_D (Q(s_i,a_i) - r_i - γ_i Q(s'_i,π(s'_i)))² + Σ_{s,a} λ (Q(s,a) - μ_Q)²,

    with λ = σ_r² / σ_Q². The prior sum runs over *all* state-actions, observed or not.
    """
    eps = bellman_residuals(q, dataset, policy, gamma)
    return float(eps @ eps + lam * np.sum((np.ravel(q) - mu_q) ** 2))
