"""Eq. 6 and the theory of Appendix B: partition, Lemma 3, Lemma 4, Corollary 2, Theorem 1,
Eq. 7, the γ = 0 case, and the posterior variance at hanging states (App. F)."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.optimize
from hypothesis import assume, given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from reference import model, tabular
from reference.mdp import TabularDataset, TabularMDP, policy_evaluation
from spec_tests import exact
from spec_tests.checks import NORMAL_EQUATIONS_CAUSES, assert_close, assert_holds, check
from spec_tests.marks import clause
from spec_tests.strategies import GAMMAS, POSITIVE_GAMMAS, TabularProblem, lambdas_any_scale, tabular_problems
from spec_tests.test_model import independent_design_matrix
from spec_tests.tolerances import EXACT_ATOL, EXACT_RTOL, FD_ATOL, FD_STEP, LIMIT_LAMBDA, LIMIT_RTOL, OPTIMISER_ATOL

MU = st.floats(-10, 10).map(lambda v: round(v, 2))
LAMBDAS = st.sampled_from([1e-2, 0.1, 1.0, 10.0])


def posterior(impl, problem, mu_q, lam):
    """Eq. 6 through the contract (σ_Q² = 1, σ_r² = λ, so λ = σ_r²/σ_Q²)."""
    d = problem.dataset
    return impl.tabular_posterior_mean(*problem.data_args(), problem.pi, n_states=d.n_states,
                                       n_actions=d.n_actions, gamma=problem.gamma, mu_q=mu_q,
                                       sigma_q2=1.0, sigma_r2=lam)


def identified_by_rollout(problem) -> np.ndarray:
    """Which Q^π(s, a) the data determine, found by following the data (no graph code).

    From (s, a): if D has no transition from it, its value is free. Otherwise take the
    observed s'; a terminal s' ends the return (determined); else continue at (s', π(s')).
    Coming back to a pair already on the path closes a cycle (determined). At γ = 0 every
    observed pair is determined by its reward alone.
    """
    d, n_a = problem.dataset, problem.dataset.n_actions
    step = {}
    for s, a, s2, done in zip(d.states, d.actions, d.next_states, d.terminals):
        step[s * n_a + a] = None if done else s2 * n_a + problem.policy[s2]
    known = np.zeros(d.n_state_actions, dtype=bool)
    for x in range(d.n_state_actions):
        if problem.gamma == 0.0:
            known[x] = x in step
            continue
        path, y = set(), x
        while y in step and y not in path:
            path.add(y)
            if step[y] is None:
                known[x] = True
                break
            y = step[y]
        else:
            known[x] = y in path  # stopped on a revisit: a cycle
    return known.reshape(d.n_states, d.n_actions)


# ------------------------------------------------------------------------ Eq. 6

@clause("eq:6", needs=("tabular_posterior_mean",))
@given(problem=tabular_problems(min_transitions=0), mu_q=MU, lam=LAMBDAS)
def test_eq6_minimises_eq5(impl, problem, mu_q, lam):
    check_eq6_minimises_eq5(impl, problem, mu_q, lam)


@check
def check_eq6_minimises_eq5(impl, problem, mu_q, lam):
    """Eq. 6 is the minimiser of Eq. 5: its finite-difference gradient vanishes and SciPy's
    least-squares solver on Eq. 5 finds the same point."""
    q_hat = posterior(impl, problem, mu_q, lam)
    args = (problem.dataset, problem.policy, problem.gamma, mu_q, lam)

    def objective(q):
        return model.map_objective(q, *args)

    flat = q_hat.ravel()
    grad = np.array([(objective(flat + FD_STEP * e) - objective(flat - FD_STEP * e)) / (2 * FD_STEP)
                     for e in np.eye(flat.size)])
    assert_close("finite-difference gradient of Eq. 5 at the implementation's Q̂", grad, 0.0,
                 atol=FD_ATOL * (1 + abs(mu_q)), expected_from="a stationary point (Eq. 6 minimises Eq. 5)")
    # Eq. 5 is a sum of squares: [ε(Q); √λ (Q - μ_Q)]; SciPy's trust-region least squares
    def residuals(q):
        return np.concatenate([model.bellman_residuals(q, *args[:3]), np.sqrt(lam) * (q - mu_q)])

    result = scipy.optimize.least_squares(residuals, np.zeros(flat.size), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert_close("Eq. 6 posterior mean Q̂", flat, result.x, atol=OPTIMISER_ATOL * (1 + abs(mu_q)),
                 expected_from="SciPy's least-squares minimiser of Eq. 5")


#: λ = σ_r²/σ_Q² over its whole float64 range: 10^u, u ∈ [-300, 3] (whole numbers and halves); a
#: restricted audit (--min-lambda) starts it at its minimum
LAMBDAS_ANY_SCALE = lambdas_any_scale()


@clause("eq:6", needs=("tabular_posterior_mean",))
@given(problem=tabular_problems(min_transitions=0), mu_q=MU, lam=LAMBDAS_ANY_SCALE)
def test_eq6_is_accurate_at_every_lambda(impl, problem, mu_q, lam):
    check_eq6_is_accurate_at_every_lambda(impl, problem, mu_q, lam)


@check(over="lam", symbol="λ", causes=NORMAL_EQUATIONS_CAUSES)
def check_eq6_is_accurate_at_every_lambda(impl, problem, mu_q, lam):
    """Eq. 6 at λ from 1e-300 to 1e3 (σ_Q² = 1, σ_r² = λ) equals (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ) solved
    in exact rational arithmetic, to 1e-8 (relative to 1 + |μ_Q|): the answer is well defined
    at every λ > 0 and tends to the limit of Lemmas 3 and 4.

    This clause is about accuracy, not only the formula. An implementation of the right
    formula that solves the normal equations in floating point (ΦᵀΦ + λI, a Cholesky factor)
    squares Φ's condition number: it misses by more than the tolerance once λ ≲ 1e-8 and may
    raise below ~1e-16. Such a failure is reported as *fragile*, not wrong, when the same inputs
    pass at well-conditioned λ: ``cvp-audit`` names the λ below which accuracy is lost (found by
    bisection) and the likely cause, and still exits 1 under the contract's range. A variant meant
    only for larger λ is audited on its own range with ``cvp-audit ... --min-lambda 1e-6`` (the
    tests then draw λ ∈ [1e-6, 1e3]; the report's first lines say the range was restricted)."""
    d = problem.dataset
    q_hat = np.asarray(posterior(impl, problem, mu_q, lam), dtype=float)
    expected = np.reshape(exact.eq6_posterior_mean(d.s, d.a, d.r, d.s_next, d.done, problem.pi,
                                                   n_states=d.n_states, n_actions=d.n_actions,
                                                   gamma=problem.gamma, mu_q=mu_q, lam=lam), q_hat.shape)
    assert_close(f"Eq. 6 posterior mean Q̂ at λ = {lam:g}", q_hat, expected, atol=EXACT_ATOL * (1 + abs(mu_q)),
                 expected_from="(ΦᵀΦ + λI)⁻¹(Φᵀr + λμ) in exact rational arithmetic")


# ------------------------------------------------------------- partition (App. B)

@clause("appB:partition")
@given(problem=tabular_problems())
def test_supported_iff_identifiable(problem):
    """The graph partition (cycles / terminal transitions; observed pairs at γ = 0) marks a
    state-action supported exactly when the data identify its value, checked two ways that
    share no code with the graph: (i) linear algebra -- e_x lies in the row space of Φ, i.e.
    every null vector of Φ vanishes at x; (ii) following the data forward from x."""
    mask = tabular.supported_mask(problem.dataset, problem.policy, problem.gamma)
    Phi = independent_design_matrix(problem)
    null = scipy.linalg.null_space(Phi) if Phi.size else np.eye(problem.dataset.n_state_actions)
    identifiable = np.all(np.abs(null) < 1e-9, axis=1).reshape(mask.shape)
    assert np.array_equal(mask, identifiable)
    assert np.array_equal(mask, identified_by_rollout(problem))


# ---------------------------------------------------------------- Lemma 3 / 4

@clause("lem:3", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(gammas=POSITIVE_GAMMAS), mu_q=MU)
def test_lemma3_supported_limit_is_ground_truth(impl, problem, mu_q):
    check_lemma3_supported_limit_is_ground_truth(impl, problem, mu_q)


@check
def check_lemma3_supported_limit_is_ground_truth(impl, problem, mu_q):
    """Lemma 3: on supported components Q0 = Φ⁻¹r equals the true Q^π (exact policy
    evaluation of the MDP), and Q̂_λ → Q0 as λ → 0+ whatever μ_Q."""
    q_true = policy_evaluation(problem.mdp, problem.policy).ravel()
    q0 = tabular.supported_limit(problem.dataset, problem.policy, problem.gamma)
    assume(q0)
    nodes = np.array(sorted(q0))
    assert_close("Lemma 3 Q0 = Φ⁻¹r on supported nodes", [q0[x] for x in nodes], q_true[nodes], rtol=EXACT_RTOL,
                 atol=EXACT_ATOL, expected_from="exact policy evaluation (a check of the reference)")
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA).ravel()
    scale = 1 + abs(mu_q) + np.abs(q_true).max()
    assert_close(f"posterior mean at supported nodes {nodes.tolist()} (λ = {LIMIT_LAMBDA:g})", q_hat[nodes],
                 q_true[nodes], atol=LIMIT_RTOL * scale, expected_from="the true Q^π (Lemma 3's limit)")


