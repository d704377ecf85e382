"""Alg. 1 (exact-inference CVP) with a deep actor, in PyTorch float64.

App. D: the actor is an MLP with two hidden layers of 256 units, trained for 500 Adam
steps with learning rate 1e-3 to maximise J(θ) = (1/|D|) Σ_{s ∈ D} Q̂(s, π_θ(s)) (Eq. 2),
with Q̂ the Eq. 3 posterior mean under the prior Q ~ GP(μ_Q, k), k an RBF kernel with one
lengthscale per dimension of the concatenated (state, action), k(x, x) = σ_Q², and
observation noise σ_r². The next-state actions π_θ(s') are stop-gradients (App. D, like
a target network).

A training step is one Cholesky factorisation of K_R + σ_r² I and O(N²) elementwise work:
the RBF kernel is a product over dimensions (Sec. 5.1, k = k_s k_a), and the states and
dataset actions never change, so σ_Q² k_s(S, S), σ_Q² k_s(S, S'), σ_Q² k_s(S', S') and
k(X, X) are computed once; each step only recomputes the action factors that involve
π_θ(s') and π_θ(s).

The actor is the MLP of ``impls/common/actors.py`` (ReLU hidden units, tanh output,
parameters as a list of (W, b) with W of shape (fan_in, fan_out)), so torch and JAX runs
can start from identical weights and exchange them.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from impls.common.actors import mlp_init
from impls.torch_impl import core

F64 = core.F64


@dataclass
class Alg1Config:
    """Hyperparameters of Alg. 1 (defaults from App. D, mountain car)."""

    lengthscales: tuple[float, ...]   # RBF lengthscales ℓ_d: state dims first, then action dims (App. D: 0.02, 0.008, 0.5)
    gamma: float                      # discount γ; γ_i = 0 for transitions into terminal states (Eq. 1)
    kernel_variance: float = 1.0      # prior variance σ_Q² = k(x, x) (App. D: unit variance)
    mu_q: float = 0.0                 # prior mean μ_Q (Sec. 5.2: 0, the RP guideline of Sec. 4)
    sigma_r2: float = 1e-5            # observation noise variance σ_r² of Eq. 1 (App. D: 1e-5)
    hidden: tuple[int, ...] = (256, 256)  # actor hidden layer widths (App. D: 2 x 256)
    steps: int = 500                  # Adam steps (App. D: 500)
    lr: float = 1e-3                  # Adam learning rate η (App. D: 1e-3)
    seed: int = 0                     # seed of the actor initialisation (np.random.default_rng)


@dataclass
class Alg1Result:
    """Output of :func:`train_alg1`."""

    params: list = field(default_factory=list)   # trained actor: list of (W, b) NumPy float64, W (fan_in, fan_out)
    objective_history: np.ndarray = field(default_factory=lambda: np.zeros(0))  # J(θ_t) before step t, t = 0..steps-1
    wall_time_s: float = 0.0                     # training wall-clock time (precomputation included)


# ------------------------------------------------------------------ the actor

class MLPActor(nn.Module):
    """s -> ReLU(h W1 + b1) -> ... -> tanh(h W_L + b_L), float64 (impls/common/actors.py)."""

    def __init__(self, params):
        super().__init__()
        layers = []
        for W, b in params:
            W = np.asarray(W, dtype=np.float64)
            b = np.asarray(b, dtype=np.float64)
            if W.ndim != 2 or b.shape != (W.shape[1],):
                raise ValueError("actor params must be (W, b) pairs with W (fan_in, fan_out) and b (fan_out,)")
            lin = nn.Linear(W.shape[0], W.shape[1], dtype=F64)
            with torch.no_grad():
                lin.weight.copy_(torch.as_tensor(W.T, dtype=F64))   # nn.Linear stores (fan_out, fan_in)
                lin.bias.copy_(torch.as_tensor(b, dtype=F64))
            layers.append(lin)
        if not layers:
            raise ValueError("actor params must hold at least one (W, b) layer")
        for prev, nxt in itertools.pairwise(layers):
            if prev.out_features != nxt.in_features:
                raise ValueError("consecutive actor layers have mismatched sizes")
        self.layers = nn.ModuleList(layers)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        h = states
        for lin in self.layers[:-1]:
            h = torch.relu(lin(h))
        return torch.tanh(self.layers[-1](h))

    def to_params(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The weights as (W, b) NumPy float64 pairs, W (fan_in, fan_out) C-contiguous copies."""
        return [(np.ascontiguousarray(lin.weight.detach().numpy().T), lin.bias.detach().numpy().copy())
                for lin in self.layers]


