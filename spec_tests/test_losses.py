"""Eq. 4 / Alg. 2 (the deep CVP loss), Eq. 8 and Claim 5, Eq. 9."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from reference import losses
from reference.mdp import TabularDataset, TabularMDP
from spec_tests import exact
from spec_tests.checks import assert_close, check
from spec_tests.marks import clause
from spec_tests.strategies import TabularProblem, pseudo_tables, tabular_problems
from spec_tests.test_tabular import posterior
from spec_tests.tolerances import EQ8_FIT_ATOL, EXACT_ATOL, EXACT_RTOL, FD_ATOL, FD_STEP, OPTIMISER_ATOL

MU = st.floats(-5, 5).map(lambda v: round(v, 2))
ALPHAS = st.sampled_from([0.1, 1.0, 10.0])
#: α = 0 leaves Eq. 8 with the data term alone: free directions wherever the data do not pin Q
ALPHAS_WITH_ZERO = st.sampled_from([0.0, 0.1, 1.0, 10.0])


@st.composite
def quarter_policy_probs(draw, n_states: int, n_actions: int, n: int = 4):
    """A stochastic policy whose probabilities are multiples of 1/n, so n pseudo-actions per
    state can reproduce π(·|s) exactly (a stratified sample)."""
    rows = []
    for _ in range(n_states):
        cuts = sorted(draw(st.lists(st.integers(0, n), min_size=n_actions - 1, max_size=n_actions - 1)))
        counts = np.diff([0, *cuts, n])
        rows.append(counts)
    return np.asarray(rows, dtype=int)


def _alg2(impl, problem, q, pseudo_states, pseudo_actions, n, alpha, mu_q):
    d = problem.dataset
    return impl.alg2_critic_loss(q, *problem.data_args(), problem.pi[d.s_next], pseudo_states, pseudo_actions,
                                 n_samples=n, gamma=problem.gamma, alpha=alpha, mu_q=mu_q)


@clause("eq:4", needs=("alg2_critic_loss",))
@given(problem=tabular_problems(), data=st.data(), alpha=ALPHAS, mu_q=MU, seed=st.integers(0, 2**16))
def test_alg2_estimates_eq4(impl, problem, data, alpha, mu_q, seed):
    d = problem.dataset
    counts = data.draw(quarter_policy_probs(d.n_states, d.n_actions, 4), label="counts")
    check_alg2_estimates_eq4(impl, problem, counts, alpha, mu_q, seed)


@check
def check_alg2_estimates_eq4(impl, problem, counts, alpha, mu_q, seed):
    """Alg. 2's prior term is Eq. 4's α E_{p_pseudo}(Q - μ_Q)² with p_pseudo(s, a) = ρ_B(s) π(a|s),
    ρ_B the empirical distribution of the 2|B| batch states and next states -- with twice the
    α (erratum alg2-normaliser). Checked with pseudo-actions that reproduce π exactly:
    ``counts[s, a]`` of the n = 4 pseudo-actions at state s are a."""
    d = problem.dataset
    n = 4
    q = np.random.default_rng(seed).normal(size=(d.n_states, d.n_actions))
    s_b = losses.alg2_pseudo_states(d.s, d.s_next)
    pseudo_states = np.repeat(s_b, n)
    pseudo_actions = np.concatenate([np.repeat(np.arange(d.n_actions), counts[s]) for s in s_b])
    loss, _ = _alg2(impl, problem, q, pseudo_states, pseudo_actions, n, alpha, mu_q)

    gammas = np.where(d.done, 0.0, problem.gamma)
    support_s = np.repeat(s_b, d.n_actions)
    support_a = np.tile(np.arange(d.n_actions), len(s_b))
    weights = counts[support_s, support_a] / n / len(s_b)
    expected = losses.eq4_loss(q[d.s, d.a], q[d.s_next, problem.pi[d.s_next]], d.r, gammas,
                               q[support_s, support_a], weights, 2 * alpha, mu_q)
    assert_close("Alg. 2 loss L", loss, expected, rtol=EXACT_RTOL, atol=EXACT_ATOL,
                 expected_from="Eq. 4 with α doubled (erratum alg2-normaliser)")


@clause("alg:2", needs=("alg2_critic_loss",))
@given(problem=tabular_problems(), alpha=ALPHAS, mu_q=MU, n=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_alg2_loss_and_gradient(impl, problem, alpha, mu_q, n, seed):
    check_alg2_loss_and_gradient(impl, problem, alpha, mu_q, n, seed)


@check
def check_alg2_loss_and_gradient(impl, problem, alpha, mu_q, n, seed):
    """Alg. 2's L = L_B + α/(|B|n) Σ (Q(s_p, a_p) - μ_Q)² for given pseudo-data, written out
    here term by term, and its gradient against central finite differences of the
    implementation's own loss."""
    d = problem.dataset
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(d.n_states, d.n_actions))
    pseudo_states = np.repeat(losses.alg2_pseudo_states(d.s, d.s_next), n)
    pseudo_actions = rng.integers(0, d.n_actions, len(pseudo_states))
    loss, grad = _alg2(impl, problem, q, pseudo_states, pseudo_actions, n, alpha, mu_q)

    expected = 0.0
    for s, a, r, s2, done in zip(d.states, d.actions, d.rewards, d.next_states, d.terminals):
        target = r + (0.0 if done else problem.gamma) * q[s2, problem.policy[s2]]
        expected += (q[s, a] - target) ** 2
    expected += alpha / (len(d) * n) * sum((q[s, a] - mu_q) ** 2 for s, a in zip(pseudo_states, pseudo_actions))
    assert_close("Alg. 2 loss L", loss, expected, rtol=EXACT_RTOL, atol=EXACT_ATOL,
                 expected_from="L_B + α/(|B|n) Σ (Q(s_p, a_p) - μ_Q)² written out term by term")

    fd = np.zeros_like(q)
    for idx in np.ndindex(q.shape):
        e = np.zeros_like(q)
        e[idx] = FD_STEP
        fd[idx] = (_alg2(impl, problem, q + e, pseudo_states, pseudo_actions, n, alpha, mu_q)[0]
                   - _alg2(impl, problem, q - e, pseudo_states, pseudo_actions, n, alpha, mu_q)[0]) / (2 * FD_STEP)
    assert_close("Alg. 2 gradient ∂L/∂Q", np.asarray(grad).reshape(q.shape), fd, rtol=1e-5,
                 atol=FD_ATOL * (1 + np.abs(fd).max()), expected_from="central finite differences of the loss")