@clause("lem:4", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(gammas=POSITIVE_GAMMAS), mu_q=MU)
def test_lemma4_unsupported_limit(impl, problem, mu_q):
    check_lemma4_unsupported_limit(impl, problem, mu_q)


@check
def check_lemma4_unsupported_limit(impl, problem, mu_q):
    """Lemma 4: on unsupported nodes Q̂_λ → (Φ⁺r)_i + μ_Q C_i, with C from the sink distances;
    C is checked against the projection of μ onto ker Φ computed by SciPy."""
    coeff = tabular.unsupported_coefficients(problem.dataset, problem.policy, problem.gamma)
    Phi = independent_design_matrix(problem)
    null = scipy.linalg.null_space(Phi)
    projection = null @ null.T @ np.ones(Phi.shape[1])          # μ_N / μ_Q over all of X
    for x, c in coeff.items():
        assert_holds(f"Lemma 4 coefficient C_{x}", c > 0, f"C_{x} = {c:g} is not positive (a check of the reference)")
        assert_close(f"Lemma 4 coefficient C_{x}", c, projection[x], rtol=1e-9, atol=1e-12,
                     expected_from="the projection of 1 onto ker Φ (a check of the reference)")
    limit = np.linalg.pinv(Phi) @ problem.dataset.r + mu_q * projection
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA).ravel()
    unsupported = ~tabular.supported_mask(problem.dataset, problem.policy, problem.gamma).ravel()
    scale = 1 + abs(mu_q) + np.abs(problem.dataset.r).max() / (1 - problem.gamma)
    assert_close(f"posterior mean at unsupported nodes {np.flatnonzero(unsupported).tolist()} (λ = {LIMIT_LAMBDA:g})",
                 q_hat[unsupported], limit[unsupported], atol=LIMIT_RTOL * scale,
                 expected_from="Lemma 4's limit Φ⁺r + μ_Q C")


