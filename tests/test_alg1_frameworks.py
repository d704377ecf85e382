"""Alg. 1 training in torch and jax: the same data and initial actor give the same run.

A short run (20 Adam steps, float64) on mountain-car expert data: J step by step, the
learned actor, and the posterior at the dataset states agree to rounding. Over hundreds of
steps the runs drift apart slowly (reports/gp/README.md measures that); 20 steps stay exact.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("jax")

from impls.common.actors import mlp_actor_numpy, mlp_init
from impls.data.gp_datasets import mountain_car_expert_dataset
from impls.jax_impl import alg1 as jax_alg1
from impls.torch_impl import alg1 as torch_alg1
from reference import gp


@pytest.fixture(scope="module")
def data():
    d = mountain_car_expert_dataset(2, seed=3, expert="proportional")
    centre, half = np.array([-0.3, 0.0]), np.array([0.9, 0.07])
    S, A, R, S2, T = d.arrays()
    return (S - centre) / half, A, R, (S2 - centre) / half, T, (0.02 / 0.9, 0.008 / 0.07, 0.5)


def _run(module, data, steps=20):
    S, A, R, S2, T, ell = data
    config = module.Alg1Config(lengthscales=ell, gamma=0.99, steps=steps, hidden=(32, 32))
    init = mlp_init(np.random.default_rng(7), (2, 32, 32, 1))
    return module.train_alg1(S, A, R, S2, T, config, init_params=init), config


def test_torch_and_jax_train_identically(data):
    (t, cfg_t), (j, _) = _run(torch_alg1, data), _run(jax_alg1, data)
    np.testing.assert_allclose(t.objective_history, j.objective_history, rtol=1e-9, atol=1e-12)
    for (Wt, bt), (Wj, bj) in zip(t.params, j.params):
        np.testing.assert_allclose(Wt, Wj, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(bt, bj, rtol=1e-7, atol=1e-10)
    S, A, R, S2, T, _ = data
    mt, st = torch_alg1.posterior_mean_std(t.params, S, A, R, S2, T, S, None, cfg_t)
    mj, sj = jax_alg1.posterior_mean_std(t.params, S, A, R, S2, T, S, None, cfg_t)
    np.testing.assert_allclose(mt, mj, atol=1e-9)
    np.testing.assert_allclose(st, sj, atol=1e-9)


def test_posterior_matches_reference_eq3(data):
    """The trained actor's posterior (torch) equals the reference's Eq. 3 at the same inputs."""
    t, cfg = _run(torch_alg1, data, steps=5)
    S, A, R, S2, T, ell = data
    X = np.hstack([S, A])
    X_next = np.hstack([S2, mlp_actor_numpy(t.params, S2)])
    Xq = np.hstack([S, mlp_actor_numpy(t.params, S)])
    mean, cov = gp.posterior(gp.Kernel("rbf", ell, 1.0), X, X_next, R, np.where(T > 0, 0.0, 0.99), Xq, 0.0, 1e-5)
    m, s = torch_alg1.posterior_mean_std(t.params, S, A, R, S2, T, S, None, cfg)
    np.testing.assert_allclose(m, mean, atol=1e-8)
    np.testing.assert_allclose(s, np.sqrt(np.clip(np.diag(cov), 0, None)), atol=1e-6)
