"""Alg. 2 with a target network (clause ``alg:2-target``): the fixed point of semi-gradient TD on
Eq. 8, ``reference.losses.semi_gradient_fixed_point``, against independent computations -- the
linear system in exact rational arithmetic, fitted-Q iteration (a hard target update, each step's
critic solved entry by entry), gradient steps with a Polyak-averaged target (Alg. 2's update on a
table), and Eq. 8's minimiser where nothing bootstraps."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from reference import losses
from spec_tests import exact
from spec_tests.checks import assert_close, check
from spec_tests.marks import clause
from spec_tests.strategies import pseudo_tables, tabular_problems
from spec_tests.tolerances import EXACT_ATOL, EXACT_RTOL

MU = st.floats(-5, 5).map(lambda v: round(v, 2))
ALPHAS = st.sampled_from([0.0, 0.1, 1.0, 10.0])
#: the iterations below stop once a step moves no entry by more than this
STEP_TOL = 1e-13


def _fixed_point(problem, p, alpha, mu_q):
    return losses.semi_gradient_fixed_point(problem.dataset, problem.policy, problem.gamma, p, alpha, mu_q)


def _entries(problem):
    """x_i, x'_i (flat indices of (s_i, a_i) and (s'_i, π(s'_i))), γ_i and r_i, from the transitions."""
    d, pi = problem.dataset, np.asarray(problem.policy)
    s, a, s2 = np.asarray(d.states), np.asarray(d.actions), np.asarray(d.next_states)
    gam = np.where(np.asarray(d.terminals, dtype=bool), 0.0, problem.gamma)
    return s * d.n_actions + a, s2 * d.n_actions + pi[s2], gam, np.asarray(d.rewards, dtype=float)


@clause("alg:2-target")
@given(problem=tabular_problems(), alpha=ALPHAS, mu_q=MU, data=st.data())
def test_fixed_point_solves_the_semi_gradient_system_exactly(problem, alpha, mu_q, data):
    d = problem.dataset
    p = data.draw(pseudo_tables(d.n_states, d.n_actions), label="p_pseudo")
    want = exact.semi_gradient_fixed_point(d.s, d.a, d.r, d.s_next, d.done, problem.pi, p.ravel(),
                                           n_states=d.n_states, n_actions=d.n_actions, gamma=problem.gamma,
                                           alpha=alpha, mu_q=mu_q)
    assert_close("semi-gradient fixed point", _fixed_point(problem, p, alpha, mu_q).ravel(), want,
                 rtol=EXACT_RTOL, atol=EXACT_ATOL * (1 + abs(mu_q)),
                 expected_from="(EᵀΦ + αP)Q = Eᵀr + αPμ_Q on the entries with data or pseudo mass, μ_Q elsewhere, "
                               "in exact rational arithmetic")


@check
def check_fitted_q_iteration_reaches_the_fixed_point(problem, p, alpha, mu_q):
    """Hard target updates: Q_{k+1} = argmin_Q Σ_D (Q(x_i) - r_i - γ_i Q_k(x'_i))² + α Σ p (Q - μ_Q)²,
    entry by entry (n_x Q = Σ_{i: x_i = x} (r_i + γ_i Q_k(x'_i)) + α p_x μ_Q over n_x + α p_x), from
    Q ≡ μ_Q; a γ-contraction, so it converges."""
    x, x2, gam, r = _entries(problem)
    w = alpha * np.ravel(p)
    counts = np.bincount(x, minlength=w.size).astype(float)
    seen = (counts > 0) | (w > 0)
    q = np.full(w.size, float(mu_q))
    for _ in range(100_000):
        target = np.bincount(x, weights=r + gam * q[x2], minlength=w.size) + w * mu_q
        new = np.where(seen, target / np.where(seen, counts + w, 1.0), q)
        step, q = np.max(np.abs(new - q), initial=0.0), new
        if step <= STEP_TOL * (1 + np.max(np.abs(q))):
            break
    assert_close("fitted-Q iteration's table", _fixed_point(problem, p, alpha, mu_q).ravel(), q,
                 rtol=1e-9, atol=1e-9 * (1 + abs(mu_q)),
                 expected_from="fitted-Q iteration with a hard target update from Q ≡ μ_Q, iterated to a step "
                               f"below {STEP_TOL:g}")


@clause("alg:2-target")
@given(problem=tabular_problems(), alpha=ALPHAS, mu_q=MU, data=st.data())
def test_fitted_q_iteration_reaches_the_fixed_point(problem, alpha, mu_q, data):
    d = problem.dataset
    check_fitted_q_iteration_reaches_the_fixed_point(problem, data.draw(pseudo_tables(d.n_states, d.n_actions)),
                                                     alpha, mu_q)


@clause("alg:2-target")
@given(problem=tabular_problems(max_states=3, max_actions=2, max_transitions=6), alpha=st.sampled_from([0.1, 1.0]),
       mu_q=MU, tau=st.sampled_from([0.05, 0.5]), data=st.data())
def test_gradient_steps_with_a_polyak_target_reach_the_fixed_point(problem, alpha, mu_q, tau, data):
    """Alg. 2's update on a table: a gradient step on Eq. 8 with the bootstrap from the target table,
    then the target's Polyak average Q̄ ← (1 - τ)Q̄ + τQ, from Q = Q̄ ≡ μ_Q."""
    d = problem.dataset
    p = data.draw(pseudo_tables(d.n_states, d.n_actions), label="p_pseudo")
    x, x2, gam, r = _entries(problem)
    w = alpha * np.ravel(p)
    counts = np.bincount(x, minlength=w.size).astype(float)
    lr = 0.5 / max(1.0, float(np.max(counts + w)))           # stable: below 1 / the largest curvature
    q = np.full(w.size, float(mu_q))
    q_bar = q.copy()
    for _ in range(400_000):
        td = q[x] - r - gam * q_bar[x2]
        grad = 2 * np.bincount(x, weights=td, minlength=w.size) + 2 * w * (q - mu_q)
        q = q - lr * grad
        q_bar_new = (1 - tau) * q_bar + tau * q
        step, q_bar = np.max(np.abs(q_bar_new - q_bar), initial=0.0), q_bar_new
        if step <= STEP_TOL * (1 + np.max(np.abs(q))) and np.max(np.abs(grad), initial=0.0) <= 1e-10:
            break
    assert_close("the critic after gradient steps with a Polyak target", q, _fixed_point(problem, p, alpha, mu_q).ravel(),
                 rtol=1e-7, atol=1e-7 * (1 + abs(mu_q)),
                 expected_from="the semi-gradient fixed point (reference.losses.semi_gradient_fixed_point)")


@clause("alg:2-target")
@given(problem=tabular_problems(gammas=st.just(0.0)), alpha=ALPHAS, mu_q=MU, data=st.data())
def test_without_bootstrapping_it_is_eq8s_minimiser(problem, alpha, mu_q, data):
    d = problem.dataset
    p = data.draw(pseudo_tables(d.n_states, d.n_actions), label="p_pseudo")
    want = exact.eq8_nearest_minimiser(d.s, d.a, d.r, d.s_next, d.done, problem.pi, p.ravel(), n_states=d.n_states,
                                       n_actions=d.n_actions, gamma=0.0, alpha=alpha, mu_q=mu_q)
    assert_close("semi-gradient fixed point at γ = 0", _fixed_point(problem, p, alpha, mu_q).ravel(), want,
                 rtol=EXACT_RTOL, atol=EXACT_ATOL * (1 + abs(mu_q)),
                 expected_from="Eq. 8's minimiser nearest μ_Q (exact): with no bootstrap the semi-gradient is the gradient")