@clause("cor:2", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(), mu_q=st.floats(-100, 100).map(lambda v: round(v, 1)))
def test_corollary2_wide_prior_recovers_identified_values(impl, problem, mu_q):
    check_corollary2_wide_prior_recovers_identified_values(impl, problem, mu_q)


@check
def check_corollary2_wide_prior_recovers_identified_values(impl, problem, mu_q):
    """Corollary 2: with σ_Q² large (λ small) every value the data identify -- found by
    following the data, not by the graph code -- is within ε of the true Q^π."""
    known = identified_by_rollout(problem).ravel()
    assume(known.any())
    q_true = policy_evaluation(problem.mdp, problem.policy).ravel()
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA).ravel()
    eps = LIMIT_RTOL * (1 + abs(mu_q) + np.abs(q_true).max())
    assert_close(f"posterior mean at identified pairs {np.flatnonzero(known).tolist()} (λ = {LIMIT_LAMBDA:g})",
                 q_hat[known], q_true[known], atol=eps, expected_from="the true Q^π")


# ------------------------------------------------------------ Theorem 1 and Eq. 7

@clause("thm:1", needs=("tabular_posterior_mean",), smallest_lambda=1e-12)
@given(problem=tabular_problems(), delta=st.sampled_from([0.1, 1.0]),
       below=st.sampled_from([0.0, 0.5, 5.0]))