def _fit(impl, problem, p_pseudo, alpha, mu_q):
    return impl.fit_tabular_q(*problem.data_args(), problem.pi, p_pseudo, gamma=problem.gamma, alpha=alpha, mu_q=mu_q)


@clause("eq:8", needs=("fit_tabular_q",))
@given(problem=tabular_problems(min_transitions=0), data=st.data(), alpha=ALPHAS_WITH_ZERO, mu_q=MU)
def test_fit_reaches_eq8_minimiser(impl, problem, data, alpha, mu_q):
    d = problem.dataset
    p = data.draw(pseudo_tables(d.n_states, d.n_actions), label="p_pseudo")
    check_fit_reaches_eq8_minimiser(impl, problem, p, alpha, mu_q)


@check
def check_fit_reaches_eq8_minimiser(impl, problem, p_pseudo, alpha, mu_q):
    """The implementation's own optimiser reaches the minimiser of Eq. 8, and where that is not
    unique (α = 0, zeros in p_pseudo) the one nearest μ_Q (the contract's choice, erratum
    eq8-nearest-minimiser): the directions Eq. 8 leaves free stay at μ_Q and the rest equals
    the exact solution of the normal equations in rational arithmetic."""
    d = problem.dataset
    p = np.asarray(p_pseudo, dtype=float)
    q_fit = np.asarray(_fit(impl, problem, p, alpha, mu_q), dtype=float)
    args = dict(n_states=d.n_states, n_actions=d.n_actions, gamma=problem.gamma)
    q_star = np.reshape(exact.eq8_nearest_minimiser(d.s, d.a, d.r, d.s_next, d.done, problem.pi, p.ravel(),
                                                    alpha=alpha, mu_q=mu_q, **args), p.shape)
    flat = q_star.ravel()
    grad = [(losses.eq8_loss(flat + FD_STEP * e, d, problem.policy, problem.gamma, p, alpha, mu_q)
             - losses.eq8_loss(flat - FD_STEP * e, d, problem.policy, problem.gamma, p, alpha, mu_q)) / (2 * FD_STEP)
            for e in np.eye(flat.size)]
    assert_close("gradient of Eq. 8 at the exact minimiser", grad, 0.0, atol=FD_ATOL * (1 + abs(mu_q)),
                 expected_from="central finite differences of the reference's Eq. 8 (a check of both)")
    free = exact.eq8_free_directions(d.s, d.a, d.s_next, d.done, problem.pi, p.ravel(), alpha=alpha, **args)
    if free:
        basis = np.linalg.qr(np.asarray(free, dtype=float).T)[0]
        assert_close("the fitted table's component along the directions Eq. 8 leaves free (Q - μ_Q projected)",
                     basis.T @ (q_fit.ravel() - mu_q), 0.0, atol=EXACT_ATOL * (1 + abs(mu_q)),
                     expected_from="0: the minimiser nearest μ_Q does not move them")
    assert_close("the optimiser's Q table", q_fit, q_star, atol=EQ8_FIT_ATOL * (1 + abs(mu_q)),
                 expected_from="the minimiser of Eq. 8 nearest μ_Q, solved in exact rational arithmetic")


