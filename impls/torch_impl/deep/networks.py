"""Networks of the deep agents, initialised as CORL initialises them (float32).

CORL's ``init_module_weights(module, orthogonal_init)`` (algorithms/offline/cql.py):
  * orthogonal_init=True: hidden Linear layers orthogonal with gain √2 and bias 0; the last
    layer orthogonal with gain 1e-2, bias 0. CORL's CQL configs set orthogonal_init: true, and
    ``FullyConnectedQFunction`` passes the flag on, so the critics get this.
  * orthogonal_init=False: hidden layers keep PyTorch's default nn.Linear init; the last layer
    is xavier_uniform with gain 1e-2, bias 0.
  The actor (``TanhGaussianPolicy``) stores the flag but calls ``init_module_weights(self.
  base_network)`` without it, so whatever the flag says the actor gets the *False* branch:
  default hidden layers, xavier_uniform(gain 1e-2) last layer. We do what the code does.

That is CORL's code since 52aa3cf (2023-06-14; SACConfig.init_scheme "corl_2023", the default).
CORL's earlier code, 12a5fc1 (2022-10-24) to a89ebb5 (2023-05-23), initialised differently
(``init_scheme="corl_2022"``): ``network.apply(lambda m: init_module_weights(m, True))`` on the
actor *and* the critics, i.e. every nn.Linear, the output layers too, orthogonal with gain √2
and bias 0; with the flag off only the last layer's weight was reset (xavier_uniform, gain 1e-2;
its bias kept nn.Linear's default). The commits between (d81e7ec, 76ef2a0, f099cca, 2023-06-10
to -14) were transitional: d81e7ec ignored the flag for the critics too, and 76ef2a0 and f099cca
raise a TypeError with orthogonal_init=True. Which version the paper ran is not known.

Twin critics are stored stacked (weights (2, fan_in, fan_out)) and evaluated with one batched
matmul per layer: the same function as two separate critics, each slice initialised as CORL
initialises one critic (and each critic still has its own Adam state, Adam being per-parameter
element-wise).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from impls.common.deep_configs import INIT_SCHEMES


def mlp(sizes: tuple[int, ...], output_activation: nn.Module | None = None) -> nn.Sequential:
    """Linear-ReLU-...-Linear (PyTorch default init)."""
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(fan_in, fan_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if output_activation is not None:
        layers.append(output_activation)
    return nn.Sequential(*layers)


def _check_scheme(init_scheme: str) -> None:
    if init_scheme not in INIT_SCHEMES:
        raise ValueError(f"init_scheme must be one of {list(INIT_SCHEMES)}, got {init_scheme!r}")


def corl_init(module: nn.Sequential, orthogonal_init: bool, init_scheme: str = "corl_2023") -> None:
    """CORL's init_module_weights (see the module docstring) as of ``init_scheme``."""
    _check_scheme(init_scheme)
    linears = [m for m in module if isinstance(m, nn.Linear)]
    if init_scheme == "corl_2022":              # CORL 2022: module.apply(init_module_weights(m, flag))
        if orthogonal_init:
            for layer in linears:
                nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
                nn.init.constant_(layer.bias, 0.0)
        else:
            nn.init.xavier_uniform_(linears[-1].weight, gain=1e-2)
        return
    if orthogonal_init:
        for layer in linears[:-1]:
            nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
            nn.init.constant_(layer.bias, 0.0)
        nn.init.orthogonal_(linears[-1].weight, gain=1e-2)
    else:
        nn.init.xavier_uniform_(linears[-1].weight, gain=1e-2)
    nn.init.constant_(linears[-1].bias, 0.0)


HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
LOG_2 = math.log(2.0)


