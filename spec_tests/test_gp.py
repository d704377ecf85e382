"""Eq. 2, Eq. 3 and the Alg. 1 objective."""

from __future__ import annotations

import numpy as np
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from reference import gp, tabular
from reference.mdp import policy_evaluation
from spec_tests import exact
from spec_tests.checks import SINGULAR_KERNEL_CAUSES, assert_close, assert_holds, check
from spec_tests.marks import clause
from spec_tests.strategies import gp_problems, lambdas_any_scale, tabular_problems, tanh_actor_params
from spec_tests.test_tabular import identified_by_rollout
from spec_tests.tolerances import (
    EXACT_ATOL,
    EXACT_RTOL,
    FD_RTOL,
    FD_STEP,
    LIMIT_LAMBDA,
    LIMIT_RTOL,
    MC_SAMPLES,
    MC_SIGMAS,
)

MU = st.floats(-5, 5).map(lambda v: round(v, 2))
SIGMA_R2 = st.sampled_from([1e-2, 0.1, 0.5])


def rbf(X1, X2, lengthscales, variance=1.0):
    d = (np.asarray(X1)[:, None, :] - np.asarray(X2)[None, :, :]) / np.asarray(lengthscales)
    return variance * np.exp(-0.5 * (d**2).sum(-1))


def delta(X1, X2, variance=1.0):
    return variance * np.all(np.asarray(X1)[:, None, :] == np.asarray(X2)[None, :, :], axis=-1)