@clause("claim:5", needs=("fit_tabular_q",))
@given(problem=tabular_problems(), mu_q=MU, sigma_r2=st.sampled_from([0.01, 0.1, 1.0]), seed=st.integers(0, 2**16))
def test_claim5_minimiser_is_posterior_mean(impl, problem, mu_q, sigma_r2, seed):
    check_claim5_minimiser_is_posterior_mean(impl, problem, mu_q, sigma_r2, seed)


@check
def check_claim5_minimiser_is_posterior_mean(impl, problem, mu_q, sigma_r2, seed):
    """Claim 5: with p_pseudo = σ_r²/(α σ_Q²(s,a)) the minimiser of Eq. 8 is the posterior mean
    under independent priors N(μ_Q, σ_Q²(s,a)), computed here by Gaussian conditioning."""
    d = problem.dataset
    prior_variance = np.random.default_rng(seed).uniform(0.1, 10.0, (d.n_states, d.n_actions))
    p, alpha = losses.claim5_pseudo_distribution(prior_variance, sigma_r2)
    q_fit = np.asarray(_fit(impl, problem, p, alpha, mu_q))
    expected = losses.gaussian_posterior_mean(d, problem.policy, problem.gamma, prior_variance, mu_q, sigma_r2)
    assert_close("the minimiser of Eq. 8 found by the optimiser", q_fit, expected, atol=OPTIMISER_ATOL * (1 + abs(mu_q)),
                 expected_from="the posterior mean under N(μ_Q, σ_Q²(s,a)) by Gaussian conditioning")


@clause("claim:5", needs=("fit_tabular_q",))
@given(problem=tabular_problems(min_transitions=0), data=st.data(), mu_q=MU, sigma_r2=st.sampled_from([0.01, 0.1, 1.0]),
       seed=st.integers(0, 2**16))
def test_claim5_with_infinite_prior_variances(impl, problem, data, mu_q, sigma_r2, seed):
    d = problem.dataset
    n_x = d.n_states * d.n_actions
    infinite = data.draw(st.lists(st.booleans(), min_size=n_x, max_size=n_x), label="infinite")
    check_claim5_with_infinite_prior_variances(impl, problem, infinite, mu_q, sigma_r2, seed)


@check
def check_claim5_with_infinite_prior_variances(impl, problem, infinite, mu_q, sigma_r2, seed):
    """Claim 5 where some σ_Q²(s, a) = ∞ (p_pseudo = 0 there, Eq. 9): the minimiser of Eq. 8 is the
    limit of the proper-prior posterior means as those variances grow, i.e. the minimiser nearest
    μ_Q (erratum eq8-nearest-minimiser), here in exact rational arithmetic."""
    d = problem.dataset
    variance = np.random.default_rng(seed).uniform(0.1, 10.0, (d.n_states, d.n_actions))
    infinite = np.reshape(np.asarray(infinite, dtype=bool), variance.shape).copy()
    if infinite.all():
        infinite.flat[0] = False                     # Claim 5 needs one proper prior to normalise p
    variance[infinite] = np.inf
    p, alpha = losses.claim5_pseudo_distribution(variance, sigma_r2)
    q_fit = np.asarray(_fit(impl, problem, p, alpha, mu_q))
    expected = np.reshape(exact.eq8_nearest_minimiser(d.s, d.a, d.r, d.s_next, d.done, problem.pi, p.ravel(),
                                                      n_states=d.n_states, n_actions=d.n_actions,
                                                      gamma=problem.gamma, alpha=alpha, mu_q=mu_q), p.shape)
    assert_close("the minimiser of Eq. 8 found by the optimiser", q_fit, expected,
                 atol=EQ8_FIT_ATOL * (1 + abs(mu_q)),
                 expected_from="the σ_Q² → ∞ limit of the posterior mean under N(μ_Q, σ_Q²(s,a)): the minimiser "
                               "nearest μ_Q, in exact rational arithmetic")


