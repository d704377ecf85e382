"""Eq. 1 (observation model) and Eq. 5 (MAP objective)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import stats

from reference import model
from reference.mdp import policy_evaluation
from spec_tests.checks import assert_close, check
from spec_tests.marks import clause
from spec_tests.strategies import problems_where_next_action_matters, tabular_problems
from spec_tests.tolerances import EXACT_ATOL, EXACT_RTOL


def independent_design_matrix(problem):
    """Φ written from Eq. 1 directly: row i = e_{x_i} - γ_i e_{x'_i}, γ_i = 0 into terminals."""
    d, n_a = problem.dataset, problem.dataset.n_actions
    Phi = np.zeros((len(d), d.n_state_actions))
    for i in range(len(d)):
        gamma_i = 0.0 if d.terminals[i] else problem.gamma
        Phi[i, d.states[i] * n_a + d.actions[i]] += 1.0
        s2 = d.next_states[i]
        Phi[i, s2 * n_a + problem.policy[s2]] -= gamma_i
    return Phi


@clause("eq:1", needs=("bellman_residuals",))
@given(problem=tabular_problems(), data=st.data())
def test_true_q_satisfies_eq1_without_noise(impl, problem, data):
    check_true_q_satisfies_eq1_without_noise(impl, problem, data.draw(st.floats(-5, 5), label="junk"))


@check
def check_true_q_satisfies_eq1_without_noise(impl, problem, junk):
    """Eq. 1 with ε = 0 holds for the ground-truth Q^π on every transition of a deterministic
    MDP -- whatever values the table holds at terminal states, since γ_i = 0 there means
    Eq. 1 never bootstraps through them."""
    q = policy_evaluation(problem.mdp, problem.policy)
    q[problem.mdp.is_terminal] = junk
    eps = impl.bellman_residuals(q, *problem.data_args(), problem.pi, gamma=problem.gamma)
    assert_close("Eq. 1 residuals ε of the true Q^π", eps, 0.0, atol=EXACT_ATOL, expected_from="Eq. 1 (no noise)")


@clause("eq:1", needs=("bellman_residuals",))
@given(problem=st.one_of(tabular_problems(min_transitions=0), problems_where_next_action_matters()),
       seed=st.integers(0, 2**16))
def test_residuals_are_r_minus_phi_q(impl, problem, seed):
    check_residuals_are_r_minus_phi_q(impl, problem, seed)


@check
def check_residuals_are_r_minus_phi_q(impl, problem, seed):
    """ε = r - Φ Q for an arbitrary table Q, with Φ built independently from Eq. 1."""
    q = np.random.default_rng(seed).normal(size=(problem.dataset.n_states, problem.dataset.n_actions))
    eps = impl.bellman_residuals(q, *problem.data_args(), problem.pi, gamma=problem.gamma)
    expected = problem.dataset.r - independent_design_matrix(problem) @ q.ravel()
    assert_close("Eq. 1 residuals ε = r - ΦQ", eps, expected, rtol=EXACT_RTOL, atol=EXACT_ATOL,
                 expected_from="Φ written from Eq. 1")


@clause("eq:1")
@given(problem=tabular_problems())
def test_phi_row_cases(problem):
    """App. B's case-by-case φ_i (+1, -γ, 1 - γ on a self-loop, 0) equals e_{x_i} - γ_i e_{x'_i}."""
    Phi = model.design_matrix(problem.dataset, problem.policy, problem.gamma)
    assert_allclose(Phi, independent_design_matrix(problem), atol=0)
    d, n_a = problem.dataset, problem.dataset.n_actions
    for i in range(len(d)):
        x = d.states[i] * n_a + d.actions[i]
        x_next = d.next_states[i] * n_a + problem.policy[d.next_states[i]]
        gamma_i = 0.0 if d.terminals[i] else problem.gamma
        if x == x_next:  # self-loop: the single entry is 1 - γ_i
            assert Phi[i, x] == 1.0 - gamma_i and np.count_nonzero(Phi[i]) <= 1
        else:
            assert Phi[i, x] == 1.0 and Phi[i, x_next] == -gamma_i


@clause("eq:5")
@given(problem=tabular_problems(min_transitions=0), sigma_q=st.sampled_from([0.5, 1.0, 3.0]),
       sigma_r=st.sampled_from([0.1, 0.5, 1.0]), seed=st.integers(0, 2**16))
def test_eq5_is_scaled_negative_log_posterior(problem, sigma_q, sigma_r, seed):
    """Eq. 5 = -2σ_r² log p(Q | D) + const: differences of Eq. 5 between two tables equal
    -2σ_r² times differences of log prior + log likelihood, evaluated with scipy.stats."""
    rng = np.random.default_rng(seed)
    mu_q = float(rng.normal())
    Phi = independent_design_matrix(problem)

    def log_posterior(q):
        prior = stats.norm.logpdf(q.ravel(), mu_q, sigma_q).sum()
        likelihood = stats.norm.logpdf(problem.dataset.r, Phi @ q.ravel(), sigma_r).sum()
        return prior + likelihood

    shape = (problem.dataset.n_states, problem.dataset.n_actions)
    q1, q2 = rng.normal(size=shape), rng.normal(size=shape)
    lam = sigma_r**2 / sigma_q**2
    lhs = (model.map_objective(q1, problem.dataset, problem.policy, problem.gamma, mu_q, lam)
           - model.map_objective(q2, problem.dataset, problem.policy, problem.gamma, mu_q, lam))
    rhs = -2 * sigma_r**2 * (log_posterior(q1) - log_posterior(q2))
    assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9)
