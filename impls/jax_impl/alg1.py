"""Alg. 1 with App. D's deep actor: exact GP inference CVP, the whole update loop in XLA.

Each step (Alg. 1, App. D):

1. x'_i = (s'_i, π_θ(s'_i)) with π_θ(s'_i) a stop-gradient (App. D, like a target network);
2. K_R + σ_r²I from the RBF prior N(μ_Q, k), one Cholesky factorisation (Eq. 3);
3. Q̂(s_j, π_θ(s_j)) = μ_Q + K_QRᵀ (K_R + σ_r²I)⁻¹ (r − m_r) at every dataset source state;
4. J(θ) = mean_j Q̂(s_j, π_θ(s_j)) (Eq. 2), and one Adam ascent step on J.

The RBF kernel is a product over dimensions (Sec. 5.1: k = σ_Q² k_s k_a), and the states
and dataset actions never change, so σ_Q² k_s(S, S), σ_Q² k_s(S, S'), σ_Q² k_s(S', S') and
k(X, X) are computed once (``_precompute``); a step recomputes only the action factors
that involve π_θ(s') and π_θ(s) (``_objective``; ``core.alg1_objective`` is the same J
written directly from Eq. 3, and the two agree to rounding).

In the purejaxrl style the steps run as a ``jax.lax.scan`` inside one jitted function, in
chunks of ``_CHUNK`` steps so that ``progress`` can be called between chunks (a chunk
compiles once per data shape and is reused). Adam is written out below (optax is not a
dependency); it matches ``torch.optim.Adam`` with its defaults, step for step, on −J.

Threads: jaxlib's CPU Cholesky calls SciPy's bundled OpenBLAS, whose worker threads spin
while XLA's own thread pool runs; on a small CPU machine with other load this made a step
5–10x slower (N = 1600, 2 cores). Set OPENBLAS_NUM_THREADS=1 before Python starts there.

    result = train_alg1(S, A, r, S2, done, Alg1Config(lengthscales=(0.02, 0.008, 0.5), gamma=0.99))
    mean, std = posterior_mean_std(result.params, S, A, r, S2, done, grid_states, None, config)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_factor, cho_solve

from impls.common.actors import mlp_init
from impls.jax_impl import core

_CHUNK = 50           # scan steps per jitted call (progress is reported between chunks)
_QUERY_CHUNK = 2048   # query points per posterior evaluation (40,000 queries x N = 1600 fit easily)


@dataclass
class Alg1Config:
    """Hyperparameters of Alg. 1 (defaults: App. D, mountain car)."""

    lengthscales: tuple[float, ...]  # RBF ℓ_d over the concatenated (s, a): state dims first, then action dims
    gamma: float                     # discount γ of Eq. 1 (γ_i = 0 into terminal states)
    kernel_variance: float = 1.0     # σ_Q² = k(x, x): prior variance of Q (App. D: unit variance)
    mu_q: float = 0.0                # μ_Q: the conservative prior mean (App. D: 0, Sec. 4 RP guideline)
    sigma_r2: float = 1e-5           # σ_r²: observation noise of Eq. 1 (App. D: 1e-5, deterministic rewards)
    hidden: tuple[int, ...] = (256, 256)  # actor MLP hidden widths (App. D: two layers of 256, ReLU)
    steps: int = 500                 # Adam steps (App. D: 500)
    lr: float = 1e-3                 # Adam learning rate (App. D: 1e-3)
    seed: int = 0                    # seeds mlp_init when no init_params are given


@dataclass
class Alg1Result:
    params: list[tuple[np.ndarray, np.ndarray]]  # trained actor, layout of impls/common/actors.py
    objective_history: np.ndarray                # J(θ_t) before the t-th update, t = 0..steps-1
    wall_time_s: float                           # whole call, compilation included


# ------------------------------------------------------------------------ Adam

class AdamState(NamedTuple):
    count: jax.Array  # number of updates taken (t)
    mu: object        # first moment, same pytree as the params
    nu: object        # second moment


def adam_init(params) -> AdamState:
    zeros = jax.tree_util.tree_map(jnp.zeros_like, params)
    return AdamState(jnp.zeros((), jnp.int64), zeros, zeros)


def adam_ascent(params, grads, state: AdamState, lr, b1=0.9, b2=0.999, eps=1e-8):
    """One Adam step *up* the gradient, i.e. torch.optim.Adam (defaults) on the loss −J.

    Adam is odd in the gradient's sign, so ascending J equals descending −J exactly. Written
    in torch's order: m ← m + (1−β1)(g − m); v ← β2 v + (1−β2) g²; θ ← θ + (lr/(1−β1^t)) m /
    (√v/√(1−β2^t) + ε).
    """
    t = state.count + 1
    mu = jax.tree_util.tree_map(lambda m, g: m + (1.0 - b1) * (g - m), state.mu, grads)
    nu = jax.tree_util.tree_map(lambda v, g: b2 * v + (1.0 - b2) * g * g, state.nu, grads)
    step_size = lr / (1.0 - b1**t)
    bc2_sqrt = jnp.sqrt(1.0 - b2**t)
    params = jax.tree_util.tree_map(lambda p, m, v: p + step_size * m / (jnp.sqrt(v) / bc2_sqrt + eps),
                                    params, mu, nu)
    return params, AdamState(t, mu, nu)


# ------------------------------------------------------------------ the loop

def _precompute(data, hyper):
    """The parts of Eq. 3 that do not depend on θ (Sec. 5.1: k = σ_Q² k_s(s, s') k_a(a, a')).

    Γ = diag(γ_i). Returns the σ_Q² K_s blocks with the discounts folded in, k(X, X),
    the action lengthscales, r − m_r and the states the actor is evaluated at.
    """
    S, A, S2, g = data["states"], data["actions"], data["next_states"], data["gammas"]
    d_s = S.shape[1]
    ell_s, ell_a = hyper["lengthscales"][:d_s], hyper["lengthscales"][d_s:]
    var = hyper["kernel_variance"]
    ks_xx = core.rbf_kernel(S, S, ell_s, var)                  # σ² k_s(s_i, s_j); also the query block
    ks_xxn = core.rbf_kernel(S, S2, ell_s, var)                # σ² k_s(s_i, s'_j)
    return {
        "A": A, "ell_a": ell_a,
        "ks_xx": ks_xx,
        "k_xx": ks_xx * core.rbf_kernel(A, A, ell_a, 1.0),     # k(x_i, x_j), constant
        "c_xxn": ks_xxn * g[None, :],                          # σ² k_s(s_i, s'_j) γ_j
        "c_xnxn": g[:, None] * g[None, :] * core.rbf_kernel(S2, S2, ell_s, var),  # γ_iγ_j σ² k_s(s'_i, s'_j)
        "c_xnq": g[:, None] * ks_xxn.T,                        # γ_i σ² k_s(s'_i, s_q), queries s_q ∈ D
        "residual": data["rewards"] - core.reward_prior_mean(g, hyper["mu_q"]),  # r − m_r
        "states": S, "next_states": S2,
        "mu_q": hyper["mu_q"], "sigma_r2": hyper["sigma_r2"],
    }


def _objective(params, pre):
    """J(θ) of Alg. 1 for the MLP actor, Eq. 3 in product form (Sec. 5.1):

        K_R  = k(X, X) − T − Tᵀ + (Γ K_s(S', S') Γ) ∘ k_a(a', a') + σ_r² I,  T = (K_s(S, S') Γ) ∘ k_a(A, a')
        K_QR = K_s(S, S) ∘ k_a(A, a_q) − (Γ K_s(S', S)) ∘ k_a(a', a_q),      a_q = π_θ(s_q), s_q ∈ D
        J    = μ_Q + (1/N) 1ᵀ K_QRᵀ (K_R + σ_r² I)⁻¹ (r − m_r)                 (Eq. 2, Eq. 3)

    with a'_i = π_θ(s'_i) a stop-gradient (App. D): ∇_θ flows through a_q only.
    """
    ell_a, A = pre["ell_a"], pre["A"]
    k_a = partial(core.rbf_kernel, lengthscales=ell_a, variance=1.0)
    a_next = jax.lax.stop_gradient(core.mlp_actor(params, pre["next_states"]))   # App. D
    a_q = core.mlp_actor(params, pre["states"])
    t = pre["c_xxn"] * k_a(A, a_next)
    k_r = pre["k_xx"] - t - t.T + pre["c_xnxn"] * k_a(a_next, a_next)
    k_r = k_r + pre["sigma_r2"] * jnp.eye(k_r.shape[0])
    weights = cho_solve(cho_factor(k_r), pre["residual"])                       # one Cholesky per step
    # 1ᵀ K_QRᵀ w = Σ_iq K_QR[i, q] w_i, written as products and sums rather than a matvec:
    # XLA then fuses the backward pass with the kernels (the matvec form took ~1.4x as long
    # per step at N = 1600)
    total = (jnp.sum((pre["ks_xx"] * weights[:, None]) * k_a(A, a_q))
             - jnp.sum((pre["c_xnq"] * weights[:, None]) * k_a(a_next, a_q)))
    return pre["mu_q"] + total / a_q.shape[0]


def _run_steps(params, opt_state, pre, hyper, n_steps: int):
    """``n_steps`` Alg. 1 iterations as one lax.scan; returns (params, opt_state, J per step)."""
    def step(carry, _):
        params, opt_state = carry
        J, grads = jax.value_and_grad(_objective)(params, pre)
        params, opt_state = adam_ascent(params, grads, opt_state, hyper["lr"])
        return (params, opt_state), J

    (params, opt_state), history = jax.lax.scan(step, (params, opt_state), None, length=n_steps)
    return params, opt_state, history


_train_chunk = jax.jit(_run_steps, static_argnames="n_steps")
_precompute_jit = jax.jit(_precompute)


@cache
def _train_chunk_seeds(n_steps: int):
    """``_run_steps`` vmapped over a leading seed axis of params and optimiser state."""
    return jax.jit(jax.vmap(partial(_run_steps, n_steps=n_steps), in_axes=(0, 0, None, None)))


def _prepare(states, actions, rewards, next_states, terminals, config: Alg1Config):
    S = np.atleast_2d(np.asarray(states, np.float64))
    n, d_s = S.shape
    A = np.asarray(actions, np.float64).reshape(n, -1)
    S2 = np.asarray(next_states, np.float64).reshape(n, d_s)
    r = np.asarray(rewards, np.float64).reshape(n)
    done = np.asarray(terminals, bool).reshape(n)
    if len(config.lengthscales) != d_s + A.shape[1]:
        raise ValueError(f"config.lengthscales has {len(config.lengthscales)} entries; the data have "
                         f"{d_s} state and {A.shape[1]} action dimensions (state dims first, then action dims)")
    if min(config.lengthscales) <= 0 or config.kernel_variance <= 0 or config.sigma_r2 <= 0:
        raise ValueError("lengthscales, kernel_variance and sigma_r2 must be positive")
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards contain NaN or inf; clean the dataset before inference")
    data = {"states": jnp.asarray(S), "actions": jnp.asarray(A), "rewards": jnp.asarray(r),
            "next_states": jnp.asarray(S2),
            "gammas": jnp.asarray(np.where(done, 0.0, float(config.gamma)))}  # γ_i of Eq. 1
    hyper = {"lengthscales": jnp.asarray(config.lengthscales, jnp.float64),
             "kernel_variance": jnp.float64(config.kernel_variance), "mu_q": jnp.float64(config.mu_q),
             "sigma_r2": jnp.float64(config.sigma_r2), "lr": jnp.float64(config.lr)}
    return data, hyper, d_s, A.shape[1]


def _to_jax(params):
    return [(jnp.asarray(W, jnp.float64), jnp.asarray(b, jnp.float64)) for W, b in params]


def _to_numpy(params):
    return [(np.asarray(W), np.asarray(b)) for W, b in params]


def _chunks(steps: int):
    done = 0
    while done < steps:
        n = min(_CHUNK, steps - done)
        yield done, n
        done += n


def _report(progress, done: int, js: np.ndarray, steps: int) -> None:
    """Call progress(step, J) for the steps of a finished chunk that torch's loop reports
    (every 50th step, 0-based, and the last one), so both frameworks log the same lines."""
    if progress is None:
        return
    for k, J in enumerate(js):
        step = done + k
        if step % 50 == 0 or step == steps - 1:
            progress(step, float(J))


def _check_init(params, d_s: int, d_a: int) -> None:
    if not params:
        raise ValueError("actor params must hold at least one (W, b) layer")
    if params[0][0].shape[0] != d_s or params[-1][0].shape[1] != d_a:
        raise ValueError(f"init_params map {params[0][0].shape[0]} -> {params[-1][0].shape[1]} dims "
                         f"but the data has d_s = {d_s}, d_a = {d_a}")


def train_alg1(states, actions, rewards, next_states, terminals, config: Alg1Config, init_params=None,
               progress: Callable[[int, float], None] | None = None) -> Alg1Result:
    """Run Alg. 1 for ``config.steps`` Adam steps; return the actor and J per step.

    init_params: a list of (W, b) (impls.common.actors.mlp_init layout) so that runs in
    different frameworks start identical; default mlp_init(default_rng(config.seed), sizes)
    with sizes (d_s, *config.hidden, d_a). progress(step, J): called for steps 0, 50, 100,
    ... and the last (0-based, J before that step's update), after each 50-step chunk.
    """
    start = time.perf_counter()
    data, hyper, d_s, d_a = _prepare(states, actions, rewards, next_states, terminals, config)
    if init_params is None:
        init_params = mlp_init(np.random.default_rng(config.seed), (d_s, *config.hidden, d_a))
    params = _to_jax(init_params)
    _check_init(params, d_s, d_a)
    opt_state = adam_init(params)
    pre = _precompute_jit(data, hyper)
    history = []
    for done, n in _chunks(config.steps):
        params, opt_state, js = _train_chunk(params, opt_state, pre, hyper, n_steps=n)
        history.append(np.asarray(js))
        _report(progress, done, history[-1], config.steps)
    history = np.concatenate(history) if history else np.zeros(0)
    params = _to_numpy(params)
    return Alg1Result(params, history, time.perf_counter() - start)


def train_alg1_seeds(states, actions, rewards, next_states, terminals, config: Alg1Config,
                     init_params_list, progress: Callable[[int, float], None] | None = None
                     ) -> list[Alg1Result]:
    """``train_alg1`` for several initialisations at once (jax.vmap over a seed axis).

    init_params_list: a list of mlp_init-style parameter lists (same sizes), or an int k
    for seeds config.seed, ..., config.seed + k − 1. The θ-independent kernel blocks are
    shared by all seeds. Every result's wall_time_s is the time of the whole batched call;
    progress(step, J) gets the mean J over seeds.
    """
    start = time.perf_counter()
    data, hyper, d_s, d_a = _prepare(states, actions, rewards, next_states, terminals, config)
    if isinstance(init_params_list, int):
        sizes = (d_s, *config.hidden, d_a)
        init_params_list = [mlp_init(np.random.default_rng(config.seed + k), sizes)
                            for k in range(init_params_list)]
    jax_params = [_to_jax(p) for p in init_params_list]
    for p in jax_params:
        _check_init(p, d_s, d_a)
    batched = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *jax_params)
    opt_state = jax.vmap(adam_init)(batched)
    pre = _precompute_jit(data, hyper)
    history = []
    for done, n in _chunks(config.steps):
        batched, opt_state, js = _train_chunk_seeds(n)(batched, opt_state, pre, hyper)
        history.append(np.asarray(js))                 # (seeds, n)
        _report(progress, done, history[-1].mean(axis=0), config.steps)
    history = np.concatenate(history, axis=1) if history else np.zeros((len(jax_params), 0))
    wall = time.perf_counter() - start
    leaves = _to_numpy(batched)
    return [Alg1Result([(W[k], b[k]) for W, b in leaves], history[k], wall)
            for k in range(len(jax_params))]


# ------------------------------------------------------------- evaluation

@jax.jit
def _actor(params, states):
    return core.mlp_actor(params, states)


def act(params, states) -> np.ndarray:
    """π_θ(s) for a batch of states (N, d_s) -> (N, d_a), float64."""
    S = np.atleast_2d(np.asarray(states, np.float64))
    return np.asarray(_actor(_to_jax(params), S))


@jax.jit
def _reward_system(params, data, hyper):
    """Eq. 3's data side for the trained actor: x, x' = (s', π(s')), the Cholesky factor and w."""
    kernel = core.make_kernel("rbf", hyper["lengthscales"], hyper["kernel_variance"])
    x = jnp.concatenate([data["states"], data["actions"]], axis=1)
    x_next = jnp.concatenate([data["next_states"], core.mlp_actor(params, data["next_states"])], axis=1)
    (c, _), w = core.reward_system(kernel, x, x_next, data["rewards"], data["gammas"], hyper["mu_q"],
                                   hyper["sigma_r2"])
    return x, x_next, c, w


@jax.jit
def _query_chunk(x, x_next, gammas, c, w, x_query, hyper):
    kernel = core.make_kernel("rbf", hyper["lengthscales"], hyper["kernel_variance"])
    return core.gp_posterior_mean_var(kernel, x, x_next, gammas, (c, False), w, x_query, hyper["mu_q"])


def posterior_mean_std(params, states, actions, rewards, next_states, terminals, query_states,
                       query_actions, config: Alg1Config):
    """Eq. 3 at query (s, a) pairs under the actor ``params``: posterior mean and std (M,).

    x'_i = (s'_i, π_θ(s'_i)); query_actions None means a = π_θ(s) at each query state (the
    value of the policy, as in Fig. 2c/2d). The factor of K_R + σ_r²I is computed once and
    the queries are evaluated in chunks of 2048, so 40,000 queries fit easily in memory.
    """
    data, hyper, d_s, d_a = _prepare(states, actions, rewards, next_states, terminals, config)
    jparams = _to_jax(params)
    Sq = np.atleast_2d(np.asarray(query_states, np.float64)).reshape(-1, d_s)
    Aq = act(params, Sq) if query_actions is None else np.asarray(query_actions, np.float64).reshape(len(Sq), d_a)
    xq = np.hstack([Sq, Aq])
    m = len(xq)
    x, x_next, c, w = _reward_system(jparams, data, hyper)
    chunk = min(_QUERY_CHUNK, 1 << max(m - 1, 0).bit_length())   # pad to a fixed size: no recompiles
    means, variances = [], []
    for lo in range(0, m, chunk):
        block = xq[lo:lo + chunk]
        padded = np.pad(block, [(0, chunk - len(block)), (0, 0)])
        mean, var = _query_chunk(x, x_next, data["gammas"], c, w, padded, hyper)
        means.append(np.asarray(mean)[:len(block)])
        variances.append(np.asarray(var)[:len(block)])
    if not means:
        return np.zeros(0), np.zeros(0)
    mean, var = np.concatenate(means), np.concatenate(variances)
    return mean, np.sqrt(np.maximum(var, 0.0))
