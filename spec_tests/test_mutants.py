"""The suite has teeth: deliberately broken references (mutants) fail named clauses.

Each mutant patches one reference function the way a plausible bug would; the spec tests
listed for it are then run against the patched reference and each must fail. A mutant
that slips past its tests means the suite lost the power to see that bug.
"""

from __future__ import annotations

import contextlib
import inspect
from unittest import mock

import numpy as np
import pytest
from hypothesis import settings
from hypothesis.errors import Unsatisfiable

import reference.gp
import reference.model
import reference.tabular
from reference.impl import IMPLEMENTATION
from spec_tests import test_gp, test_model, test_tabular

_original_posterior_mean = reference.tabular.posterior_mean
_original_phi_row = reference.model.phi_row
_original_discounts = reference.model.discounts
_original_limits_on_partition = reference.tabular._limits_on_partition
_original_limits_on_graph = reference.tabular._limits_on_graph


def flipped_mu_sign(dataset, policy, gamma, mu_q, lam):
    """Eq. 6 with (Φᵀr - λμ): the sign of μ_Q flipped."""
    return _original_posterior_mean(dataset, policy, gamma, -mu_q, lam)


def phi_row_without_gamma(dataset, i, policy, gamma):
    """φ_i with γ dropped: -1 at the successor (0 on a self-loop), as if γ = 1."""
    return _original_phi_row(dataset, i, policy, 1.0)


def reward_covariance_without_cross_term(kernel, X, X_next, gammas):
    """K_R missing its -γ_i k(x'_i, x_j) term."""
    g = np.asarray(gammas, dtype=float)
    k = reference.gp.kernel_matrix
    return k(kernel, X, X) - k(kernel, X, X_next) * g[None, :] + g[:, None] * g[None, :] * k(kernel, X_next, X_next)


def limits_from_graph_at_every_gamma(dataset, policy, gamma):
    """Theorem 1's Q0, Φ⁺r and C from the partition of G_π even at γ = 0 (where App. B
    treats the observed pairs as supported): identical for γ > 0, wrong only at γ = 0."""
    return _original_limits_on_graph(dataset, policy, gamma)


def discounts_ignoring_terminals(terminals, gamma):
    """γ_i = γ even into terminal states (bootstrapping through the end of an episode)."""
    return np.full(np.shape(terminals), float(gamma))


_original_bellman_residuals = reference.model.bellman_residuals


def residuals_with_source_action(q, dataset, policy, gamma):
    """ε_i = r_i - (Q(s_i, a_i) - γ_i Q(s'_i, π(s_i))): the next state's action taken from the
    source state, right only where π(s'_i) = π(s_i)."""
    q = np.reshape(q, (dataset.n_states, dataset.n_actions))
    pi = np.asarray(policy, dtype=int)
    gammas = reference.model.discounts(dataset.done, gamma)
    return dataset.r - (q[dataset.s, dataset.a] - gammas * q[dataset.s_next, pi[dataset.s]])


def posterior_mean_prior_on_single_state(dataset, policy, gamma, mu_q, lam):
    """Eq. 6, except on a single-state MDP, where it returns the prior mean μ_Q."""
    if dataset.n_states == 1:
        return np.full((1, dataset.n_actions), float(mu_q))
    return _original_posterior_mean(dataset, policy, gamma, mu_q, lam)


