"""Behaviour policies for the dataset forge, framework-free (NumPy), stored as small ``.npz`` files.

A policy is CORL's ``TanhGaussianPolicy`` (impls/torch_impl/deep/networks.TanhGaussianActor):
an MLP whose output splits into μ(s) and ℓ(s), log σ = clamp(m ℓ(s) + o, log_std_min,
log_std_max), a = max_action tanh(μ + σ ε). Forging needs only its forward pass, so the
forge does not depend on torch, and its action noise comes from the forge's own per-episode
generator (a resumed forge reproduces the same episodes).

Shipped medium policies live in ``impls/data/behaviour_policies/<task>-medium.npz`` with a
JSON sidecar saying how they were trained (impls/data/behaviour.py).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impls import resources

#: where shipped behaviour policies are committed
SHIPPED_DIR = resources.behaviour_policies_dir()   # shipped in the wheel (impls.resources)


@dataclass(frozen=True, eq=False)
class TanhGaussianPolicy:
    weights: tuple[np.ndarray, ...]   # (fan_in, fan_out) per Linear layer, float32
    biases: tuple[np.ndarray, ...]
    log_std_multiplier: float = 1.0
    log_std_offset: float = 0.0
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    max_action: float = 1.0
    info: dict = field(default_factory=dict)   # how it was made (not part of the checksum)

    def __post_init__(self) -> None:
        if len(self.weights) != len(self.biases) or not self.weights:
            raise ValueError("a policy needs one bias per weight matrix and at least one layer")
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(f"layer {i}: weight {w.shape} and bias {b.shape} do not fit")
        for w0, w1 in zip(self.weights[:-1], self.weights[1:]):
            if w0.shape[1] != w1.shape[0]:
                raise ValueError(f"layer sizes do not chain: {w0.shape} then {w1.shape}")
        if self.weights[-1].shape[1] % 2:
            raise ValueError("the last layer must output 2 * action_dim values (mean and log-std halves)")

    @property
    def obs_dim(self) -> int:
        return int(self.weights[0].shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.weights[-1].shape[1] // 2)

    def mean_log_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = np.maximum(h, 0.0)
        mean, raw = h[..., :self.action_dim], h[..., self.action_dim:]
        log_std = np.clip(self.log_std_multiplier * raw + self.log_std_offset, self.log_std_min, self.log_std_max)
        return mean, log_std

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """max_action tanh(μ + σ ε) with ε ~ N(0, I) from ``rng``; rng None: max_action tanh(μ)."""
        mean, log_std = self.mean_log_std(obs)
        u = mean if rng is None else mean + np.exp(log_std) * rng.standard_normal(mean.shape).astype(np.float32)
        return (self.max_action * np.tanh(u)).astype(np.float32)

    def _scalars(self) -> np.ndarray:
        return np.array([self.log_std_multiplier, self.log_std_offset, self.log_std_min, self.log_std_max,
                         self.max_action], dtype=np.float64)

    def checksum(self) -> str:
        """sha256 of the parameters (what the forge records; independent of the file's zip layout)."""
        h = hashlib.sha256()
        for a in (*self.weights, *self.biases, self._scalars()):
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        return h.hexdigest()

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)} | {f"b{i}": b for i, b in enumerate(self.biases)}
        np.savez(path, scalars=self._scalars(), info=np.array(json.dumps(self.info)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> TanhGaussianPolicy:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"behaviour policy file {path} does not exist")
        with np.load(path, allow_pickle=False) as z:
            n = sum(1 for k in z.files if k.startswith("w"))
            if n == 0 or "scalars" not in z.files:
                raise ValueError(f"{path} is not a behaviour policy file (expected w0.., b0.., scalars)")
            s = z["scalars"]
            return cls(tuple(z[f"w{i}"].astype(np.float32) for i in range(n)),
                       tuple(z[f"b{i}"].astype(np.float32) for i in range(n)),
                       *map(float, s), info=json.loads(str(z["info"])) if "info" in z.files else {})


def random_policy(obs_dim: int, action_dim: int, seed: int, hidden=(256, 256)) -> TanhGaussianPolicy:
    """A randomly initialised tanh-Gaussian policy, as D4RL's ``random`` datasets used.

    D4RL's random data came from rlkit's untrained ``TanhGaussianPolicy``: hidden layers with
    fan-in uniform init and output layers with tiny weights (so μ ≈ 0 and log σ ≈ 0, actions
    ≈ tanh(N(0, I))). We initialise the hidden layers like nn.Linear (U(±1/√fan_in)), the
    output layer U(±1e-3), and log σ = ℓ(s) (multiplier 1, offset 0).
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7A11D]))
    sizes = (obs_dim, *hidden, 2 * action_dim)
    weights, biases = [], []
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        bound = 1e-3 if i == len(sizes) - 2 else 1.0 / np.sqrt(fan_in)
        weights.append(rng.uniform(-bound, bound, (fan_in, fan_out)).astype(np.float32))
        biases.append(rng.uniform(-bound, bound, fan_out).astype(np.float32))
    return TanhGaussianPolicy(tuple(weights), tuple(biases), 1.0, 0.0,
                              info={"kind": "random", "seed": seed, "init": "hidden U(±1/sqrt(fan_in)), output U(±1e-3)"})


def from_torch_actor(actor, info: dict | None = None) -> TanhGaussianPolicy:
    """Export a TanhGaussianActor (``.base`` nn.Sequential of Linear/ReLU, scalar log-std params)."""
    import torch.nn as nn  # here, not at the top: torch is an optional extra (exporting a torch actor)

    linears = [m for m in actor.base if isinstance(m, nn.Linear)]
    return TanhGaussianPolicy(
        tuple(m.weight.detach().cpu().numpy().T.astype(np.float32).copy() for m in linears),
        tuple(m.bias.detach().cpu().numpy().astype(np.float32).copy() for m in linears),
        float(actor.log_std_multiplier.detach()), float(actor.log_std_offset.detach()), float(actor.log_std_min),
        float(actor.log_std_max), float(actor.max_action), info=dict(info or {}))


def from_parameters(flat: dict, *, log_std_min: float, log_std_max: float, max_action: float,
                    info: dict | None = None) -> TanhGaussianPolicy:
    """Export an actor given in torch's parameter naming, as both frameworks' agents give it
    (``parameters_numpy()``): ``actor.base.<i>.weight`` (fan_out, fan_in) and ``.bias`` for the Linear
    layers at even indices of ``actor.base``, ``actor.log_std_multiplier``, ``actor.log_std_offset``."""
    idx = sorted(int(k.split(".")[2]) for k in flat if k.startswith("actor.base.") and k.endswith(".weight"))
    if not idx:
        raise ValueError("no actor layers (actor.base.<i>.weight) among the parameters")
    return TanhGaussianPolicy(
        tuple(np.asarray(flat[f"actor.base.{i}.weight"]).T.astype(np.float32).copy() for i in idx),
        tuple(np.asarray(flat[f"actor.base.{i}.bias"]).astype(np.float32).copy() for i in idx),
        float(np.asarray(flat["actor.log_std_multiplier"])), float(np.asarray(flat["actor.log_std_offset"])),
        float(log_std_min), float(log_std_max), float(max_action), info=dict(info or {}))


def shipped_policy_path(task: str, kind: str) -> Path:
    return SHIPPED_DIR / f"{task}-{kind}.npz"
