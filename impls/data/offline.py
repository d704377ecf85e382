"""The one offline dataset type every deep trainer consumes (Sec. 6, App. G).

An :class:`OfflineDataset` is a flat set of transitions in D4RL's ``qlearning_dataset``
layout, float32:

    observations (N, d_s), actions (N, d_a), rewards (N,), next_observations (N, d_s),
    terminals (N,) 0/1, timeouts (N,) 0/1

plus what evaluation needs: the Gymnasium environment id to evaluate in, the reference
returns for D4RL-style normalised scores (``100 (R - R_random) / (R_expert - R_random)``),
where those references come from (``ref_source``: "d4rl" for D4RL's published numbers, or
the forged dataset's own), and a provenance dict (how it was made or where it was read).

``terminals[i] = 1`` means s'_i is a true terminal state (γ_i = 0 in Eq. 1); ``timeouts[i] = 1``
means the episode was cut by a time limit after transition i, which is *not* a terminal:
the target still bootstraps from s'_i (D4RL semantics; erratum ``eq4-terminal-discount``).

Validation is all-or-nothing: a malformed array raises ValueError naming the field and the
first bad index, and no dataset object is made.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from impls.data.tasks import env_spaces

#: the transition arrays, in the order trainers read them
FIELDS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")

#: D4RL's reference returns (d4rl/infos.py REF_MIN_SCORE / REF_MAX_SCORE), per locomotion task;
#: the same for every dataset kind of a task (random, medium, ..., expert).
D4RL_REF_RETURNS = {
    "halfcheetah": (-280.178953, 12135.0),
    "hopper": (-20.272305, 3234.3),
    "walker2d": (1.629008, 4592.3),
}


def _first_bad(mask: np.ndarray) -> int:
    """Index of the first transition (row) where ``mask`` is True."""
    flat = mask.reshape(mask.shape[0], -1).any(axis=1) if mask.ndim > 1 else mask
    return int(np.flatnonzero(flat)[0])


def validate_arrays(arrays: dict, *, obs_dim: int | None = None, action_dim: int | None = None,
                    action_low: float | np.ndarray | None = None,
                    action_high: float | np.ndarray | None = None, fields: tuple[str, ...] = FIELDS,
                    where: str | None = None, unit: str = "index", dtype=np.float32,
                    labels: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Check a dict of transition arrays and return copies of dtype ``dtype``; ValueError otherwise.

    The suite's one validator of transition arrays (the offline datasets' loaders and the GP
    experiments' :class:`~impls.data.gp_datasets.TransitionDataset` both call it). Every message
    names the field and, for bad values, the first bad position, and says what was expected.
    ``obs_dim`` / ``action_dim`` / ``action_low`` / ``action_high`` (from the evaluation
    environment's spaces) are checked when given. ``fields`` are the arrays to check (D4RL files
    have no next_observations: ``impls.data.d4rl``; the GP datasets no timeouts), ``where``
    prefixes every message (a file name), ``unit`` names a position ("index" of a transition,
    "row" of a file) and ``labels`` renames fields in messages (the GP datasets' ``states``).
    """
    pre = f"{where}: " if where else ""
    count = {"index": "transitions", "row": "rows"}.get(unit, f"{unit}s")
    label = (lambda name: repr((labels or {}).get(name, name)))  # noqa: E731
    missing = [k for k in fields if k not in arrays]
    if missing:
        raise ValueError(f"{pre}dataset is missing field(s) {missing}; expected all of {list(fields)}")
    out = {}
    for name in fields:
        try:
            out[name] = np.array(arrays[name], dtype=dtype)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{pre}field {label(name)} is not a numeric array: {exc}") from None
    for name in ("observations", "actions", "next_observations"):
        if name in out and out[name].ndim != 2:
            raise ValueError(f"{pre}field {label(name)} must be 2-D (N, dim), got shape {out[name].shape}")
    for name in ("rewards", "terminals", "timeouts"):
        if name not in out:
            continue
        if out[name].ndim == 2 and out[name].shape[1] == 1:
            out[name] = out[name][:, 0]
        if out[name].ndim != 1:
            raise ValueError(f"{pre}field {label(name)} must be 1-D (N,), got shape {out[name].shape}")
    n = len(out["observations"])
    if n == 0:
        raise ValueError(f"{pre}dataset is empty (0 transitions)")
    lengths = {(labels or {}).get(k, k): len(v) for k, v in out.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"{pre}fields have different numbers of {count}: {lengths}")
    if "next_observations" in out and out["next_observations"].shape[1] != out["observations"].shape[1]:
        raise ValueError(f"{pre}field {label('next_observations')} has dimension {out['next_observations'].shape[1]}, "
                         f"{label('observations')} has {out['observations'].shape[1]}")
    for name in fields:
        bad = ~np.isfinite(out[name])
        if bad.any():
            raise ValueError(f"{pre}field {label(name)} has a NaN or inf value at {unit} {_first_bad(bad)}")
    for name in ("terminals", "timeouts"):
        if name not in out:
            continue
        bad = (out[name] != 0.0) & (out[name] != 1.0)
        if bad.any():
            i = _first_bad(bad)
            raise ValueError(f"{pre}field {label(name)} must be 0/1, got {out[name][i].item()!r} at {unit} {i}")
    check_spaces(out, obs_dim=obs_dim, action_dim=action_dim, action_low=action_low, action_high=action_high,
                 pre=pre, unit=unit)
    return out