def squashed_sample(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor, max_action: float):
    """a = max_action tanh(u), u = μ + σ ε, and log π(a|s) from precomputed μ, log σ: the
    reparametrised tanh-Gaussian sample of :class:`TanhGaussianActor` (see its docstring).
    eps (N, d_a) -> (N, d_a), (N,); eps (N, n, d_a) -> n samples per state, (N, n, d_a), (N, n)."""
    if eps.dim() == 3:
        mean, log_std = mean.unsqueeze(1), log_std.unsqueeze(1)
    u = mean + torch.exp(log_std) * eps
    log_prob = (-0.5 * eps * eps - log_std - HALF_LOG_2PI - 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    return max_action * torch.tanh(u), log_prob


class TanhGaussianActor(nn.Module):
    """CORL's TanhGaussianPolicy: a = max_action tanh(u), u ~ N(μ(s), σ(s)²).

    log σ = clamp(m · ℓ(s) + o, log_std_min, log_std_max) with learned scalars m (init
    ``log_std_multiplier``) and o (init ``log_std_offset``); μ and ℓ are the two halves of one
    MLP's output. The reparametrised sample is u = μ + σ ε with ε given (so a run's noise can be
    drawn from its own generator, or passed in); log π(a|s) is the Gaussian log density of u
    minus Σ log(1 - tanh(u)²), the latter in the stable form 2 (log 2 - u - softplus(-2u))
    (torch's TanhTransform, which CORL uses).
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden=(256, 256, 256), *, max_action: float = 1.0,
                 log_std_multiplier: float = 1.0, log_std_offset: float = -1.0,
                 log_std_min: float = -20.0, log_std_max: float = 2.0,
                 init_scheme: str = "corl_2023", orthogonal_init: bool = False):
        super().__init__()
        self.action_dim = action_dim
        self.max_action = float(max_action)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.base = mlp((obs_dim, *hidden, 2 * action_dim))
        # what CORL's code applies to the actor: since 2023 the flag is ignored (the False branch);
        # CORL 2022 passed it on (``init_scheme``, module docstring)
        corl_init(self.base, orthogonal_init=orthogonal_init and init_scheme == "corl_2022",
                  init_scheme=init_scheme)
        self.log_std_multiplier = nn.Parameter(torch.tensor(float(log_std_multiplier)))
        self.log_std_offset = nn.Parameter(torch.tensor(float(log_std_offset)))

    def mean_log_std(self, obs: torch.Tensor, hidden_dtype: torch.dtype | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """μ(s), log σ(s). ``hidden_dtype`` (e.g. bfloat16): the hidden layers' products and
        activations in that dtype (float32 accumulation), the output layer and all that follows in
        the parameters' dtype (the ``bf16`` update path); None: the network as it is."""
        if hidden_dtype is None:
            out = self.base(obs)
        else:
            linears = [m for m in self.base if isinstance(m, nn.Linear)]
            h = obs.to(hidden_dtype)
            for layer in linears[:-1]:
                h = torch.relu(F.linear(h, layer.weight.to(hidden_dtype), layer.bias.to(hidden_dtype)))
            out = F.linear(h.to(obs.dtype), linears[-1].weight, linears[-1].bias)
        mean, log_std = torch.split(out, self.action_dim, dim=-1)
        log_std = self.log_std_multiplier * log_std + self.log_std_offset
        return mean, torch.clamp(log_std, self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions and log π for standard-normal noise ``eps``.

        obs (N, d_s) with eps (N, d_a) -> (N, d_a), (N,); or eps (N, n, d_a) -> n samples per
        state, (N, n, d_a), (N, n) (the network runs once per state).
        """
        mean, log_std = self.mean_log_std(obs)
        return squashed_sample(mean, log_std, eps, self.max_action)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """CORL's evaluation action: max_action tanh(μ(s))."""
        mean, _ = self.mean_log_std(obs)
        return self.max_action * torch.tanh(mean)


class DeterministicActor(nn.Module):
    """TD3 / TD3+BC / BC actor (CORL td3_bc.py): MLP with ReLU, tanh output × max_action, default init."""

    def __init__(self, obs_dim: int, action_dim: int, hidden=(256, 256), *, max_action: float = 1.0):
        super().__init__()
        self.max_action = float(max_action)
        self.net = mlp((obs_dim, *hidden, action_dim), output_activation=nn.Tanh())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.max_action * self.net(obs)


class StackedCritics(nn.Module):
    """C critics Q_c(s, a) on cat(s, a), stored as (C, fan_in, fan_out) weights.

    ``init``: "corl_orthogonal" (CORL's orthogonal init per critic), "corl_default" (CORL's
    init_module_weights with the flag off) or "torch_default" (nn.Linear's own init, as
    CORL's TD3+BC and IQL critics use); ``init_scheme``: which CORL version's init_module_weights
    the two "corl_*" inits are (module docstring). Each critic is built as an nn.Sequential,
    initialised, then stacked, so critic c is exactly what CORL would build in that place of the
    RNG stream.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden=(256, 256, 256), *, n_critics: int = 2,
                 init: str = "corl_orthogonal", init_scheme: str = "corl_2023"):
        super().__init__()
        _check_scheme(init_scheme)
        nets = []
        for _ in range(n_critics):
            net = mlp((obs_dim + action_dim, *hidden, 1))
            if init == "corl_orthogonal":
                corl_init(net, orthogonal_init=True, init_scheme=init_scheme)
            elif init == "corl_default":
                corl_init(net, orthogonal_init=False, init_scheme=init_scheme)
            elif init != "torch_default":
                raise ValueError(f"unknown critic init {init!r}")
            nets.append([m for m in net if isinstance(m, nn.Linear)])
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.stack([n[l].weight.detach().T.contiguous() for n in nets]))
             for l in range(len(nets[0]))])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.stack([n[l].bias.detach()[None, :] for n in nets]))
             for l in range(len(nets[0]))])
        self.n_critics = n_critics

    def params(self, detached: bool = False):
        pairs = list(zip(self.weights, self.biases))
        return [(W.detach(), b.detach()) for W, b in pairs] if detached else pairs

    def forward_input(self, x: torch.Tensor, detached: bool = False,
                      hidden_dtype: torch.dtype | None = None) -> torch.Tensor:
        """x (N, d_s + d_a) or (C, N, d) -> (C, N). ``hidden_dtype``: as TanhGaussianActor.mean_log_std
        (hidden layers in that dtype, the output layer -- so Q itself -- in the parameters' dtype)."""
        pairs = self.params(detached)
        h = x.unsqueeze(0).expand(self.n_critics, -1, -1) if x.dim() == 2 else x
        if hidden_dtype is not None:
            h = h.to(hidden_dtype)
            pairs = [(W.to(hidden_dtype), b.to(hidden_dtype)) for W, b in pairs[:-1]] + [pairs[-1]]
        for W, b in pairs[:-1]:
            h = torch.relu(torch.baddbmm(b, h, W))
        W, b = pairs[-1]
        return torch.baddbmm(b, h.to(W.dtype), W).squeeze(-1)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, detached: bool = False,
                hidden_dtype: torch.dtype | None = None) -> torch.Tensor:
        """Q at (obs, actions): obs (N, d_s), actions (N, d_a) -> (C, N); actions (N, n, d_a) -> (C, N, n)."""
        if actions.dim() == 3:
            n = actions.shape[1]
            obs_rep = obs.unsqueeze(1).expand(-1, n, -1).reshape(-1, obs.shape[-1])
            q = self.forward_input(torch.cat([obs_rep, actions.reshape(-1, actions.shape[-1])], -1), detached,
                                   hidden_dtype)
            return q.reshape(self.n_critics, obs.shape[0], n)
        return self.forward_input(torch.cat([obs, actions], -1), detached, hidden_dtype)


def sac_networks(obs_dim: int, action_dim: int, cfg) -> tuple[StackedCritics, TanhGaussianActor]:
    """The twin critics and the actor of a SAC-family agent (``cfg``: SACConfig), initialised as
    ``cfg.orthogonal_init`` and ``cfg.init_scheme`` say, built in CORL's order (critic 1, critic 2,
    then the actor: train() in cql.py), drawing from torch's global RNG (see build_with_seed)."""
    scheme = getattr(cfg, "init_scheme", "corl_2023")
    critics = StackedCritics(obs_dim, action_dim, cfg.critic_hidden,
                             init="corl_orthogonal" if cfg.orthogonal_init else "corl_default", init_scheme=scheme)
    actor = TanhGaussianActor(obs_dim, action_dim, cfg.actor_hidden, max_action=cfg.max_action,
                              log_std_multiplier=cfg.log_std_multiplier, log_std_offset=cfg.log_std_offset,
                              log_std_min=cfg.log_std_min, log_std_max=cfg.log_std_max,
                              init_scheme=scheme, orthogonal_init=cfg.orthogonal_init)
    return critics, actor


# ----------------------------------------------------------------------------------------------
# The stacked critics on the pseudo rows, forward and backward by hand (the fused update paths of
# sac.py's FastSACAgent): no autograd graph over the 2|B|n pseudo pairs, optionally in bfloat16.


def _linear_pointwise_runs() -> bool:
    """Whether oneDNN's fused bfloat16 linear (``mkldnn._linear_pointwise``) runs on this CPU, with
    a bfloat16 and with a float32 bias. It exists in every x86 build of torch but needs AVX512-BF16
    or AMX to create its kernel; elsewhere (e.g. AVX2-only CPUs) it raises at the first call, and
    the bf16 paths use addmm in bfloat16 instead (the same accumulation; the bias rounded first)."""
    if not (getattr(torch.backends, "mkldnn", None) and torch.backends.mkldnn.is_available()
            and hasattr(torch.ops.mkldnn, "_linear_pointwise")):
        return False
    h, w = torch.ones(2, 8, dtype=torch.bfloat16), torch.ones(4, 8, dtype=torch.bfloat16)
    try:
        torch.ops.mkldnn._linear_pointwise(h, w, torch.ones(4, dtype=torch.bfloat16), "relu", [], "")
        torch.ops.mkldnn._linear_pointwise(h, w[:1], torch.ones(1), "none", [], "")
    except RuntimeError:
        return False
    return True


_HAS_LINEAR_POINTWISE = _linear_pointwise_runs()


@torch.no_grad()
def pseudo_forward(weights, biases, x: torch.Tensor, hidden_dtype: torch.dtype, *, round_output: bool = False,
                   mu_q: float = 0.0):
    """Stacked critics on the pseudo rows x (P, d) -> (Q (C, P), acts, h_out).

    weights[l] (C, in, out), biases[l] (C, 1, out); critic by critic (2-d products, which oneDNN
    runs with fused epilogues). Hidden layers compute in ``hidden_dtype``. The output layer:

    * ``round_output=False`` (``fused_bf16``): in the weights' dtype, from the last activation
      converted back (Q is never rounded to bfloat16);
    * ``round_output=True`` (``bf16``): in ``hidden_dtype`` too, with μ_Q folded into its float32
      bias, so that the one rounding to bfloat16 is of Q - μ_Q (the only thing the prior's value and
      gradient use), relative to Q - μ_Q itself -- never of Q before μ_Q is subtracted (with a large
      μ_Q that would lose Q - μ_Q's leading digits). oneDNN adds a float32 bias in float32 before
      it rounds. Saves converting the (P, hidden) activation to float32 per critic.

    ``acts[c][l]`` is critic c's hidden layer l input in ``hidden_dtype`` (acts[c][0] = x, then the
    ReLU outputs); ``h_out[c]`` the output layer's input as the output layer used it."""
    C = weights[0].shape[0]
    rounded = hidden_dtype != weights[0].dtype
    x_h = x.to(hidden_dtype)
    # every critic's hidden weights converted once, (C, out, in) as oneDNN's linear takes them
    w_h = [W.transpose(1, 2).to(hidden_dtype).contiguous() if rounded else W for W in weights[:-1]]
    b_h = [b.to(hidden_dtype) for b in biases[:-1]]
    fold = round_output and rounded and _HAS_LINEAR_POINTWISE
    if fold:
        w_out = weights[-1].transpose(1, 2).to(hidden_dtype).contiguous()        # (C, 1, hidden)
        b_out = (biases[-1] - mu_q).reshape(C, -1)                               # float32: Q - μ_Q
    acts, h_out, q = [], [], []
    for c in range(C):
        h = x_h
        acts_c = [h]
        for W, b in zip(w_h, b_h):
            h = _linear_relu_t(h, W[c], b[c]) if rounded else torch.addmm(b[c], h, W[c]).relu_()
            acts_c.append(h)
        if fold:
            dev = torch.ops.mkldnn._linear_pointwise(h, w_out[c], b_out[c], "none", [], "")
            q.append(dev.squeeze(-1).to(weights[-1].dtype) + mu_q)
            h_out.append(h)
        else:
            h32 = h.to(weights[-1].dtype)
            q.append(torch.addmm(biases[-1][c], h32, weights[-1][c]).squeeze(-1))
            h_out.append(h32)
        acts.append(acts_c)
    return torch.stack(q), acts, h_out


def _linear_relu_t(h: torch.Tensor, W_t: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """relu(h W + b) for one critic's layer, h (P, in) and W given transposed, W_t (out, in).

    In bfloat16 this is oneDNN's matrix product with the bias and the ReLU fused into its epilogue
    (``mkldnn._linear_pointwise``, the kernel torch.compile emits for Linear+ReLU on CPU): the
    same float32 accumulation and single rounding as addmm followed by relu, without two extra
    passes over the (P, out) activation."""
    if _HAS_LINEAR_POINTWISE:
        return torch.ops.mkldnn._linear_pointwise(h, W_t, b.reshape(-1), "relu", [], "")
    return torch.addmm(b, h, W_t.t()).relu_()


@torch.no_grad()
def pseudo_backward(weights, acts, h_out, grad_q: torch.Tensor, hidden_dtype: torch.dtype):
    """Gradients of Σ_c Σ_p grad_q[c, p] Q_c(x_p) w.r.t. every weight and bias (backprop by hand).

    ``acts``, ``h_out``: from :func:`pseudo_forward`. ReLU'(z) = [relu(z) > 0] is applied by aten's
    own ReLU backward (``threshold_backward``). Bias gradients Σ_p (dL/dz_p) are products with a
    ones row (a matrix-vector product, no reduction with a dtype conversion). Returns
    ([dW_l (C, in, out)], [db_l (C, 1, out)]) in the weights' dtype."""
    out_dtype = weights[-1].dtype
    L = len(weights)
    C, P = grad_q.shape
    ones = torch.ones(1, P, dtype=hidden_dtype)
    w_h = [W.to(hidden_dtype) for W in weights]           # converted once for both critics
    dW = [torch.empty_like(W) for W in weights]
    db = [torch.empty(W.shape[0], 1, W.shape[2], dtype=out_dtype) for W in weights]
    for c in range(C):
        g = grad_q[c].unsqueeze(-1)                                      # (P, 1)
        if h_out[c].dtype == out_dtype:
            torch.mm(h_out[c].t(), g, out=dW[-1][c])
        else:                                                            # the output layer ran rounded
            dW[-1][c] = h_out[c].t() @ g.to(h_out[c].dtype)
        db[-1][c] = g.sum(0, keepdim=True)
        # dL/d(last hidden activation): an outer product, formed in the hidden dtype
        gh = g.to(hidden_dtype) * w_h[-1][c].t()
        for l in range(L - 2, -1, -1):
            gh = torch.ops.aten.threshold_backward(gh, acts[c][l + 1], 0)     # ReLU'
            dW[l][c] = acts[c][l].t() @ gh
            db[l][c] = ones @ gh
            if l > 0:
                gh = gh @ w_h[l][c].t()
    return dW, db


class ValueNetwork(nn.Module):
    """IQL's V(s) (CORL iql.py ValueFunction): MLP with ReLU, default init."""

    def __init__(self, obs_dim: int, hidden=(256, 256)):
        super().__init__()
        self.net = mlp((obs_dim, *hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)


class GaussianActor(nn.Module):
    """IQL's policy (CORL iql.py GaussianPolicy): mean tanh(MLP(s)), state-independent log σ
    (a learned vector, init 0, clamped to [log_std_min, log_std_max]); evaluation acts with the
    mean, clipped to ±max_action."""

    def __init__(self, obs_dim: int, action_dim: int, hidden=(256, 256), *, max_action: float = 1.0,
                 log_std_min: float = -20.0, log_std_max: float = 2.0):
        super().__init__()
        self.net = mlp((obs_dim, *hidden, action_dim), output_activation=nn.Tanh())
        self.log_std = nn.Parameter(torch.zeros(action_dim))
        self.max_action = float(max_action)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        mean = self.net(obs)
        log_std = torch.clamp(self.log_std, self.log_std_min, self.log_std_max)
        z = (actions - mean) / torch.exp(log_std)
        return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.max_action * self.net(obs), -self.max_action, self.max_action)


def build_with_seed(seed: int, builder):
    """Build modules under a private copy of torch's global RNG seeded with ``seed`` (nn.Linear and
    nn.init draw from the global generator), leaving the caller's RNG state untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return builder()


def to_numpy_state(module: nn.Module) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}
