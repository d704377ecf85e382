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


def corl_init(module: nn.Sequential, orthogonal_init: bool) -> None:
    """CORL's init_module_weights (see the module docstring)."""
    linears = [m for m in module if isinstance(m, nn.Linear)]
    if orthogonal_init:
        for layer in linears[:-1]:
            nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
            nn.init.constant_(layer.bias, 0.0)
        nn.init.orthogonal_(linears[-1].weight, gain=1e-2)
    else:
        nn.init.xavier_uniform_(linears[-1].weight, gain=1e-2)
    nn.init.constant_(linears[-1].bias, 0.0)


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
                 log_std_min: float = -20.0, log_std_max: float = 2.0):
        super().__init__()
        self.action_dim = action_dim
        self.max_action = float(max_action)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.base = mlp((obs_dim, *hidden, 2 * action_dim))
        corl_init(self.base, orthogonal_init=False)        # what CORL's code applies to the actor
        self.log_std_multiplier = nn.Parameter(torch.tensor(float(log_std_multiplier)))
        self.log_std_offset = nn.Parameter(torch.tensor(float(log_std_offset)))

    def mean_log_std(self, obs: torch.Tensor, hidden_dtype: torch.dtype | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """μ(s), log σ(s). ``hidden_dtype`` (e.g. bfloat16): the hidden layers' products and
        activations in that dtype (float32 accumulation), the output layer and all that follows in
        the parameters' dtype (fast_sac's ``bf16`` path); None: the network as it is."""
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
        if eps.dim() == 3:
            mean, log_std = mean.unsqueeze(1), log_std.unsqueeze(1)
        std = torch.exp(log_std)
        u = mean + std * eps
        log_prob = (-0.5 * eps * eps - log_std - 0.5 * math.log(2 * math.pi)
                    - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return self.max_action * torch.tanh(u), log_prob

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
    CORL's TD3+BC and IQL critics use). Each critic is built as an nn.Sequential, initialised,
    then stacked, so critic c is exactly what CORL would build in that place of the RNG stream.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden=(256, 256, 256), *, n_critics: int = 2,
                 init: str = "corl_orthogonal"):
        super().__init__()
        nets = []
        for _ in range(n_critics):
            net = mlp((obs_dim + action_dim, *hidden, 1))
            if init == "corl_orthogonal":
                corl_init(net, orthogonal_init=True)
            elif init == "corl_default":
                corl_init(net, orthogonal_init=False)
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