def test_theorem1_unsupported_below_supported(impl, problem, delta, below):
    check_theorem1_unsupported_below_supported(impl, problem, delta, below)


@check
def check_theorem1_unsupported_below_supported(impl, problem, delta, below):
    """Theorem 1 (γ ∈ [0, 1); App. B proves γ = 0 separately): with μ_Q < μ0 and λ = σ_r²/σ_Q²
    small enough, every unsupported posterior mean is below every supported one. λ is taken
    from a decreasing grid as the proof does: the first λ at which the posterior is within
    δ/4 of its limit (Lemmas 3, 4)."""
    mask = tabular.supported_mask(problem.dataset, problem.policy, problem.gamma).ravel()
    assume(mask.any() and (~mask).any())
    mu0 = tabular.theorem1_mu0(problem.dataset, problem.policy, problem.gamma, delta)
    assert_holds("Theorem 1's μ0", bool(np.isfinite(mu0)),
                 f"μ0 = {mu0} although X_sup and X_unsup are both non-empty (γ = {problem.gamma})")
    mu_q = mu0 - below - 1e-6
    limit = tabular.posterior_mean_limit(problem.dataset, problem.policy, problem.gamma, mu_q).ravel()
    for lam in 10.0 ** -np.arange(2, 13):
        q_hat = posterior(impl, problem, mu_q, lam).ravel()
        if np.max(np.abs(q_hat - limit)) < delta / 4:
            break
    assert_holds("Theorem 1 ordering of posterior means", q_hat[~mask].max() < q_hat[mask].min(),
                 f"at λ = {lam:g}, μ_Q = {mu_q:g} the largest unsupported mean {q_hat[~mask].max():.6g} "
                 f"(node {np.flatnonzero(~mask)[np.argmax(q_hat[~mask])]}) is not below the smallest supported "
                 f"mean {q_hat[mask].min():.6g} (node {np.flatnonzero(mask)[np.argmin(q_hat[mask])]}), "
                 f"by {q_hat[~mask].max() - q_hat[mask].min():.3g}")


