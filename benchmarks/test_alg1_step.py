"""One Alg. 1 step (K_R, one Cholesky factorisation, the posterior mean at every dataset state,
∇θJ, one Adam update) for N = 100, 400, 1600, 6400 transitions, in torch and jax.

    nox -s bench        (or: pytest benchmarks --benchmark-only --benchmark-json=FILE)

nox runs it pinned to one core (``python -m benchmarks.pinned --core C -- pytest ...``): one thread
per framework is then one core, XLA's included. ``CVP_BENCH_ALG1_SIZES`` (e.g. "100,400", the
smoke run's) picks the N.

Data: N mountain-car transitions from uniformly drawn states and actions (the step costs
depend on N only). Speed is reported as ratios measured in this process: the scaling
exponent d log t / d log N between consecutive N (benchmarks/report.py), never as timed
assertions.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from impls.common.actors import mlp_init

SIZES = [int(n) for n in os.environ.get("CVP_BENCH_ALG1_SIZES", "100,400,1600,6400").split(",")]
LENGTHSCALES = (0.02, 0.008, 0.5)


def mountain_car_transitions(n: int, seed: int = 0):
    from impls.envs import mountain_car as mc

    rng = np.random.default_rng(seed)
    S = np.stack([rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)], axis=1)
    A = rng.uniform(-1, 1, (n, 1))
    S2, R, T = mc.step_dynamics(S, A)
    return S, A, R, S2, T


def _rounds(n: int) -> int:
    return {100: 20, 400: 10, 1600: 3, 6400: 1}.get(n, 1)


@pytest.mark.parametrize("n", SIZES)
def test_torch_alg1_step(benchmark, n):
    torch = pytest.importorskip("torch")
    from impls.torch_impl import alg1

    S, A, R, S2, T = mountain_car_transitions(n)
    config = alg1.Alg1Config(lengthscales=LENGTHSCALES, gamma=0.99)
    actor = alg1.MLPActor(mlp_init(np.random.default_rng(0), (2, 256, 256, 1)))
    tensors = alg1._dataset(S, A, R, S2, T, config.gamma)
    objective = alg1.make_objective(actor, *tensors, config)
    opt = torch.optim.Adam(actor.parameters(), lr=config.lr, maximize=True)

    def step():
        opt.zero_grad(set_to_none=True)
        J = objective()
        J.backward()
        opt.step()
        return float(J.detach())

    benchmark.extra_info.update(framework="torch", n=n)
    J = benchmark.pedantic(step, rounds=_rounds(n), iterations=1, warmup_rounds=1)
    assert np.isfinite(J)


@pytest.mark.parametrize("n", SIZES)
def test_jax_alg1_step(benchmark, n):
    pytest.importorskip("jax")
    from impls.jax_impl import alg1

    S, A, R, S2, T = mountain_car_transitions(n)
    config = alg1.Alg1Config(lengthscales=LENGTHSCALES, gamma=0.99)
    data, hyper, _, _ = alg1._prepare(S, A, R, S2, T, config)
    params = alg1._to_jax(mlp_init(np.random.default_rng(0), (2, 256, 256, 1)))
    opt_state = alg1.adam_init(params)
    pre = alg1._precompute_jit(data, hyper)
    state = {"params": params, "opt": opt_state}

    def step():
        p, o, js = alg1._train_chunk(state["params"], state["opt"], pre, hyper, n_steps=1)
        js.block_until_ready()
        state.update(params=p, opt=o)
        return float(js[0])

    benchmark.extra_info.update(framework="jax", n=n)
    J = benchmark.pedantic(step, rounds=_rounds(n), iterations=1, warmup_rounds=1)  # warm-up compiles
    assert np.isfinite(J)
