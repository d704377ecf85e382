"""Framework-free initial weights of the SAC-family networks, as CORL initialises them (NumPy).

The torch agent draws its weights from torch's RNG (``impls.torch_impl.deep.networks``); a jax
run that must start from the same weights takes that agent's ``parameters_numpy()``. A jax run
on its own starts from :func:`sac_initial_parameters`: the same distributions, drawn with
NumPy, in the same naming (so the two are interchangeable):

    actor.base.{0,2,4,6}.weight (out, in), actor.base.{..}.bias (out,),
    actor.log_std_multiplier (), actor.log_std_offset (),
    critics.weights.{l} (C, in, out), critics.biases.{l} (C, 1, out), and target_critics.* (copies).

CORL's init (see networks.py), by ``cfg.init_scheme``:

* ``"corl_2023"`` (the default; CORL's cql.py since 52aa3cf, 2023-06-14): critics orthogonal, gain √2
  for hidden layers, 1e-2 for the last, biases 0 (``orthogonal_init=True``; with False the hidden
  layers keep nn.Linear's default and the last is xavier_uniform(1e-2), bias 0); the actor always
  gets nn.Linear's default hidden layers and a xavier_uniform(1e-2) last layer with zero bias.
* ``"corl_2022"`` (CORL 12a5fc1 .. a89ebb5, 2022-10-24 .. 2023-05-23): with ``orthogonal_init=True``
  every Linear layer of the actor and the critics, the output layers too, orthogonal with gain √2
  and bias 0; with False, each network's last layer xavier_uniform(1e-2) (bias left at nn.Linear's
  default) and the hidden layers nn.Linear's default -- the actor and the critics alike.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from impls.common.deep_configs import INIT_SCHEMES


def linear_default(rng: np.random.Generator, fan_in: int, fan_out: int):
    """nn.Linear's init: kaiming_uniform(a=√5) = U(±1/√fan_in) weights, U(±1/√fan_in) biases."""
    bound = 1.0 / math.sqrt(fan_in)
    return rng.uniform(-bound, bound, (fan_out, fan_in)), rng.uniform(-bound, bound, fan_out)


def orthogonal(rng: np.random.Generator, rows: int, cols: int, gain: float) -> np.ndarray:
    """nn.init.orthogonal_: QR of a standard-normal matrix with the sign of R's diagonal fixed."""
    flat = rng.standard_normal((rows, cols))
    if rows < cols:
        flat = flat.T
    q, r = np.linalg.qr(flat)
    q = q * np.sign(np.diag(r))
    if rows < cols:
        q = q.T
    return gain * q


def xavier_uniform(rng: np.random.Generator, fan_in: int, fan_out: int, gain: float) -> np.ndarray:
    bound = gain * math.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-bound, bound, (fan_out, fan_in))


def _check_scheme(init_scheme: str) -> None:
    if init_scheme not in INIT_SCHEMES:
        raise ValueError(f"init_scheme must be one of {list(INIT_SCHEMES)}, got {init_scheme!r}")


def _corl_2022_layers(rng, sizes, orthogonal_init: bool):
    """One network as CORL 2022's ``init_module_weights`` leaves it (actor or critic alike)."""
    layers = []
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        last = i == len(sizes) - 2
        if orthogonal_init:
            w, b = orthogonal(rng, fan_out, fan_in, math.sqrt(2)), np.zeros(fan_out)
        elif last:
            w = xavier_uniform(rng, fan_in, fan_out, 1e-2)
            b = linear_default(rng, fan_in, fan_out)[1]           # CORL leaves the last bias at nn.Linear's
        else:
            w, b = linear_default(rng, fan_in, fan_out)
        layers.append((w, b))
    return layers


def _critic_layers(rng, sizes, orthogonal_init: bool, init_scheme: str = "corl_2023"):
    """One critic as CORL builds it: [(weight (out, in), bias (out,)), ...]."""
    _check_scheme(init_scheme)
    if init_scheme == "corl_2022":
        return _corl_2022_layers(rng, sizes, orthogonal_init)
    layers = []
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        last = i == len(sizes) - 2
        if orthogonal_init:
            w = orthogonal(rng, fan_out, fan_in, 1e-2 if last else math.sqrt(2))
            b = np.zeros(fan_out)
        elif last:
            w, b = xavier_uniform(rng, fan_in, fan_out, 1e-2), np.zeros(fan_out)
        else:
            w, b = linear_default(rng, fan_in, fan_out)
        layers.append((w, b))
    return layers


def sac_initial_parameters(obs_dim: int, action_dim: int, cfg, seed: int, *, n_critics: int = 2,
                           dtype=np.float32) -> dict[str, np.ndarray]:
    """Initial actor, twin critics and target critics of a SAC-family agent (``cfg``: SACConfig)."""
    scheme = getattr(cfg, "init_scheme", "corl_2023")
    _check_scheme(scheme)
    rng = np.random.default_rng(seed)
    out: dict[str, np.ndarray] = {}
    critic_sizes = (obs_dim + action_dim, *cfg.critic_hidden, 1)
    critics = [_critic_layers(rng, critic_sizes, cfg.orthogonal_init, scheme) for _ in range(n_critics)]
    for l in range(len(critic_sizes) - 1):
        out[f"critics.weights.{l}"] = np.stack([c[l][0].T for c in critics]).astype(dtype)
        out[f"critics.biases.{l}"] = np.stack([c[l][1][None, :] for c in critics]).astype(dtype)
    actor_sizes = (obs_dim, *cfg.actor_hidden, 2 * action_dim)
    actor = _corl_2022_layers(rng, actor_sizes, cfg.orthogonal_init) if scheme == "corl_2022" else None
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(actor_sizes)):
        if actor is not None:
            w, b = actor[i]
        elif i == len(actor_sizes) - 2:
            w, b = xavier_uniform(rng, fan_in, fan_out, 1e-2), np.zeros(fan_out)
        else:
            w, b = linear_default(rng, fan_in, fan_out)
        out[f"actor.base.{2 * i}.weight"] = w.astype(dtype)
        out[f"actor.base.{2 * i}.bias"] = b.astype(dtype)
    out["actor.log_std_multiplier"] = np.asarray(cfg.log_std_multiplier, dtype)
    out["actor.log_std_offset"] = np.asarray(cfg.log_std_offset, dtype)
    for k in [k for k in out if k.startswith("critics.")]:
        out[f"target_{k}"] = out[k].copy()
    return out