@clause("eq:9", needs=("fit_tabular_q", "tabular_posterior_mean"))
@given(problem=tabular_problems(), alpha=ALPHAS, mu_q=MU, seed=st.integers(0, 2**16))
def test_eq9_prior_variance(impl, problem, alpha, mu_q, seed):
    check_eq9_prior_variance(impl, problem, alpha, mu_q, seed)


@check
def check_eq9_prior_variance(impl, problem, alpha, mu_q, seed):
    """Eq. 9: σ_Q² = σ_r²/(α p_pseudo) inverts Claim 5's p_pseudo; for uniform p_pseudo = 1/|X| it
    is a constant variance, so Eq. 8 is Eq. 5 with λ = α/|X| and its minimiser is Eq. 6's."""
    d = problem.dataset
    variance = np.random.default_rng(seed).uniform(0.1, 10.0, (d.n_states, d.n_actions))
    p, a = losses.claim5_pseudo_distribution(variance, 0.5)
    assert_close("Eq. 9 σ_Q² of Claim 5's p_pseudo", losses.eq9_prior_variance(p, a, 0.5), variance, rtol=1e-12,
                 expected_from="the prior variances it was built from (a check of the reference)")

    uniform = np.full((d.n_states, d.n_actions), 1.0 / d.n_state_actions)
    assert_close("Eq. 9 σ_Q² for uniform p_pseudo", losses.eq9_prior_variance(uniform, alpha, 0.5),
                 0.5 * d.n_state_actions / alpha, rtol=1e-12, expected_from="σ_r²|X|/α (a check of the reference)")
    q_fit = np.asarray(_fit(impl, problem, uniform, alpha, mu_q))
    q_eq6 = posterior(impl, problem, mu_q, alpha / d.n_state_actions)
    assert_close("the minimiser of Eq. 8 (uniform p_pseudo)", q_fit, q_eq6, atol=OPTIMISER_ATOL * (1 + abs(mu_q)),
                 expected_from="the implementation's own Eq. 6 with λ = α/|X|")


@clause("eq:8", needs=("fit_tabular_q",))
@settings(max_examples=1)
@given(problem=st.builds(lambda: ISSUE25_PROBLEM), mu_q=st.just(5.55))
def test_fit_leaves_untouched_state_at_mu_q(impl, problem, mu_q):
    check_fit_leaves_untouched_state_at_mu_q(impl, problem, mu_q)


@check
def check_fit_leaves_untouched_state_at_mu_q(impl, problem, mu_q):
    """The Eq. 8 example: state 1 is neither in the data nor in the prior term (p = 0), so
    the minimiser nearest μ_Q keeps it at μ_Q = 5.55; the other two entries are pinned by the
    transition 0 -> 2 and the prior (closed form of the 2 x 2 normal equations)."""
    p = np.array([[0.6943190033485718], [0.0], [0.3056809966514282]])
    q = np.asarray(_fit(impl, problem, p, 10.0, mu_q), dtype=float).ravel()
    r, g = problem.dataset.rewards[0], problem.gamma
    # δ = Q - μ on (0, 2): [[1 + 10 p0, -g], [-g, g² + 10 p2]] δ = (r - (1 - g) μ) [1, -g]
    rhs = (r - (1 - g) * mu_q) * np.array([1.0, -g])
    delta = np.linalg.solve([[1 + 10 * p[0, 0], -g], [-g, g * g + 10 * p[2, 0]]], rhs)
    assert_close("Q (the Eq. 8 example)", q, [mu_q + delta[0], mu_q, mu_q + delta[1]], atol=1e-12 * (1 + mu_q),
                 expected_from="the 2 x 2 normal equations of the pinned entries, the free one at μ_Q")


ISSUE25_PROBLEM = TabularProblem(
    mdp=TabularMDP(next_state=((2,), (0,), (0,)), reward=((-0.15519839068920654,), (0.0,), (0.0,)),
                   terminal=(False, False, False), gamma=0.99),
    dataset=TabularDataset(n_states=3, n_actions=1, states=(0,), actions=(0,), rewards=(-0.15519839068920654,),
                           next_states=(2,), terminals=(False,)),
    policy=(0, 0, 0))
