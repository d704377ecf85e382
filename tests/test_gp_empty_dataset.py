"""Eq. 3 on an empty dataset is the prior, in every built-in implementation (issue 39, item 4).

With no transitions there is nothing to condition on: the posterior of Q ~ GP(μ_Q, k) (Sec. 5.1)
at the queries is the prior, mean μ_Q and covariance K_Q = k(x_p, x_q) (prior variance
k(x*, x*) = σ_Q²). torch used to raise ``RuntimeError: max(): Expected reduction dim...`` here.
The expected values are written out below from the kernel's definition, not taken from any
implementation.
"""

from __future__ import annotations

import numpy as np
import pytest

from reference.contract import ImplementationNotFound, load_implementation

QUERIES = np.array([[0.1, -0.4, 0.7], [0.6, 0.3, -0.2], [0.1, -0.4, 0.7]])  # first and last equal
LENGTHSCALES = (0.5, 1.0, 2.0)
SIGMA_Q2 = 1.5
MU_Q = -0.7


def _prior_covariance(kernel: str) -> np.ndarray:
    if kernel == "delta":                   # σ_Q² [x = y]: queries 0 and 2 coincide
        return SIGMA_Q2 * np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    cov = np.empty((3, 3))
    for p in range(3):
        for q in range(3):
            z = sum(((QUERIES[p, d] - QUERIES[q, d]) / LENGTHSCALES[d]) ** 2 for d in range(3))
            cov[p, q] = SIGMA_Q2 * np.exp(-0.5 * z)
    return cov


def _impl(name: str):
    try:
        return load_implementation(name)
    except ImplementationNotFound as err:   # torch or jax not installed
        pytest.skip(str(err))


@pytest.mark.parametrize("kernel", ["rbf", "delta"])
@pytest.mark.parametrize("name", ["reference", "torch", "jax"])
def test_empty_dataset_gives_the_prior(name, kernel):
    impl = _impl(name)
    empty = np.zeros((0, 3))
    mean, cov = impl.gp_posterior(empty, empty, np.zeros(0), np.zeros(0, dtype=bool), QUERIES, kernel=kernel,
                                  lengthscales=LENGTHSCALES if kernel == "rbf" else (), kernel_variance=SIGMA_Q2,
                                  gamma=0.9, mu_q=MU_Q, sigma_r2=0.1)
    assert np.shape(mean) == (3,) and np.shape(cov) == (3, 3)
    np.testing.assert_allclose(mean, np.full(3, MU_Q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(cov), np.full(3, SIGMA_Q2), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, _prior_covariance(kernel), rtol=1e-12, atol=1e-12)