def _rows(x) -> torch.Tensor:
    """(N, d) float64 tensor; a 1-d array is read as N one-dimensional rows."""
    t = core.as_f64(x)
    return t.reshape(-1, 1) if t.dim() == 1 else t


def act(params, states) -> np.ndarray:
    """π_θ(s) for each row of ``states`` (N, d_s), as a NumPy array (N, d_a).

    A 1-d ``states`` is N scalar states when the actor takes 1-d input, else one state.
    """
    actor = MLPActor(params)
    s = core.as_f64(states)
    if s.dim() == 1:
        s = s.reshape(-1, 1) if actor.layers[0].in_features == 1 else s.reshape(1, -1)
    with torch.no_grad():
        return actor(s).numpy()


def _check_config(config: Alg1Config, d_s: int, d_a: int) -> None:
    core.check_kernel("rbf", tuple(config.lengthscales), config.kernel_variance)
    if len(config.lengthscales) != d_s + d_a:
        raise ValueError(f"config.lengthscales has {len(config.lengthscales)} entries but the data has "
                         f"{d_s} state dims + {d_a} action dims")
    if config.sigma_r2 <= 0:
        raise ValueError("sigma_r2 must be positive")


def _dataset(states, actions, rewards, next_states, terminals, gamma: float):
    S, A, S2 = _rows(states), _rows(actions), _rows(next_states)
    r = core.as_f64(rewards).reshape(-1)
    n = S.shape[0]
    if not (A.shape[0] == S2.shape[0] == r.shape[0] == n == np.asarray(terminals).reshape(-1).shape[0]):
        raise ValueError("states, actions, rewards, next_states and terminals must have the same length")
    if S2.shape[1] != S.shape[1]:
        raise ValueError("states and next_states must have the same dimension")
    if not bool(torch.isfinite(r).all()):
        raise ValueError("rewards contain NaN or inf; clean the dataset before inference")
    gammas = core.transition_discounts(np.asarray(terminals, dtype=bool).reshape(-1), gamma)
    return S, A, r, S2, gammas


# ------------------------------------------------------------------ training