@clause("thm:1", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
def test_theorem1_at_gamma0_two_states(impl):
    """γ = 0, S = 2, A = 1, D = {(0, 0, r = 1, s' = 1)}: X_sup = {(0, 0)} with Q0 = 1, X_unsup =
    {(1, 0)} which tends to μ_Q, so μ0(δ) = 1 - δ and Δ = 1 - μ_Q (one supported row, one
    unsupported column). At μ_Q = 5 the unsupported pair sits above the supported one; just
    below μ0 it sits below by more than δ."""
    problem = TabularProblem(
        mdp=TabularMDP(next_state=((1,), (1,)), reward=((1.0,), (0.0,)), terminal=(False, False), gamma=0.0),
        dataset=TabularDataset(n_states=2, n_actions=1, states=(0,), actions=(0,), rewards=(1.0,),
                               next_states=(1,), terminals=(False,)),
        policy=(0, 0))
    for delta in (0.0, 0.5):
        assert tabular.theorem1_mu0(problem.dataset, problem.policy, 0.0, delta) == 1.0 - delta
    gaps = tabular.limit_gaps(problem.dataset, problem.policy, 0.0, 5.0)
    assert gaps.shape == (1, 1) and gaps[0, 0] == 1.0 - 5.0
    q_hat = posterior(impl, problem, 5.0, LIMIT_LAMBDA).ravel()
    assert q_hat[1] > q_hat[0]                                        # μ_Q = 5 ≥ μ0: not separated
    q_hat = posterior(impl, problem, 0.5 - 1e-3, LIMIT_LAMBDA).ravel()
    assert q_hat[0] - q_hat[1] > 0.5                                  # μ_Q < μ0(0.5): gap > δ


@clause("eq:7")
@given(problem=tabular_problems(), delta=st.sampled_from([0.0, 0.5, 2.0]),
       below=st.sampled_from([1e-6, 1.0, 10.0]))
def test_eq7_gaps_exceed_delta_below_mu0(problem, delta, below):
    """Eq. 7: for μ_Q < μ0(δ) every limit gap Δ_ij = (Q0)_i - (Φ⁺r)_j - C_j μ_Q exceeds δ, and
    Δ_ij (a |X_sup| x |X_unsup| table) is the difference of the λ → 0 limits at i and j.
    At γ = 0 the limits come from the general Lemma 3/4 formula (γ^0 = 1), limit_gaps from
    App. B's γ = 0 case: two routes to the same numbers."""
    mask = tabular.supported_mask(problem.dataset, problem.policy, problem.gamma).ravel()
    assume(mask.any() and (~mask).any())
    mu0 = tabular.theorem1_mu0(problem.dataset, problem.policy, problem.gamma, delta)
    assert np.isfinite(mu0), f"μ0 = {mu0} although X_sup and X_unsup are both non-empty"
    mu_q = mu0 - below
    gaps = tabular.limit_gaps(problem.dataset, problem.policy, problem.gamma, mu_q)
    assert gaps.shape == (mask.sum(), (~mask).sum())
    assert gaps.min() > delta
    limit = tabular.posterior_mean_limit(problem.dataset, problem.policy, problem.gamma, mu_q).ravel()
    direct = limit[mask][:, None] - limit[~mask][None, :]  # both in flat-index order, as limit_gaps lists them
    assert_allclose(gaps, direct, rtol=1e-9, atol=1e-9 * (1 + abs(mu_q)))


# ---------------------------------------------------------------------- γ = 0

@clause("appB:gamma0", needs=("tabular_posterior_mean",))
@given(problem=tabular_problems(gammas=st.just(0.0)), mu_q=MU, lam=LAMBDAS)
def test_gamma0_closed_form(impl, problem, mu_q, lam):
    check_gamma0_closed_form(impl, problem, mu_q, lam)


@check
def check_gamma0_closed_form(impl, problem, mu_q, lam):
    """γ = 0: Eq. 5 decouples; Q̂ = (n r + λμ_Q)/(n + λ) at pairs observed n times, μ_Q elsewhere
    (counted here directly from the transitions)."""
    d, n_a = problem.dataset, problem.dataset.n_actions
    expected = np.full(d.n_state_actions, mu_q)
    for x in {s * n_a + a for s, a in zip(d.states, d.actions)}:
        rs = [r for s, a, r in zip(d.states, d.actions, d.rewards) if s * n_a + a == x]
        expected[x] = (sum(rs) + lam * mu_q) / (len(rs) + lam)
    assert_close("posterior mean at γ = 0", posterior(impl, problem, mu_q, lam).ravel(), expected, rtol=EXACT_RTOL,
                 atol=EXACT_ATOL, expected_from="(n r + λμ_Q)/(n + λ) counted from the transitions")
    assert_close("reference.tabular.gamma_zero_posterior", tabular.gamma_zero_posterior(d, mu_q, lam).ravel(),
                 expected, rtol=EXACT_RTOL, atol=EXACT_ATOL, expected_from="(n r + λμ_Q)/(n + λ) (a check of the reference)")


@clause("appB:gamma0", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(gammas=st.just(0.0)), mu_q=st.sampled_from([-1.1, -0.6, -0.1, 0.1, 0.6, 1.1]))
def test_gamma0_greedy_supported_iff_mu_below_best_reward(impl, problem, mu_q):
    check_gamma0_greedy_supported_iff_mu_below_best_reward(impl, problem, mu_q)


@check
def check_gamma0_greedy_supported_iff_mu_below_best_reward(impl, problem, mu_q):
    """γ = 0, λ → 0: at a state with observed and unobserved actions, the greedy posterior
    action is an observed one iff μ_Q < the best observed reward there."""
    d = problem.dataset
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA)
    for s in set(d.states):
        observed = {a for s2, a in zip(d.states, d.actions) if s2 == s}
        if len(observed) == d.n_actions:
            continue
        greedy_observed = int(np.argmax(q_hat[s])) in observed and q_hat[s].max() > mu_q
        expected = tabular.gamma_zero_greedy_is_supported(d, mu_q, s)
        assert_holds(f"greedy posterior action at state {s}", greedy_observed == expected,
                     f"with μ_Q = {mu_q:g} the greedy action {int(np.argmax(q_hat[s]))} (Q̂ = {q_hat[s].tolist()}) is "
                     f"{'an' if greedy_observed else 'not an'} observed action {sorted(observed)} above μ_Q, but App. B "
                     f"says it {'is' if expected else 'is not'} (μ_Q {'<' if expected else '≥'} the best observed reward)")


