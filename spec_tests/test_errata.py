"""One test per erratum (reference/errata.py): the paper's literal form fails on a concrete
case where the reference's form matches an independent computation."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from reference import gp, losses, model, priors, tabular
from reference.mdp import TabularMDP, dataset_from_pairs, policy_evaluation
from spec_tests.marks import clause
from spec_tests.strategies import POSITIVE_GAMMAS, tabular_problems
from spec_tests.test_gp import condition_jointly, delta
from spec_tests.test_tabular import independent_design_matrix


def _mdp(next_state, reward, terminal, gamma):
    return TabularMDP(next_state=next_state, reward=reward, terminal=terminal, gamma=gamma)


@clause("eq:3")
def test_eq3_leading_term_is_prior_mean_of_q():
    """One transition x → x' (γ = 0.5, r = 1, μ_Q = 2), query x: conditioning the joint Gaussian
    gives μ_Q + ...; the printed m_r + ... is off by μ_Q - m_r = γ μ_Q."""
    X, X_next, r, g = np.array([[0.0]]), np.array([[1.0]]), np.array([1.0]), np.array([0.5])
    mu_q, s2 = 2.0, 0.1
    k = gp.Kernel("delta")
    mean, _ = gp.posterior(k, X, X_next, r, g, X, mu_q, s2)
    truth, _ = condition_jointly(delta, X, X_next, r, g, X, mu_q, s2)
    assert_allclose(mean, truth, rtol=1e-12)
    K_R = gp.reward_covariance(k, X, X_next, g) + s2 * np.eye(1)
    K_QR = gp.cross_covariance(k, X, X_next, g, X)
    m_r = gp.reward_prior_mean(g, mu_q)
    printed = m_r + K_QR.T @ np.linalg.solve(K_R, r - m_r)
    assert abs(printed[0] - truth[0]) > 0.5


@clause("lem:3")
@given(problem=tabular_problems(gammas=POSITIVE_GAMMAS), mu_q=st.floats(-3, 3), lam=st.sampled_from([0.01, 0.3]))
def test_supported_rewrite(problem, mu_q, lam):
    """On a supported component Eq. 6 equals Q0 - λ(ΦᵀΦ + λI)⁻¹(Q0 - μ); the printed (Φr - μ)
    is not even the right length when Φ is rectangular, and differs when it is square."""
    q0 = tabular.supported_limit(problem.dataset, problem.policy, problem.gamma)
    if not q0:
        return
    g = tabular.transition_graph(problem.dataset, problem.policy)
    comp = next(c for c in g.components() if g.is_supported_component(c))
    cols = sorted(comp)
    Phi = independent_design_matrix(problem)
    _, first = np.unique(problem.dataset.s * problem.dataset.n_actions + problem.dataset.a, return_index=True)
    rows = [i for i in first if problem.dataset.states[i] * problem.dataset.n_actions + problem.dataset.actions[i] in comp]
    Phi_k, r_k = Phi[np.ix_(rows, cols)], problem.dataset.r[rows]
    Q0 = np.array([q0[x] for x in cols])
    B = Phi_k.T @ Phi_k + lam * np.eye(len(cols))
    eq6 = np.linalg.solve(B, Phi_k.T @ r_k + lam * mu_q)
    assert_allclose(eq6, Q0 - lam * np.linalg.solve(B, Q0 - mu_q), rtol=1e-9, atol=1e-9)


@clause("lem:3")
def test_supported_rewrite_as_printed_is_wrong():
    """A two-node cycle where the printed rewrite Q0 - λB⁻¹(Φr - μ) differs from Eq. 6."""
    mdp = _mdp(((1,), (0,)), ((1.0,), (0.0,)), (False, False), 0.5)
    data = dataset_from_pairs(mdp, [(0, 0), (1, 0)])
    Phi = model.design_matrix(data, (0, 0), 0.5)
    lam, mu = 0.3, -1.0
    B = Phi.T @ Phi + lam * np.eye(2)
    Q0 = np.linalg.solve(Phi, data.r)
    eq6 = tabular.posterior_mean(data, (0, 0), 0.5, mu, lam).ravel()
    printed = Q0 - lam * np.linalg.solve(B, Phi @ data.r - mu)
    assert np.max(np.abs(printed - eq6)) > 1e-2


@clause("lem:4")
def test_lemma4_limit_sign():
    """A hanging chain x → h (γ = 0.9, r = 1, μ_Q = -2): Q̂_λ tends to Φ⁺r + μ_Q C; the printed
    |Q̂ - Φ⁺r + μ_Q C| stays near 2|μ_Q C|, not below any ε."""
    mdp = _mdp(((1,), (1,)), ((1.0,), (0.0,)), (False, False), 0.9)
    data = dataset_from_pairs(mdp, [(0, 0)])
    mu = -2.0
    q = tabular.posterior_mean(data, (0, 0), 0.9, mu, 1e-10).ravel()
    pinv_r = np.linalg.pinv(model.design_matrix(data, (0, 0), 0.9)) @ data.r
    c = tabular.unsupported_coefficients(data, (0, 0), 0.9)
    right = np.array([pinv_r[x] + mu * c[x] for x in (0, 1)])
    printed = np.array([q[x] - pinv_r[x] + mu * c[x] for x in (0, 1)])
    assert_allclose(q, right, atol=1e-6)
    assert np.min(np.abs(printed)) > 1.0


@clause("cor:2")
def test_corollary2_sigma0():
    """A self-loop with Q0 = r/(1-γ) = 2 (γ = 0.5), μ_Q = -10, ε = 1e-3, σ_r² = 0.1: λ_c is the
    largest λ with |Q̂_λ - Q0| < ε. σ_Q² = σ_r²/λ_c achieves ε; the printed σ0² = λ_c/σ_r² does not."""
    mdp = _mdp(((0,),), ((1.0,),), (False,), 0.5)
    data = dataset_from_pairs(mdp, [(0, 0)])
    mu, eps, s2 = -10.0, 1e-3, 0.1

    def error(sigma_q2):
        return abs(tabular.posterior_mean(data, (0,), 0.5, mu, s2 / sigma_q2)[0, 0] - 2.0)

    # closed form on a 1-node cycle: Q̂ = ((1-γ) r + λ μ)/((1-γ)² + λ) → |Q̂ - Q0| = λ|Q0 - μ|/((1-γ)² + λ)
    lam_c = eps * 0.25 / (12.0 - eps)
    assert error(s2 / lam_c * 1.01) < eps
    assert error(lam_c / s2 * 1.01) > eps


@clause("eq:7")
def test_mu0_as_printed_does_not_separate():
    """A supported self-loop with Q0 = 0 and an unobserved pair (C = 1, Φ⁺r = 0), δ = 1: the
    printed μ0 = +1 admits μ_Q = 0.5, which puts the unsupported mean above the supported one;
    the corrected μ0 = -1 separates them."""
    mdp = _mdp(((0, 0),), ((0.0, 0.0),), (False,), 0.5)
    data = dataset_from_pairs(mdp, [(0, 0)])
    printed = tabular.theorem1_mu0_as_printed(data, (0,), 0.5, delta=1.0)
    right = tabular.theorem1_mu0(data, (0,), 0.5, delta=1.0)
    assert printed == 1.0 and right == -1.0
    q_bad = tabular.posterior_mean(data, (0,), 0.5, printed - 0.5, 1e-8).ravel()
    q_good = tabular.posterior_mean(data, (0,), 0.5, right - 0.5, 1e-8).ravel()
    assert q_bad[1] > q_bad[0]
    assert q_good[1] < q_good[0] - 1.0


@clause("appB:gamma0")
def test_gamma0_condition_is_on_supported_pairs():
    """γ = 0, one state, action 0 observed with r = 0, action 1 unobserved with true Q = 5.
    μ_Q = 1 satisfies the printed condition (μ_Q < Q on X_unsup) yet greedy selection picks the
    unsupported action; the corrected condition (μ_Q < best supported Q = 0) is violated, as it
    should be."""
    mdp = _mdp(((0, 0),), ((0.0, 5.0),), (False,), 0.0)
    data = dataset_from_pairs(mdp, [(0, 0)])
    mu = 1.0
    q_true = policy_evaluation(mdp, (0,))
    assert mu < q_true[0, 1]                                        # printed condition holds
    q_hat = tabular.posterior_mean(data, (0,), 0.0, mu, 1e-8)
    assert int(np.argmax(q_hat[0])) == 1                            # ... but greedy is unsupported
    assert not tabular.gamma_zero_greedy_is_supported(data, mu, 0)  # corrected condition says so


@clause("appB:gamma0")
def test_duplicates_change_finite_lambda_posterior():
    """γ = 0, a pair observed twice: Eq. 6 gives (2r + λμ)/(2 + λ), not the printed (r + λμ)/(1 + λ)."""
    mdp = _mdp(((0,),), ((1.0,),), (False,), 0.0)
    data = dataset_from_pairs(mdp, [(0, 0), (0, 0)])
    lam, mu = 0.5, -1.0
    q = tabular.posterior_mean(data, (0,), 0.0, mu, lam)[0, 0]
    assert_allclose(q, (2 * 1.0 + lam * mu) / (2 + lam), rtol=1e-12)
    assert abs(q - (1.0 + lam * mu) / (1 + lam)) > 0.1
    assert_allclose(tabular.gamma_zero_posterior(data, mu, lam)[0, 0], q, rtol=1e-12)


@clause("appC:rp")
def test_shifted_q_uses_shifted_v():
    """All rewards -1 on a self-loop, γ = 0.9: the shifted Q' is 0, while the printed
    (R - r_min) + γ V^π(s') = 0 + 0.9 · (-10) = -9 < 0."""
    mdp = _mdp(((0,),), ((-1.0,),), (False,), 0.9)
    data = dataset_from_pairs(mdp, [(0, 0)])
    _, r_min = priors.reward_preprocessing(data)
    q_shifted = policy_evaluation(priors.shift_rewards(mdp, r_min), (0,))
    v = policy_evaluation(mdp, (0,))[0, 0]
    printed = (mdp.reward[0][0] - r_min) + 0.9 * v
    assert_allclose(q_shifted[0, 0], 0.0, atol=1e-12)
    assert printed < -8.9


@clause("appC:rp")
def test_unshifted_bound_fails_in_episodic_mdps():
    """A one-step episode with reward 0.5 (γ = 0.9): r_min/(1-γ) = 5, and μ_Q = 4.9 < 5 is not
    conservative since Q^π = 0.5; min(r_min, r_min/(1-γ)) = 0.5 is."""
    mdp = _mdp(((1,), (1,)), ((0.5,), (0.0,)), (False, True), 0.9)
    data = dataset_from_pairs(mdp, [(0, 0)])
    r_min = min(data.rewards)
    assert_allclose(priors.unshifted_conservative_bound(r_min, 0.9, episodic=False), 5.0)
    assert not priors.is_conservative(mdp, (0, 0), 4.9, starts=[0])
    bound = priors.unshifted_conservative_bound(r_min, 0.9, episodic=True)
    assert bound == 0.5 and priors.is_conservative(mdp, (0, 0), bound - 1e-9, starts=[0])


@clause("appF:hanging")
def test_hanging_variance_depends_on_gamma():
    """A transition into a hanging state at γ = 0.9 (the maze's): posterior std ratio
    1/√(1+γ²) = 0.743, not the printed √(1/2) = 0.707; they agree only as γ → 1."""
    for gamma, printed_ok in [(0.9, False), (0.999, True)]:
        mdp = _mdp(((1,), (1,)), ((0.0,), (0.0,)), (False, False), gamma)
        data = dataset_from_pairs(mdp, [(0, 0)])
        cov = tabular.posterior_covariance(data, (0, 0), gamma, 1.0, 1e-9)
        ratio = np.sqrt(cov[1, 1])
        assert_allclose(ratio, 1 / np.sqrt(1 + gamma**2), rtol=1e-5)
        assert (abs(ratio - np.sqrt(0.5)) < 1e-3) == printed_ok


@clause("eq:4")
def test_bellman_loss_needs_gamma_i():
    """A transition into a terminal state: the minimiser of Eq. 8 with γ_i is the Gaussian
    posterior (Claim 5), with the printed γ it is not (it bootstraps through the terminal)."""
    mdp = _mdp(((1,), (1,)), ((1.0,), (0.0,)), (False, True), 0.9)
    data = dataset_from_pairs(mdp, [(0, 0)])
    variance = np.ones((2, 1))
    p, alpha = losses.claim5_pseudo_distribution(variance, 0.01)
    posterior_mean = losses.gaussian_posterior_mean(data, (0, 0), 0.9, variance, -5.0, 0.01)
    with_gamma_i = losses.eq8_minimiser(data, (0, 0), 0.9, p, alpha, -5.0)
    assert_allclose(with_gamma_i, posterior_mean, rtol=1e-10)
    # the printed L_B: γ even into the terminal state (design matrix rows e_x - γ e_x')
    Phi = np.array([[1.0, -0.9]])
    printed = np.linalg.solve(Phi.T @ Phi + alpha * np.diag(p.ravel()), Phi.T @ data.r + alpha * p.ravel() * -5.0)
    assert abs(printed[0] - posterior_mean[0, 0]) > 1.0


@clause("eq:4")
def test_alg2_normaliser_is_twice_eq4():
    """One transition, one action, n = 1: Alg. 2's prior term sums 2 pseudo pairs (s and s')
    over |B| n = 1, i.e. 2 · E_{p_pseudo}."""
    q = np.array([[1.0], [3.0]])
    loss, _ = losses.alg2_loss(q, [0], [0], [0.0], [1], [False], [0], [0, 1], [0, 0], n_samples=1,
                               gamma=0.0, alpha=1.0, mu_q=0.0)
    l_b = 1.0
    expectation = 0.5 * 1.0 + 0.5 * 9.0
    assert_allclose(loss, l_b + 2 * expectation)



@clause("claim:5")
def test_claim5_at_zero_pseudo_mass_is_the_proper_prior_limit():
    """Where α p = 0, Eq. 8 alone does not decide Q: two tables with the same loss. The Gaussian
    posterior with a large but finite prior variance there (Claim 5 with a proper prior) tends to
    the minimiser nearest μ_Q as the variance grows, which is what the reference returns."""
    # the Eq. 8 example: state 1 is neither in the data nor in the prior term
    mdp = _mdp(((2,), (0,), (0,)), ((-0.15519839068920654,), (0.0,), (0.0,)), (False, False, False), 0.99)
    data = dataset_from_pairs(mdp, [(0, 0)])
    p = np.array([[0.6943190033485718], [0.0], [0.3056809966514282]])
    nearest = losses.eq8_minimiser(data, (0, 0, 0), 0.99, p, 10.0, 5.55)
    assert_allclose(nearest.ravel(), [5.529281084951, 5.55, 5.596590011282], atol=1e-9)
    moved = nearest.copy()
    moved[1, 0] = 15.163
    assert_allclose(losses.eq8_loss(moved, data, (0, 0, 0), 0.99, p, 10.0, 5.55),
                    losses.eq8_loss(nearest, data, (0, 0, 0), 0.99, p, 10.0, 5.55), rtol=1e-14)

    # α = 0 on a hanging tree 0 -> 1: every Q with Q0 - γ Q1 = r minimises Eq. 8; the free
    # direction (γ, 1) mixes both entries
    mdp = _mdp(((1,), (1,)), ((1.0,), (0.0,)), (False, False), 0.9)
    data = dataset_from_pairs(mdp, [(0, 0)])
    nearest = losses.eq8_minimiser(data, (0, 0), 0.9, np.full((2, 1), 0.5), 0.0, 2.0).ravel()
    # closed form: μ + φ (r - φᵀμ)/‖φ‖², φ = (1, -γ)
    phi = np.array([1.0, -0.9])
    assert_allclose(nearest, 2.0 + phi * (1.0 - phi @ [2.0, 2.0]) / (phi @ phi), rtol=1e-12)
    gaps = []
    for variance in (1e2, 1e4, 1e6):
        posterior = losses.gaussian_posterior_mean(data, (0, 0), 0.9, np.full((2, 1), variance), 2.0, 1.0)
        gaps.append(np.abs(posterior.ravel() - nearest).max())
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-5        # O(σ_r²/σ_Q²) convergence