def _action_factor(U1: torch.Tensor, U2: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """k_a(a1, a2) = exp(-Σ_d (u1_d - u2_d)²) for actions pre-scaled to u = a / (√2 ℓ_a):
    the action factor of the product RBF kernel (Sec. 5.1), with unit variance.

    With ``out`` (no-grad use only) the result is written into that buffer in place.
    """
    if out is not None:
        torch.sub(U1[:, :1], U2[:, 0].unsqueeze(0), out=out).square_()
        for d in range(1, U1.shape[1]):
            out.add_((U1[:, d].unsqueeze(1) - U2[:, d].unsqueeze(0)).square_())
        return out.neg_().exp_()
    # U2 - U1 (not U1 - U2): the gradient w.r.t. U2 (the query actions) then needs no negation
    sq = (U2[:, 0].unsqueeze(0) - U1[:, :1]).square()
    for d in range(1, U1.shape[1]):
        sq = sq + (U2[:, d].unsqueeze(0) - U1[:, d].unsqueeze(1)).square()
    return torch.exp(sq.neg_())   # in place is safe: square's backward keeps its input, not sq


def make_objective(actor: nn.Module, S: torch.Tensor, A: torch.Tensor, r: torch.Tensor,
                   S2: torch.Tensor, g: torch.Tensor, config: Alg1Config) -> Callable[[], torch.Tensor]:
    """J(θ) of Alg. 1 for the current weights of ``actor``, as a closure (one call = one
    Cholesky factorisation); ``J = objective(); J.backward()`` gives ∇_θ J by autograd.

    S, A, S2: (N, d_s), (N, d_a), (N, d_s) float64; r: (N,); g: γ_i (N,).

    With k = σ_Q² k_s k_a (Sec. 5.1), x_i = (s_i, a_i), x'_i = (s'_i, a'_i), a'_i = π(s'_i),
    and Γ = diag(γ_i), the terms of Eq. 3 read

        K_R  = k(X, X) - T - Tᵀ + (Γ K_s(S', S') Γ) ∘ k_a(a', a'),   T = (K_s(S, S') Γ) ∘ k_a(A, a')
        K_QR = K_s(S, S) ∘ k_a(A, a_q) - (Γ K_s(S', S)) ∘ k_a(a', a_q),  a_q = π_θ(s_q), s_q ∈ D

    where every K_s block (and k(X, X)) is constant over training. The no-gradient part
    (K_R, its Cholesky factor, the weights) is computed into buffers allocated once, so a
    step allocates only what autograd needs.
    """
    n, d_s = S.shape
    if A.shape[1] == 0:
        raise ValueError("Alg. 1 needs at least one action dimension")
    ell = core.as_f64(config.lengthscales)
    ell_s, ell_a = ell[:d_s], ell[d_s:]
    var, mu_q, sigma_r2 = float(config.kernel_variance), float(config.mu_q), float(config.sigma_r2)
    u_scale = 1.0 / (np.sqrt(2.0) * ell_a)                # u = a / (√2 ℓ_a): k_a = exp(-‖u1 - u2‖²)

    # Constant parts (Sec. 5.1: k = σ_Q² k_s k_a); states and dataset actions never change.
    with torch.no_grad():
        ks_xx = core.rbf_kernel(S, S, ell_s, var)          # σ² k_s(s_i, s_j); also the query block
        ks_xxn = core.rbf_kernel(S, S2, ell_s, var)        # σ² k_s(s_i, s'_j)
        U = A * u_scale
        k_xx = ks_xx * _action_factor(U, U)                # k(x_i, x_j)
        c_xxn = ks_xxn * g.unsqueeze(0)                    # σ² k_s(s_i, s'_j) γ_j
        c_xnxn = core.rbf_kernel(S2, S2, ell_s, var).mul_(g.unsqueeze(1) * g.unsqueeze(0))  # γ_i γ_j σ² k_s(s'_i, s'_j)
        c_xnq = ks_xxn.T.mul(g.unsqueeze(1))               # γ_i σ² k_s(s'_i, s_q), queries s_q ∈ D
        del ks_xxn
        resid = (r - core.reward_prior_mean(g, mu_q)).unsqueeze(-1)     # r - m_r
        SS2 = torch.cat([S, S2], dim=0)
        buf = {name: torch.empty((n, n), dtype=F64) for name in ("ka", "T", "K_R", "L", "c1", "c2")}
        info = torch.empty((), dtype=torch.int32)

    def objective() -> torch.Tensor:
        acts = actor(SS2) * u_scale                         # one pass for π(s) and π(s'), scaled
        u_q, u_next = acts[:n], acts[n:].detach()           # App. D: π(s') is a stop-gradient
        with torch.no_grad():                               # θ enters here only through π(s'): no gradient
            # K_R of Eq. 3 (Sec. 5.1: cov(r_i, r_j)) + σ_r² I
            T = torch.mul(c_xxn, _action_factor(U, u_next, out=buf["ka"]), out=buf["T"])
            K_R = torch.mul(c_xnxn, _action_factor(u_next, u_next, out=buf["ka"]), out=buf["K_R"])
            K_R.add_(k_xx).sub_(T).sub_(T.T)
            K_R.diagonal().add_(sigma_r2)
            L, _ = torch.linalg.cholesky_ex(K_R, out=(buf["L"], info))
            if int(info) != 0:
                raise np.linalg.LinAlgError(
                    f"K_R + σ_r² I is not positive definite (leading minor {int(info)}); increase sigma_r2")
            w = torch.cholesky_solve(resid, L)              # (K_R + σ_r² I)⁻¹ (r - m_r), (N, 1)
            coef_x = torch.mul(ks_xx, w, out=buf["c1"])     # w_i σ² k_s(s_i, s_q)
            coef_xn = torch.mul(c_xnq, w, out=buf["c2"])    # w_i γ_i σ² k_s(s'_i, s_q)
        # J = (1/N) Σ_q Q̂(s_q, π_θ(s_q)),  Q̂(x_q) = μ_Q + Σ_i K_QR[i, q] w_i   (Eq. 3, Eq. 2);
        # the gradient flows through the query actions a_q = π_θ(s_q) only.
        total = (torch.dot(coef_x.reshape(-1), _action_factor(U, u_q).reshape(-1))
                 - torch.dot(coef_xn.reshape(-1), _action_factor(u_next, u_q).reshape(-1)))
        return mu_q + total / n

    return objective


def train_alg1(states, actions, rewards, next_states, terminals, config: Alg1Config,
               init_params=None, progress: Callable[[int, float], None] | None = None) -> Alg1Result:
    """Run Alg. 1: ``config.steps`` Adam ascent steps on J(θ) (Eq. 2 with the Eq. 3 mean).

    init_params: optional list of (W, b) (e.g. ``impls.common.actors.mlp_init``) so that
    runs in different frameworks start from the same actor; by default
    ``mlp_init(np.random.default_rng(config.seed), (d_s, *config.hidden, d_a))``.
    progress: optional ``progress(step, J)``, called every 50 steps and at the last one.
    """
    t0 = time.perf_counter()
    S, A, r, S2, g = _dataset(states, actions, rewards, next_states, terminals, config.gamma)
    _n, d_s = S.shape
    d_a = A.shape[1]
    _check_config(config, d_s, d_a)
    sizes = (d_s, *config.hidden, d_a)
    if init_params is None:
        init_params = mlp_init(np.random.default_rng(config.seed), sizes)
    actor = MLPActor(init_params)
    if actor.layers[0].in_features != d_s or actor.layers[-1].out_features != d_a:
        raise ValueError(f"init_params map {actor.layers[0].in_features} -> {actor.layers[-1].out_features} "
                         f"dims but the data has d_s = {d_s}, d_a = {d_a}")

    objective = make_objective(actor, S, A, r, S2, g, config)

    opt = torch.optim.Adam(actor.parameters(), lr=config.lr, maximize=True)   # θ ← θ + η ∇J (Adam)
    history = np.empty(config.steps, dtype=np.float64)
    for step in range(config.steps):
        opt.zero_grad(set_to_none=True)
        J = objective()
        J.backward()
        opt.step()
        history[step] = float(J.detach())
        if progress is not None and (step % 50 == 0 or step == config.steps - 1):
            progress(step, history[step])
    return Alg1Result(params=actor.to_params(), objective_history=history,
                      wall_time_s=time.perf_counter() - t0)


# ------------------------------------------------------------------ posterior at queries

def posterior_mean_std(params, states, actions, rewards, next_states, terminals, query_states,
                       query_actions, config: Alg1Config, *, chunk_entries: int = 1 << 19):
    """Eq. 3 posterior mean and standard deviation of Q^π at (query_state, query_action) pairs.

    x'_i = (s'_i, π_θ(s'_i)) with the actor ``params``; ``query_actions=None`` evaluates
    Q^π(s, π_θ(s)) = V^π(s). Queries are processed in chunks of about ``chunk_entries``
    entries of K_QR (N x chunk), so tens of thousands of queries fit in memory. The std is
    sqrt(max(0, k(x,x) - vᵀv)), v = L⁻¹ K_QR (L the Cholesky factor of K_R + σ_r² I).
    Returns NumPy arrays (M,), (M,).
    """
    S, A, r, S2, g = _dataset(states, actions, rewards, next_states, terminals, config.gamma)
    n, d_s = S.shape
    d_a = A.shape[1]
    _check_config(config, d_s, d_a)
    actor = MLPActor(params)
    ell = core.as_f64(config.lengthscales)
    var, mu_q = float(config.kernel_variance), float(config.mu_q)
    with torch.no_grad():
        X = torch.cat([S, A], dim=1)
        X_next = torch.cat([S2, actor(S2)], dim=1)
        K_R = core.reward_covariance(core.rbf_kernel(X, X, ell, var), core.rbf_kernel(X, X_next, ell, var),
                                     core.rbf_kernel(X_next, X_next, ell, var), g)
        L = core.cholesky(K_R + float(config.sigma_r2) * torch.eye(n, dtype=F64))
        w = core.reward_weights(L, r, g, mu_q)
        Sq = _rows(query_states)
        Aq = actor(Sq) if query_actions is None else _rows(query_actions)
        if Aq.shape[0] != Sq.shape[0]:
            raise ValueError("query_states and query_actions must have the same length")
        Xq = torch.cat([Sq, Aq], dim=1)
        m = Xq.shape[0]
        chunk = max(1, chunk_entries // max(1, n))             # ~chunk_entries kernel entries per chunk
        means, stds = [], []
        for lo in range(0, m, chunk):
            xq = Xq[lo:lo + chunk]
            K_QR = core.cross_covariance(core.rbf_kernel(X, xq, ell, var),
                                         core.rbf_kernel(X_next, xq, ell, var), g)
            means.append(mu_q + K_QR.T @ w)                                  # Eq. 3 mean
            v = torch.linalg.solve_triangular(L, K_QR, upper=False)
            var_q = var - (v * v).sum(0)                                     # Eq. 3 diag: k(x,x) - K_QRᵀ K⁻¹ K_QR
            stds.append(var_q.clamp_min(0.0).sqrt())
        if not means:
            return np.zeros(0), np.zeros(0)
        return torch.cat(means).numpy(), torch.cat(stds).numpy()


__all__ = ["Alg1Config", "Alg1Result", "MLPActor", "act", "make_objective", "posterior_mean_std", "train_alg1"]
