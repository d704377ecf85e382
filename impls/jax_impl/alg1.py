"""Alg. 1 with App. D's deep actor: exact GP inference CVP, the whole update loop in XLA.

Each step (Alg. 1, App. D):

1. x'_i = (s'_i, π_θ(s'_i)) with π_θ(s'_i) a stop-gradient (App. D, like a target network);
2. K_R + σ_r²I from the RBF prior N(μ_Q, k), one Cholesky factorisation (Eq. 3);
3. Q̂(s_j, π_θ(s_j)) = μ_Q + K_QRᵀ (K_R + σ_r²I)⁻¹ (r − m_r) at every dataset source state;
4. J(θ) = mean_j Q̂(s_j, π_θ(s_j)) (Eq. 2), and one Adam ascent step on J.

In the purejaxrl style the steps run as a ``jax.lax.scan`` inside one jitted function, in
chunks of ``_CHUNK`` steps so that ``progress`` can be called between chunks (a chunk of
100 steps compiles once and is reused). Adam is written out below (optax is not a
dependency); it matches ``torch.optim.Adam`` with its defaults, step for step, on −J.

    result = train_alg1(S, A, r, S2, done, Alg1Config(lengthscales=(0.02, 0.008, 0.5), gamma=0.99))
    mean, std = posterior_mean_std(result.params, S, A, r, S2, done, grid_states, None, config)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from impls.common.actors import mlp_init
from impls.jax_impl import core

_CHUNK = 100          # scan steps per jitted call (progress is reported between chunks)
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

def _objective(params, data, hyper):
    """J(θ) of Alg. 1 for the MLP actor (core.alg1_objective: Eq. 3 mean, stop-gradient on π(s'))."""
    return core.alg1_objective(core.mlp_actor, params, data["states"], data["actions"], data["rewards"],
                               data["next_states"], data["gammas"], lengthscales=hyper["lengthscales"],
                               kernel_variance=hyper["kernel_variance"], mu_q=hyper["mu_q"],
                               sigma_r2=hyper["sigma_r2"])


def _run_steps(params, opt_state, data, hyper, n_steps: int):
    """``n_steps`` Alg. 1 iterations as one lax.scan; returns (params, opt_state, J per step)."""
    def step(carry, _):
        params, opt_state = carry
        J, grads = jax.value_and_grad(_objective)(params, data, hyper)
        params, opt_state = adam_ascent(params, grads, opt_state, hyper["lr"])
        return (params, opt_state), J

    (params, opt_state), history = jax.lax.scan(step, (params, opt_state), None, length=n_steps)
    return params, opt_state, history


_train_chunk = jax.jit(_run_steps, static_argnames="n_steps")


@lru_cache(maxsize=None)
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


def train_alg1(states, actions, rewards, next_states, terminals, config: Alg1Config, init_params=None,
               progress: Optional[Callable[[int, float], None]] = None) -> Alg1Result:
    """Run Alg. 1 for ``config.steps`` Adam steps; return the actor and J per step.

    init_params: a list of (W, b) (impls.common.actors.mlp_init layout) so that runs in
    different frameworks start identical; default mlp_init(default_rng(config.seed), sizes)
    with sizes (d_s, *config.hidden, d_a). progress(step, J) is called after every chunk of
    100 steps with the number of steps done and the last J.
    """
    start = time.perf_counter()
    data, hyper, d_s, d_a = _prepare(states, actions, rewards, next_states, terminals, config)
    if init_params is None:
        init_params = mlp_init(np.random.default_rng(config.seed), (d_s, *config.hidden, d_a))
    params = _to_jax(init_params)
    opt_state = adam_init(params)
    history = []
    for done, n in _chunks(config.steps):
        params, opt_state, js = _train_chunk(params, opt_state, data, hyper, n_steps=n)
        history.append(np.asarray(js))
        if progress is not None:
            progress(done + n, float(history[-1][-1]))
    history = np.concatenate(history) if history else np.zeros(0)
    params = _to_numpy(params)
    return Alg1Result(params, history, time.perf_counter() - start)


def train_alg1_seeds(states, actions, rewards, next_states, terminals, config: Alg1Config,
                     init_params_list, progress: Optional[Callable[[int, float], None]] = None
                     ) -> list[Alg1Result]:
    """``train_alg1`` for several initialisations at once (jax.vmap over a seed axis).

    init_params_list: a list of mlp_init-style parameter lists, or an int k for seeds
    config.seed .. config.seed + k − 1. Every result's wall_time_s is the time of the
    whole batched call. progress(step, J) gets the mean J over seeds.
    """
    start = time.perf_counter()
    data, hyper, d_s, d_a = _prepare(states, actions, rewards, next_states, terminals, config)
    if isinstance(init_params_list, int):
        sizes = (d_s, *config.hidden, d_a)
        init_params_list = [mlp_init(np.random.default_rng(config.seed + k), sizes)
                            for k in range(init_params_list)]
    batched = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves),
                                     *[_to_jax(p) for p in init_params_list])
    opt_state = jax.vmap(adam_init)(batched)
    history = []
    for done, n in _chunks(config.steps):
        batched, opt_state, js = _train_chunk_seeds(n)(batched, opt_state, data, hyper)
        history.append(np.asarray(js))                 # (seeds, n)
        if progress is not None:
            progress(done + n, float(history[-1][:, -1].mean()))
    history = np.concatenate(history, axis=1) if history else np.zeros((len(init_params_list), 0))
    wall = time.perf_counter() - start
    leaves = _to_numpy(batched)
    return [Alg1Result([(W[k], b[k]) for W, b in leaves], history[k], wall)
            for k in range(len(init_params_list))]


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
