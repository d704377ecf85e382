"""Conservative priors: Definition 1 and reward preprocessing (Section 4, Appendix C)."""

from __future__ import annotations

import numpy as np

from reference.mdp import TabularDataset, TabularMDP, all_deterministic_policies, policy_evaluation, reachable_states


def is_conservative(mdp: TabularMDP, policy, mu_q, starts) -> bool:
    """Definition 1: μ_Q(s, a) < Q^π(s, a) for all a ∈ A and all s ∈ supp(η^π).

    supp(η^π) is the set of non-terminal states π visits from the start states (the
    support of the initial distribution η_0). ``mu_q`` is a scalar or an |S| x |A| table.
    """
    Q = policy_evaluation(mdp, policy)
    mu = np.broadcast_to(np.asarray(mu_q, dtype=float), Q.shape)
    visited = sorted(reachable_states(mdp, policy, starts))
    return bool(np.all(mu[visited] < Q[visited]))


def is_globally_conservative(mdp: TabularMDP, mu_q, starts) -> bool:
    """Section 4: conservative with respect to every deterministic policy."""
    return all(is_conservative(mdp, pi, mu_q, starts)
               for pi in all_deterministic_policies(mdp.n_states, mdp.n_actions))


def reward_preprocessing(dataset: TabularDataset):
    """Appendix C (RP): r → r - r_min, r_min the smallest reward in D. Returns (dataset', r_min)."""
    r_min = float(min(dataset.rewards))
    shifted = TabularDataset(
        n_states=dataset.n_states, n_actions=dataset.n_actions,
        states=dataset.states, actions=dataset.actions,
        rewards=tuple(r - r_min for r in dataset.rewards),
        next_states=dataset.next_states, terminals=dataset.terminals,
    )
    return shifted, r_min


def shift_rewards(mdp: TabularMDP, r_min: float) -> TabularMDP:
    """The reward-shifted MDP of Appendix C (R' = R - r_min, dynamics unchanged)."""
    return TabularMDP(next_state=mdp.next_state,
                      reward=tuple(tuple(r - r_min for r in row) for row in mdp.reward),
                      terminal=mdp.terminal, gamma=mdp.gamma)


def unshifted_conservative_bound(r_min: float, gamma: float, episodic: bool = True) -> float:
    """A μ_Q bound that is conservative without shifting rewards (Appendix C's alternative).

    Appendix C proposes μ_Q < r_min / (1 - γ). That bounds Q^π only when episodes never end:
    with terminal states a return can stop after one step, so Q^π ≥ min(r_min, r_min/(1-γ))
    is the bound (erratum ``appC-unshifted-bound``). Returns the supremum of safe μ_Q.
    """
    infinite = r_min / (1.0 - gamma)
    return min(r_min, infinite) if episodic else infinite
