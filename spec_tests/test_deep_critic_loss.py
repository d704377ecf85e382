"""A deep critic loss as the trainers call it (``cvp-audit --critic-loss`` only; ``spec_tests/deep_variants.py``).

* ``alg:2``, the twin stack: the trainers call the loss once on the (2, |B|) stack of both critics;
  each row of the result must be that critic's own 1-D call, under both Bellman reductions.
* ``alg:2-target``, the target-network reading: with the TD target r + γ_i Q̄(s', π(s')) from a
  table held fixed, the loss's gradient is the semi-gradient, written out here term by term, and
  the table where it vanishes with Q̄ = Q (where target-network training stops) is the
  semi-gradient fixed point, here in exact rational arithmetic.

The ``critic_loss`` fixture holds the critic losses under audit (none for a tabular
implementation: these tests are then skipped); each check runs both reductions.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from reference import losses
from spec_tests import exact
from spec_tests.checks import assert_close, check
from spec_tests.deep_variants import REDUCTIONS
from spec_tests.marks import clause
from spec_tests.strategies import pseudo_tables, tabular_problems
from spec_tests.tolerances import EQ8_FIT_ATOL, EXACT_ATOL, EXACT_RTOL

MU = st.floats(-5, 5).map(lambda v: round(v, 2))
ALPHAS = st.sampled_from([0.1, 1.0, 10.0])
ALPHAS_WITH_ZERO = st.sampled_from([0.0, 0.1, 1.0, 10.0])


@clause("alg:2")
@given(batch=st.integers(1, 6), n=st.integers(1, 3), alpha=ALPHAS, mu_q=MU, seed=st.integers(0, 2**16))
def test_twin_stack_is_row_by_row(critic_loss, batch, n, alpha, mu_q, seed):
    rng = np.random.default_rng(seed)
    q_pred, td_target = rng.normal(size=(2, batch)).round(3), rng.normal(size=(2, batch)).round(3)
    q_pseudo = rng.normal(size=(2, 2 * batch * n)).round(3)
    check_twin_stack_is_row_by_row(critic_loss, q_pred, td_target, q_pseudo, alpha, mu_q, n)


@check
def check_twin_stack_is_row_by_row(impl, q_pred, td_target, q_pseudo, alpha, mu_q, n_samples):
    """The loss on a (2, |B|) stack of twin critics (leading axes broadcast, the last axis the batch or
    the pseudo pairs): row i of each term equals the loss on row i alone, with either reduction -- a
    loss that reads |B| from the leading axis gets 2 there."""
    for reduction in REDUCTIONS:
        kw = dict(alpha=alpha, mu_q=mu_q, n_samples=n_samples, bellman_reduction=reduction)
        stacked = impl.loss_terms(q_pred, td_target, q_pseudo, **kw)
        rows = [impl.loss_terms(q_pred[i], td_target[i], q_pseudo[i], **kw) for i in range(len(q_pred))]
        for k, term in enumerate(("Bellman term", "prior term")):
            assert_close(f"{term} of the loss on the (2, |B|) twin stack, bellman_reduction {reduction!r}",
                         stacked[k], [float(r[k]) for r in rows], rtol=EXACT_RTOL, atol=EXACT_ATOL,
                         expected_from="the loss on each critic's row alone (1-D calls)")


@clause("alg:2-target")
@given(problem=tabular_problems(), alpha=ALPHAS, mu_q=MU, n=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_target_held_fixed_gives_the_semi_gradient(critic_loss, problem, alpha, mu_q, n, seed):
    check_target_held_fixed_gives_the_semi_gradient(critic_loss, problem, alpha, mu_q, n, seed)


@check
def check_target_held_fixed_gives_the_semi_gradient(impl, problem, alpha, mu_q, n, seed):
    """With the TD target from a table Q̄ held fixed (target-network training), the loss is
    Σ_B (Q(s,a) - r - γ_i Q̄(s', π(s')))² + α/(|B|n) Σ (Q(s_p, a_p) - μ_Q)² and its gradient in Q the
    semi-gradient 2 Σ_B δ_i e_(s_i, a_i) + 2α/(|B|n) Σ (Q(s_p, a_p) - μ_Q) e_(s_p, a_p), both reductions
    on the "sum" scale; Q̄ ≠ Q here, so a target read from the wrong table shows."""
    d = problem.dataset
    rng = np.random.default_rng(seed)
    q, q_bar = rng.normal(size=(d.n_states, d.n_actions)), rng.normal(size=(d.n_states, d.n_actions))
    pseudo_states = np.repeat(losses.alg2_pseudo_states(d.s, d.s_next), n)
    pseudo_actions = rng.integers(0, d.n_actions, len(pseudo_states))
    expected_value, expected_grad = 0.0, np.zeros_like(q)
    for s, a, r, s2, done in zip(d.states, d.actions, d.rewards, d.next_states, d.terminals):
        td = q[s, a] - r - (0.0 if done else problem.gamma) * q_bar[s2, problem.policy[s2]]
        expected_value += td * td
        expected_grad[s, a] += 2 * td
    weight = alpha / (len(d) * n)
    for s, a in zip(pseudo_states, pseudo_actions):
        expected_value += weight * (q[s, a] - mu_q) ** 2
        expected_grad[s, a] += 2 * weight * (q[s, a] - mu_q)
    for reduction in REDUCTIONS:
        value, grad = impl.with_reduction(reduction).target_network_loss(
            q, q_bar, *problem.data_args(), problem.pi[d.s_next], pseudo_states, pseudo_actions, n_samples=n,
            gamma=problem.gamma, alpha=alpha, mu_q=mu_q)
        assert_close(f"Alg. 2 loss with the target held fixed, bellman_reduction {reduction!r}", value, expected_value,
                     rtol=EXACT_RTOL, atol=EXACT_ATOL, expected_from="the loss against Q̄ written out term by term")
        assert_close(f"semi-gradient ∂L/∂Q with the target held fixed, bellman_reduction {reduction!r}",
                     np.asarray(grad).reshape(q.shape), expected_grad, rtol=EXACT_RTOL,
                     atol=EXACT_ATOL * (1 + np.abs(expected_grad).max()),
                     expected_from="2 Σ_B δ_i e_(s_i,a_i) + 2α/(|B|n) Σ (Q(s_p,a_p) - μ_Q) e_(s_p,a_p), δ_i against Q̄")


@clause("alg:2-target")
@given(problem=tabular_problems(), data=st.data(), alpha=ALPHAS_WITH_ZERO, mu_q=MU)
def test_target_network_training_stops_at_the_semi_gradient_fixed_point(critic_loss, problem, data, alpha, mu_q):
    d = problem.dataset
    p = data.draw(pseudo_tables(d.n_states, d.n_actions), label="p_pseudo")
    check_target_network_fixed_point(critic_loss, problem, p, alpha, mu_q)


@check
def check_target_network_fixed_point(impl, problem, p_pseudo, alpha, mu_q):
    """Where the loss's expected gradient with the target held fixed at Q̄ = Q vanishes (pseudo pairs
    from p_pseudo, Eq. 8's α as in fit_tabular_q) is the fixed point of semi-gradient TD,
    (EᵀΦ + αP)Q = Eᵀr + αPμ_Q, μ_Q where nothing moves Q -- what target-network training reaches."""
    d = problem.dataset
    p = np.asarray(p_pseudo, dtype=float)
    want = np.reshape(exact.semi_gradient_fixed_point(d.s, d.a, d.r, d.s_next, d.done, problem.pi, p.ravel(),
                                                      n_states=d.n_states, n_actions=d.n_actions,
                                                      gamma=problem.gamma, alpha=alpha, mu_q=mu_q), p.shape)
    for reduction in REDUCTIONS:
        got = impl.with_reduction(reduction).fit_target_network(*problem.data_args(), problem.pi, p,
                                                                gamma=problem.gamma, alpha=alpha, mu_q=mu_q)
        assert_close(f"the table where target-network training stops, bellman_reduction {reduction!r}",
                     np.asarray(got, dtype=float), want, atol=EQ8_FIT_ATOL * (1 + abs(mu_q)),
                     expected_from="the semi-gradient fixed point (EᵀΦ + αP)Q = Eᵀr + αPμ_Q in exact rational "
                                   "arithmetic")