def condition_jointly(k, X, X_next, rewards, gammas, X_query, mu_q, sigma_r2):
    """Gaussian conditioning written without m_r, K_R or K_QR: put Q on the distinct points
    P of X ∪ X' ∪ X_query, write Eq. 1 as r = A Q(P) + ε, and condition the joint Gaussian."""
    P, inverse = np.unique(np.vstack([X, X_next, X_query]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    n, m = len(X), len(X_query)
    A = np.zeros((n, len(P)))
    A[np.arange(n), inverse[:n]] += 1.0
    A[np.arange(n), inverse[n:2 * n]] -= gammas
    B = np.zeros((m, len(P)))
    B[np.arange(m), inverse[2 * n:]] = 1.0
    K = k(P, P)
    S = A @ K @ A.T + sigma_r2 * np.eye(n)
    gain = B @ K @ A.T @ np.linalg.inv(S)
    mean = mu_q + gain @ (rewards - A @ (mu_q * np.ones(len(P))))
    cov = B @ K @ B.T - gain @ A @ K @ B.T
    return mean, cov


def call_gp(impl, problem_arrays, X_query, *, kernel, lengthscales, variance, gamma, mu_q, sigma_r2):
    X, X_next, rewards, terminals = problem_arrays
    return impl.gp_posterior(X, X_next, rewards, terminals, X_query, kernel=kernel, lengthscales=lengthscales,
                             kernel_variance=variance, gamma=gamma, mu_q=mu_q, sigma_r2=sigma_r2)


# ------------------------------------------------------------------------ Eq. 3

@clause("eq:3", needs=("gp_posterior",))
@given(problem=tabular_problems(min_transitions=0), mu_q=MU, lam=lambdas_any_scale())
def test_delta_kernel_mean_is_accurate_at_every_noise_level(impl, problem, mu_q, lam):
    check_delta_kernel_mean_is_accurate_at_every_noise_level(impl, problem, mu_q, lam)


@check(over="lam", symbol="σ_r²", causes=SINGULAR_KERNEL_CAUSES)
def check_delta_kernel_mean_is_accurate_at_every_noise_level(impl, problem, mu_q, lam):
    """Eq. 3 with the delta kernel (σ_Q² = 1) and σ_r² = λ from 1e-300 to 1e3: its mean equals
    Eq. 6 at that λ solved in exact rational arithmetic. K_R + σ_r²I is singular to rounding
    wherever the data leave a tree unsupported or repeat a transition; a Cholesky solve then
    fails or returns garbage, although the answer is well defined. A variant that passes on the
    same inputs at well-conditioned σ_r² is reported as fragile, not wrong, with the σ_r² below
    which it fails (bisection); ``cvp-audit --min-lambda`` audits the range it is meant for. The
    dataset may be empty: Eq. 3 and Eq. 6 are then the prior mean μ_Q."""
    x, x_next, x_query = problem.gp_inputs()
    d = problem.dataset
    mean, _ = call_gp(impl, (x, x_next, d.r, d.done), x_query, kernel="delta", lengthscales=(), variance=1.0,
                      gamma=problem.gamma, mu_q=mu_q, sigma_r2=lam)
    expected = exact.eq6_posterior_mean(d.s, d.a, d.r, d.s_next, d.done, problem.pi, n_states=d.n_states,
                                        n_actions=d.n_actions, gamma=problem.gamma, mu_q=mu_q, lam=lam)
    assert_close(f"Eq. 3 posterior mean (delta kernel, σ_r² = {lam:g})", mean, expected,
                 atol=EXACT_ATOL * (1 + abs(mu_q)), expected_from="Eq. 6 in exact rational arithmetic")


@clause("eq:3", needs=("gp_posterior",))
@given(problem=tabular_problems(min_transitions=0), mu_q=MU, sigma_q2=st.sampled_from([0.5, 1.0, 2.0]),
       sigma_r2=SIGMA_R2)
def test_delta_kernel_is_tabular_posterior(impl, problem, mu_q, sigma_q2, sigma_r2):
    check_delta_kernel_is_tabular_posterior(impl, problem, mu_q, sigma_q2, sigma_r2)


@check
def check_delta_kernel_is_tabular_posterior(impl, problem, mu_q, sigma_q2, sigma_r2):
    """Eq. 3 with the delta kernel equals the tabular posterior of Section 4 -- mean (Eq. 6)
    and covariance σ_r²(ΦᵀΦ + λI)⁻¹ -- for any μ_Q and γ (not only μ_Q = 0), an empty dataset
    included (Φ has no rows: the prior μ_Q 1, σ_Q² I)."""
    x, x_next, x_query = problem.gp_inputs()
    mean, cov = call_gp(impl, (x, x_next, problem.dataset.r, problem.dataset.done), x_query, kernel="delta",
                        lengthscales=(), variance=sigma_q2, gamma=problem.gamma, mu_q=mu_q, sigma_r2=sigma_r2)
    lam = sigma_r2 / sigma_q2
    expected_mean = tabular.posterior_mean(problem.dataset, problem.policy, problem.gamma, mu_q, lam).ravel()
    expected_cov = tabular.posterior_covariance(problem.dataset, problem.policy, problem.gamma, sigma_q2, sigma_r2)
    assert_close("Eq. 3 posterior mean (delta kernel)", mean, expected_mean, rtol=EXACT_RTOL,
                 atol=EXACT_ATOL * (1 + abs(mu_q)), expected_from="the tabular posterior mean, Eq. 6")
    assert_close("Eq. 3 posterior covariance (delta kernel)", cov, expected_cov, rtol=EXACT_RTOL, atol=EXACT_ATOL,
                 expected_from="the tabular posterior covariance σ_r²(ΦᵀΦ + λI)⁻¹")


@clause("eq:3", needs=("gp_posterior",))
@given(problem=gp_problems(min_points=0), mu_q=MU, sigma_r2=SIGMA_R2, variance=st.sampled_from([0.5, 1.0, 2.0]),
       n_query=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_rbf_posterior_is_joint_gaussian_conditioning(impl, problem, mu_q, sigma_r2, variance, n_query, seed):
    check_rbf_posterior_is_joint_gaussian_conditioning(impl, problem, mu_q, sigma_r2, variance, n_query, seed)


@check
def check_rbf_posterior_is_joint_gaussian_conditioning(impl, problem, mu_q, sigma_r2, variance, n_query, seed):
    """Eq. 3 (RBF kernel k_s·k_a) equals conditioning the joint Gaussian of (Q, r) written
    from Eq. 1 directly, at random query state-actions. The dataset may be empty (then there is
    nothing to condition on, and both sides are the prior)."""
    S, A, R, S2, T = problem.arrays()
    rng = np.random.default_rng(seed)
    pi_next = np.round(rng.uniform(-1, 1, A.shape), 2)       # any π(s'_i)
    X, X_next = np.hstack([S, A]), np.hstack([S2, pi_next])
    X_query = np.vstack([X[:1], np.round(rng.uniform(-1, 1, (n_query, X.shape[1])), 2)])
    gammas = np.where(T, 0.0, problem.gamma)
    mean, cov = call_gp(impl, (X, X_next, R, T), X_query, kernel="rbf", lengthscales=problem.lengthscales,
                        variance=variance, gamma=problem.gamma, mu_q=mu_q, sigma_r2=sigma_r2)
    k = lambda X1, X2: rbf(X1, X2, problem.lengthscales, variance)  # noqa: E731
    expected_mean, expected_cov = condition_jointly(k, X, X_next, R, gammas, X_query, mu_q, sigma_r2)
    assert_close("Eq. 3 posterior mean (RBF kernel)", mean, expected_mean, rtol=1e-7, atol=1e-7 * (1 + abs(mu_q)),
                 expected_from="conditioning the joint Gaussian of Eq. 1")
    assert_close("Eq. 3 posterior covariance (RBF kernel)", cov, expected_cov, rtol=1e-7, atol=1e-7,
                 expected_from="conditioning the joint Gaussian of Eq. 1")


@clause("eq:3", needs=("gp_posterior",))
@given(problem=gp_problems(max_points=0, min_points=0), kernel=st.sampled_from(["rbf", "delta"]), mu_q=MU,
       variance=st.sampled_from([0.5, 1.0, 2.0]), sigma_r2=SIGMA_R2, n_query=st.integers(1, 5),
       seed=st.integers(0, 2**16))
def test_empty_dataset_posterior_is_the_prior(impl, problem, kernel, mu_q, variance, sigma_r2, n_query, seed):
    check_empty_dataset_posterior_is_the_prior(impl, problem, kernel, mu_q, variance, sigma_r2, n_query, seed)


@check
def check_empty_dataset_posterior_is_the_prior(impl, problem, kernel, mu_q, variance, sigma_r2, n_query, seed):
    """Eq. 3 on an empty dataset (x and x_next of shape (0, d), no rewards) conditions on nothing, so
    the posterior is the prior Q ~ GP(μ_Q, k) of Sec. 5.1: mean μ_Q at every query and covariance
    K_Q = k(x_p, x_q), whose diagonal is the prior variance k(x*, x*) = σ_Q², for either kernel. The
    first query is repeated, so the delta kernel's σ_Q² between equal inputs is checked too."""
    S, A, R, S2, T = problem.arrays()
    X, X_next = np.hstack([S, A]), np.hstack([S2, A])                  # (0, d_s + d_a)
    rng = np.random.default_rng(seed)
    queries = np.round(rng.uniform(-1, 1, (n_query, X.shape[1])), 2)
    X_query = np.vstack([queries, queries[:1]])
    lengthscales = problem.lengthscales if kernel == "rbf" else ()
    mean, cov = call_gp(impl, (X, X_next, R, T), X_query, kernel=kernel, lengthscales=lengthscales,
                        variance=variance, gamma=problem.gamma, mu_q=mu_q, sigma_r2=sigma_r2)
    m = len(X_query)
    prior_cov = (rbf(X_query, X_query, problem.lengthscales, variance) if kernel == "rbf"
                 else delta(X_query, X_query, variance))
    assert_close(f"Eq. 3 posterior mean on an empty dataset ({kernel} kernel)", mean, np.full(m, mu_q),
                 rtol=EXACT_RTOL, atol=EXACT_ATOL * (1 + abs(mu_q)), expected_from="the prior mean μ_Q")
    cov = np.asarray(cov, dtype=float)
    if cov.shape == (m, m):                                # a wrong shape is reported by the last check
        assert_close(f"Eq. 3 posterior variance on an empty dataset ({kernel} kernel)", np.diagonal(cov),
                     np.full(m, variance), rtol=EXACT_RTOL, atol=EXACT_ATOL,
                     expected_from="the prior variance k(x*, x*) = σ_Q²")
    assert_close(f"Eq. 3 posterior covariance on an empty dataset ({kernel} kernel)", cov, prior_cov,
                 rtol=EXACT_RTOL, atol=EXACT_ATOL, expected_from="the prior covariance K_Q = k(x_p, x_q)")


@clause("eq:3", "eq:1")
@given(problem=gp_problems(max_points=4), kernel=st.sampled_from(["rbf", "delta"]), mu_q=MU,
       seed=st.integers(0, 2**16))
def test_prior_moments_match_monte_carlo(problem, kernel, mu_q, seed):
    """m_r, K_R + σ_r²I and K_QR are the moments of Eq. 1's generative model: sample Q from
    the GP prior at every point, form r_i = Q(x_i) - γ_i Q(x'_i) + ε_i, and compare sample
    means and covariances within 5 standard errors."""
    S, A, _R, S2, T = problem.arrays()
    rng = np.random.default_rng(seed)
    X = np.hstack([S, A])
    # reuse data points as next points sometimes, so coinciding inputs (and delta-kernel mass) occur
    X_next = np.where(rng.random((len(X), 1)) < 0.3, X[rng.integers(0, len(X), len(X))],
                      np.hstack([S2, np.round(rng.uniform(-1, 1, A.shape), 2)]))
    X_query = X[:1].copy()
    k = (gp.Kernel("rbf", problem.lengthscales) if kernel == "rbf" else gp.Kernel("delta"))
    gammas = np.where(T, 0.0, problem.gamma)
    sigma_r2 = 0.1
    P, inverse = np.unique(np.vstack([X, X_next, X_query]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    K = (rbf(P, P, problem.lengthscales) if kernel == "rbf" else delta(P, P))
    Q = rng.multivariate_normal(mu_q * np.ones(len(P)), K, size=MC_SAMPLES, method="eigh")
    n = len(X)
    r = Q[:, inverse[:n]] - gammas * Q[:, inverse[n:2 * n]] + np.sqrt(sigma_r2) * rng.standard_normal((MC_SAMPLES, n))
    q_query = Q[:, inverse[2 * n:]]

    m_r = gp.reward_prior_mean(gammas, mu_q)
    K_R = gp.reward_covariance(k, X, X_next, gammas) + sigma_r2 * np.eye(n)
    K_QR = gp.cross_covariance(k, X, X_next, gammas, X_query)
    var_r = np.diag(K_R)
    assert np.all(np.abs(r.mean(0) - m_r) <= MC_SIGMAS * np.sqrt(var_r / MC_SAMPLES) + 1e-12)
    # standard error of a sample covariance of jointly Gaussian variables: √((σ_ii σ_jj + σ_ij²)/n)
    emp = np.cov(r, rowvar=False).reshape(n, n)
    se = np.sqrt((np.outer(var_r, var_r) + K_R**2) / MC_SAMPLES)
    assert np.all(np.abs(emp - K_R) <= MC_SIGMAS * se)
    emp_qr = ((r - r.mean(0)).T @ (q_query - q_query.mean(0))) / (MC_SAMPLES - 1)
    var_q = k.variance
    se_qr = np.sqrt((var_r[:, None] * var_q + K_QR**2) / MC_SAMPLES)
    assert np.all(np.abs(emp_qr - K_QR) <= MC_SIGMAS * se_qr)


# ------------------------------------------------------------------------ Eq. 2

@clause("eq:2", needs=("gp_posterior",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(), mu_q=MU, seed=st.integers(0, 2**16))
def test_posterior_mean_of_j(impl, problem, mu_q, seed):
    check_posterior_mean_of_j(impl, problem, mu_q, seed)


@check
def check_posterior_mean_of_j(impl, problem, mu_q, seed):
    """Eq. 2: the posterior mean of J(π) = (1/|D|) Σ_{s∈D} Q^π(s, π(s)) is the dataset average
    of posterior means -- checked against the average of J over posterior samples -- and, as
    λ → 0 with every (s, π(s)) identified by the data, it tends to the true J(π)."""
    d = problem.dataset
    x, x_next, _ = problem.gp_inputs()
    x_query = np.stack([d.s, problem.pi[d.s]], axis=1).astype(float)
    mean, cov = call_gp(impl, (x, x_next, d.r, d.done), x_query, kernel="delta", lengthscales=(), variance=1.0,
                        gamma=problem.gamma, mu_q=mu_q, sigma_r2=0.1)
    j_hat = gp.objective_estimate(mean)
    rng = np.random.default_rng(seed)
    samples = rng.multivariate_normal(mean, cov, size=MC_SAMPLES, method="eigh").mean(axis=1)
    se = np.sqrt(max(np.ones(len(mean)) @ cov @ np.ones(len(mean)) / len(mean) ** 2, 0.0) / MC_SAMPLES)
    assert_close("Eq. 2 posterior mean of J (dataset average of posterior means)", j_hat, samples.mean(),
                 atol=MC_SIGMAS * se + 1e-12, expected_from=f"the mean of J over {MC_SAMPLES} posterior samples")

    known = identified_by_rollout(problem)
    if known[d.s, problem.pi[d.s]].all():
        q_true = policy_evaluation(problem.mdp, problem.policy)
        mean0, _ = call_gp(impl, (x, x_next, d.r, d.done), x_query, kernel="delta", lengthscales=(),
                           variance=1.0, gamma=problem.gamma, mu_q=mu_q, sigma_r2=LIMIT_LAMBDA)
        j_true = np.mean(q_true[d.s, problem.pi[d.s]])
        assert_close("Eq. 2 J(π) as λ → 0 with every (s, π(s)) identified", gp.objective_estimate(mean0), j_true,
                     atol=LIMIT_RTOL * (1 + abs(mu_q) + np.abs(q_true).max()),
                     expected_from="the true J(π) by exact policy evaluation")


# ----------------------------------------------------------------------- Alg. 1

@clause("alg:1", needs=("alg1_objective",))
@given(problem=gp_problems(), data=st.data(), mu_q=MU, sigma_r2=SIGMA_R2)
def test_alg1_objective_and_stop_gradient(impl, problem, data, mu_q, sigma_r2):
    params = data.draw(tanh_actor_params(len(problem.states[0]), len(problem.actions[0])), label="params")
    check_alg1_objective_and_stop_gradient(impl, problem, params, mu_q, sigma_r2)


@check
def check_alg1_objective_and_stop_gradient(impl, problem, params, mu_q, sigma_r2):
    """Alg. 1: J(θ) is the dataset mean of the Eq. 3 posterior mean at (s, π_θ(s)), and ∇_θ J
    treats the next-state terms Q(s', π_θ(s')) as stop-gradients (App. D): it equals central
    finite differences of J with the next-state actions frozen at the current θ."""
    S, A, R, S2, T = problem.arrays()
    gammas = np.where(T, 0.0, problem.gamma)
    ell = problem.lengthscales
    J, grads = impl.alg1_objective(params, S, A, R, S2, T, lengthscales=ell, kernel_variance=1.0,
                                   gamma=problem.gamma, mu_q=mu_q, sigma_r2=sigma_r2)
    X, X_next_frozen = np.hstack([S, A]), np.hstack([S2, np.tanh(S2 @ params["W"] + params["b"])])
    k = lambda X1, X2: rbf(X1, X2, ell)  # noqa: E731

    def j_frozen(p):
        X_query = np.hstack([S, np.tanh(S @ p["W"] + p["b"])])
        mean, _ = condition_jointly(k, X, X_next_frozen, R, gammas, X_query, mu_q, sigma_r2)
        return mean.mean()

    assert_close("Alg. 1 objective J(θ)", J, j_frozen(params), rtol=1e-7, atol=1e-7 * (1 + abs(mu_q)),
                 expected_from="the mean of the Eq. 3 posterior mean at (s, π_θ(s))")
    for name in ("W", "b"):
        fd = np.zeros_like(params[name])
        for idx in np.ndindex(fd.shape):
            plus = {key: v.copy() for key, v in params.items()}
            minus = {key: v.copy() for key, v in params.items()}
            plus[name][idx] += FD_STEP
            minus[name][idx] -= FD_STEP
            fd[idx] = (j_frozen(plus) - j_frozen(minus)) / (2 * FD_STEP)
        scale = 1e-6 * (1 + np.abs(fd).max())
        assert_close(f"Alg. 1 gradient ∂J/∂{name}", np.asarray(grads[name]).reshape(fd.shape), fd, rtol=FD_RTOL,
                     atol=scale, expected_from="central finite differences with π_θ(s') frozen (App. D)")


@clause("eq:3", needs=("gp_posterior",), smallest_lambda=1e-300)
@settings(max_examples=3)
@given(shift=st.sampled_from([0.0, 0.25, 0.75]), sigma_r2=st.sampled_from([1e-300, 1e-200]))
def test_repeated_transitions_with_vanishing_noise(impl, shift, sigma_r2):
    check_repeated_transitions_with_vanishing_noise(impl, shift, sigma_r2)


@check
def check_repeated_transitions_with_vanishing_noise(impl, shift, sigma_r2):
    """RBF kernel, σ_r² ≈ 0, every transition observed twice, the copies' rewards ±shift apart:
    K_R + σ_r²I is singular to rounding, yet Eq. 3 is well defined -- as σ_r² → 0 it is the
    posterior of the distinct transitions with their mean rewards, whose K_R is positive definite
    and is solved here by a plain Cholesky factorisation. Not NaN, not a LinAlgError."""
    X = np.array([[0.1, -0.4], [0.6, 0.3], [-0.5, 0.8]])
    X_next = np.array([[0.2, 0.5], [-0.3, -0.1], [0.4, -0.7]])
    gammas = np.array([0.9, 0.9, 0.0])
    rewards = np.array([1.0, -0.5, 0.25])
    k = gp.Kernel("rbf", (0.5, 0.5), 1.0)
    twice = (np.vstack([X, X]), np.vstack([X_next, X_next]), np.concatenate([rewards - shift, rewards + shift]),
             np.array([False, False, True] * 2))
    mean, cov = call_gp(impl, twice, X, kernel="rbf", lengthscales=(0.5, 0.5), variance=1.0, gamma=0.9,
                        mu_q=0.3, sigma_r2=sigma_r2)
    K_R = gp.reward_covariance(k, X, X_next, gammas)
    K_QR = gp.cross_covariance(k, X, X_next, gammas, X)
    factor = scipy.linalg.cho_factor(K_R)
    expected_mean = 0.3 + K_QR.T @ scipy.linalg.cho_solve(factor, rewards - (1 - gammas) * 0.3)
    expected_cov = gp.kernel_matrix(k, X, X) - K_QR.T @ scipy.linalg.cho_solve(factor, K_QR)
    assert_close(f"Eq. 3 mean with repeated transitions, σ_r² = {sigma_r2:g}", mean, expected_mean, rtol=1e-7,
                 atol=1e-7, expected_from="the distinct transitions with mean rewards (Cholesky, σ_r² → 0)")
    assert_close(f"Eq. 3 covariance with repeated transitions, σ_r² = {sigma_r2:g}", cov, expected_cov, atol=1e-7,
                 expected_from="the distinct transitions (Cholesky, σ_r² → 0)")


@clause("eq:3", needs=("gp_posterior",), smallest_lambda=1e-300)
@settings(max_examples=2)
@given(gap=st.sampled_from([1e-9, 1e-10]))
def test_near_duplicate_inputs_with_vanishing_noise_name_sigma_r2(impl, gap):
    check_near_duplicate_inputs_with_vanishing_noise_name_sigma_r2(impl, gap)


@check
def check_near_duplicate_inputs_with_vanishing_noise_name_sigma_r2(impl, gap):
    """Two transitions ``gap`` apart with different rewards and σ_r² = 1e-300: K_R's smallest
    eigenvalue (~gap²) is below rounding in a direction the query values depend on, so no
    accurate answer exists; the implementation must say so with a ValueError naming sigma_r2
    (not NaN, not a bare LinAlgError)."""
    X = np.array([[0.1, 0.2], [0.1 + gap, 0.2], [0.3, 0.4]])
    X_next = np.array([[0.2, 0.1], [0.2, 0.1], [0.5, 0.5]])
    try:
        result = call_gp(impl, (X, X_next, np.array([1.0, 0.5, 0.2]), np.zeros(3, bool)), X, kernel="rbf",
                         lengthscales=(0.5, 0.5), variance=1.0, gamma=0.9, mu_q=0.0, sigma_r2=1e-300)
    except ValueError as err:
        assert_holds("the error names sigma_r2", "sigma_r2" in str(err), f"the ValueError says: {err}")
        return
    assert_holds("a ValueError naming sigma_r2", False,
                 f"returned a result (mean {np.asarray(result[0])}) where no accurate answer exists")