def check_spaces(arrays: dict, *, obs_dim: int | None = None, action_dim: int | None = None,
                 action_low: float | np.ndarray | None = None, action_high: float | np.ndarray | None = None,
                 pre: str = "", unit: str = "index") -> None:
    """The checks of the arrays against an environment's spaces (see :func:`validate_arrays`):
    the observation / action dimensions, and every action inside [action_low, action_high]; the
    message names the field, the first bad position, the action component and its value."""
    if obs_dim is not None and arrays["observations"].shape[1] != obs_dim:
        raise ValueError(f"{pre}field 'observations' has dimension {arrays['observations'].shape[1]}, but the "
                         f"environment's observations have dimension {obs_dim}")
    if action_dim is not None and arrays["actions"].shape[1] != action_dim:
        raise ValueError(f"{pre}field 'actions' has dimension {arrays['actions'].shape[1]}, but the "
                         f"environment's actions have dimension {action_dim}")
    if action_low is None and action_high is None:
        return
    acts = arrays["actions"]
    lo = np.broadcast_to(-np.inf if action_low is None else np.asarray(action_low, dtype=np.float32), acts.shape[1:])
    hi = np.broadcast_to(np.inf if action_high is None else np.asarray(action_high, dtype=np.float32), acts.shape[1:])
    bad = (acts < lo) | (acts > hi) | np.isnan(acts)
    if bad.any():
        i = _first_bad(bad)
        j = int(np.flatnonzero(bad[i])[0])
        raise ValueError(f"{pre}field 'actions' lies outside the action space [{np.min(lo)}, {np.max(hi)}] at {unit} "
                         f"{i}: actions[{i}][{j}] = {acts[i, j].item()!r}, outside [{lo[j].item()}, {hi[j].item()}] "
                         f"(the row is {acts[i].tolist()})")


def check_env_compatible(dataset: OfflineDataset, *, max_action: float | None = None) -> None:
    """Check ``dataset`` against its evaluation environment (``dataset.env_id``; nothing to check
    without one): the observation and action dimensions, every action inside the environment's
    action space, and, given the actor's ``max_action``, that the actor's range [-max_action,
    max_action] lies inside it too. ValueError naming the dataset, the field, the first bad
    index and value. The training loop calls it before a run starts (as ``dataset.check_env_compatible``)."""
    if dataset.env_id is None:
        return
    # here, not at the top: impls.envs (which registers the cvp/ environments) loads gymnasium, the
    # optional `envs` extra, needed only for a dataset with an environment
    import impls.envs  # noqa: F401

    sp = env_spaces(dataset.env_id)
    pre = f"dataset {dataset.name!r} (evaluated in {dataset.env_id}): "
    check_spaces(dataset.arrays(), obs_dim=sp.obs_dim, action_dim=sp.action_dim, action_low=sp.action_low,
                 action_high=sp.action_high, pre=pre)
    if max_action is not None and (max_action > float(np.min(sp.action_high)) or -max_action < float(np.max(sp.action_low))):
        raise ValueError(f"max_action must keep the actor inside {dataset.env_id}'s action space "
                         f"[{float(np.min(sp.action_low))}, {float(np.max(sp.action_high))}], got {max_action!r}")


@dataclass(frozen=True, eq=False)
class OfflineDataset:
    """Flat float32 transitions plus evaluation metadata (see the module docstring)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    env_id: str | None = None          # Gymnasium id to evaluate in (None: no evaluation)
    ref_min_score: float | None = None  # return of a random policy (normalised score 0)
    ref_max_score: float | None = None  # return of an expert policy (normalised score 100)
    ref_source: str = "none"            # "d4rl", "forged:<dataset id>", or "none"
    provenance: dict = field(default_factory=dict)
    name: str = "dataset"

    def __post_init__(self) -> None:
        arrays = validate_arrays({k: getattr(self, k) for k in FIELDS})
        for k, v in arrays.items():
            v.setflags(write=False)
            object.__setattr__(self, k, v)
        if (self.ref_min_score is None) != (self.ref_max_score is None):
            raise ValueError("give both ref_min_score and ref_max_score, or neither")
        if self.ref_min_score is not None and not self.ref_max_score > self.ref_min_score:
            raise ValueError(f"ref_max_score ({self.ref_max_score}) must exceed ref_min_score ({self.ref_min_score})")

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[1])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in FIELDS}

    def normalized_score(self, returns) -> np.ndarray:
        """D4RL's normalised score, 100 (R - R_random) / (R_expert - R_random)."""
        if self.ref_min_score is None:
            raise ValueError(f"dataset {self.name!r} has no reference returns; normalised scores are undefined")
        r = np.asarray(returns, dtype=np.float64)
        return 100.0 * (r - self.ref_min_score) / (self.ref_max_score - self.ref_min_score)

    def state_mean_std(self, eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """CORL's state normalisation statistics: mean and std (+ eps) of the observations."""
        obs = self.observations.astype(np.float64)
        return obs.mean(0).astype(np.float32), (obs.std(0) + eps).astype(np.float32)

    def reward_range(self) -> tuple[float, float]:
        return float(self.rewards.min()), float(self.rewards.max())

    def check_env_compatible(self, *, max_action: float | None = None) -> None:
        """:func:`check_env_compatible` on this dataset (the training loop calls it before a run
        starts, through the dataset it is given: the loop imports nothing of ``impls.data``)."""
        check_env_compatible(self, max_action=max_action)

    def fingerprint(self) -> str:
        """A short hash of the transition arrays (for checkpoints and run files)."""
        h = hashlib.sha256()
        for k in FIELDS:
            a = np.ascontiguousarray(getattr(self, k))
            h.update(k.encode())
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        return h.hexdigest()[:16]