# ------------------------------------------------------------ hanging (App. F)

@clause("appF:hanging", needs=("gp_posterior",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(), sigma_q2=st.sampled_from([0.5, 1.0, 4.0]))
def test_posterior_variance_limit(impl, problem, sigma_q2):
    check_posterior_variance_limit(impl, problem, sigma_q2)


@check
def check_posterior_variance_limit(impl, problem, sigma_q2):
    """As σ_r → 0 the posterior variance (Eq. 3, delta kernel) tends to σ_Q² z_i²/zᵀz on an
    unsupported tree, 0 on supported nodes and σ_Q² off the graph; a hanging node reached by
    a single transition keeps σ_Q²/(1+γ²)."""
    x, x_next, x_query = problem.gp_inputs()
    _, cov = impl.gp_posterior(x, x_next, problem.dataset.r, problem.dataset.done, x_query, kernel="delta",
                               lengthscales=(), kernel_variance=sigma_q2, gamma=problem.gamma, mu_q=0.0,
                               sigma_r2=LIMIT_LAMBDA * sigma_q2)
    expected = tabular.posterior_variance_limit(problem.dataset, problem.policy, problem.gamma, sigma_q2).ravel()
    assert_close(f"posterior variance as σ_r → 0 (σ_r² = {LIMIT_LAMBDA * sigma_q2:g})", np.diag(cov), expected,
                 atol=LIMIT_RTOL * sigma_q2, expected_from="reference.tabular.posterior_variance_limit")


@clause("appF:hanging", needs=("gp_posterior",), smallest_lambda=1e-12 / 4.0)
@given(gamma=GAMMAS, sigma_q2=st.sampled_from([0.5, 1.0, 4.0]), reward=st.sampled_from([0.0, 1.0]))
def test_single_hanging_transition(impl, gamma, sigma_q2, reward):
    check_single_hanging_transition(impl, gamma, sigma_q2, reward)


@check
def check_single_hanging_transition(impl, gamma, sigma_q2, reward):
    """App. F's mechanism: one transition (s, a) → s' into a hanging state. Conditioning on
    Q(s,a) - γV(s') = r gives Var(V(s')) = σ²/(1+γ²) and Var(Q(s,a)) = σ²γ²/(1+γ²)."""
    x = np.array([[0.0, 0.0]])
    x_next = np.array([[1.0, 0.0]])
    _, cov = impl.gp_posterior(x, x_next, np.array([reward]), np.array([False]), np.vstack([x, x_next]),
                               kernel="delta", lengthscales=(), kernel_variance=sigma_q2, gamma=gamma,
                               mu_q=0.0, sigma_r2=1e-12)
    assert_close("posterior variances [Var Q(s,a), Var V(s')]", np.diag(cov),
                 [sigma_q2 * gamma**2 / (1 + gamma**2), sigma_q2 / (1 + gamma**2)], rtol=1e-6,
                 atol=1e-9 * sigma_q2,  # at γ = 0 Var(Q(s,a)) → 0: an absolute floor
                 expected_from="[σ²γ²/(1+γ²), σ²/(1+γ²)]")
    assert_close("std ratio at the hanging state", np.sqrt(cov[1, 1] / sigma_q2), tabular.hanging_std_ratio(gamma),
                 rtol=1e-6, expected_from="reference.tabular.hanging_std_ratio")