#: mutant id -> (module, function it replaces, the broken replacement, spec tests that must fail)
MUTANTS = {
    "eq6-mu-sign": (reference.tabular, "posterior_mean", flipped_mu_sign,
                    [test_tabular.test_theorem1_unsupported_below_supported,
                     test_tabular.test_lemma4_unsupported_limit,
                     test_tabular.test_eq6_minimises_eq5,
                     test_gp.test_delta_kernel_is_tabular_posterior]),
    "phi-drops-gamma": (reference.model, "phi_row", phi_row_without_gamma,
                        [test_model.test_residuals_are_r_minus_phi_q,
                         test_model.test_true_q_satisfies_eq1_without_noise,
                         test_tabular.test_lemma3_supported_limit_is_ground_truth,
                         test_tabular.test_corollary2_wide_prior_recovers_identified_values]),
    "kr-drops-cross-term": (reference.gp, "reward_covariance", reward_covariance_without_cross_term,
                            [test_gp.test_delta_kernel_is_tabular_posterior,
                             test_gp.test_rbf_posterior_is_joint_gaussian_conditioning,
                             test_gp.test_prior_moments_match_monte_carlo]),
    "mu0-graph-at-gamma0": (reference.tabular, "_limits_on_partition", limits_from_graph_at_every_gamma,
                            [test_tabular.test_theorem1_unsupported_below_supported,
                             test_tabular.test_eq7_gaps_exceed_delta_below_mu0,
                             test_tabular.test_theorem1_at_gamma0_two_states]),
    "next-action-from-source": (reference.model, "bellman_residuals", residuals_with_source_action,
                                [test_model.test_residuals_are_r_minus_phi_q]),
    "eq6-single-state-prior": (reference.tabular, "posterior_mean", posterior_mean_prior_on_single_state,
                               [test_tabular.test_eq6_minimises_eq5, test_tabular.test_eq6_is_accurate_at_every_lambda]),
    "terminal-as-nonterminal": (reference.model, "discounts", discounts_ignoring_terminals,
                                [test_model.test_true_q_satisfies_eq1_without_noise,
                                 test_tabular.test_lemma3_supported_limit_is_ground_truth,
                                 test_tabular.test_corollary2_wide_prior_recovers_identified_values]),
}


def _clauses(test_fn) -> tuple[str, ...]:
    return tuple(cid for mark in test_fn.pytestmark if mark.name == "clause" for cid in mark.args)


@contextlib.contextmanager
def applied(mutant_id):
    module, name, replacement, _ = MUTANTS[mutant_id]
    with mock.patch.object(module, name, replacement):
        yield


@contextlib.contextmanager
def failing_fast(test_fn):
    """Run a Hypothesis test without shrinking: the question here is only whether it fails.

    Hypothesis fixes a test's settings when @given decorates it and reads them from this
    attribute at call time, so swapping it is the one way to change them for one call.
    """
    if not hasattr(test_fn, "_hypothesis_internal_use_settings"):  # a plain example test
        yield
        return
    baked = test_fn._hypothesis_internal_use_settings
    test_fn._hypothesis_internal_use_settings = settings.get_profile("mutant")
    try:
        yield
    finally:
        test_fn._hypothesis_internal_use_settings = baked


def _accepts_impl(test_fn) -> bool:
    return "impl" in inspect.signature(test_fn).parameters


@pytest.mark.suite
@pytest.mark.parametrize("mutant_id", sorted(MUTANTS))
def test_mutant_is_caught(mutant_id, record_property):
    _, _, _, catchers = MUTANTS[mutant_id]
    escaped, caught = [], []
    with applied(mutant_id):
        for test_fn in catchers:
            try:
                with failing_fast(test_fn):
                    test_fn(impl=IMPLEMENTATION) if _accepts_impl(test_fn) else test_fn()
            except Unsatisfiable:
                pass  # found no valid example: that is not catching the mutant
            except Exception as failure:  # noqa: BLE001 -- an assertion or a crash (e.g. a non-PD K_R)
                caught.append(f"{test_fn.__name__} [{', '.join(_clauses(test_fn))}]: {type(failure).__name__}")
                continue
            escaped.append(f"{test_fn.__name__} ({', '.join(_clauses(test_fn))})")
    record_property("caught_by", caught)
    assert not escaped, f"mutant {mutant_id} passed: {escaped}"


@pytest.mark.suite
def test_mutants_leave_the_reference_intact():
    """After the mutants, the reference is the original again (the patches are undone)."""
    for mutant_id in MUTANTS:
        with applied(mutant_id):
            pass
    assert reference.tabular.posterior_mean is _original_posterior_mean
    assert reference.model.phi_row is _original_phi_row
    assert reference.model.discounts is _original_discounts
    assert reference.tabular._limits_on_partition is _original_limits_on_partition
    assert reference.model.bellman_residuals is _original_bellman_residuals

