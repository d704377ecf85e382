"""A diagnostics-only stability verdict for a run of a CVP agent (App. H), without the simulator.

App. H: "the optimal regularisation strength should be as small as possible while still ensuring
stable training". This module says whether training was stable from the run's metric stream
alone -- the diagnostics the trainer logs every ``log_every`` updates -- and the dataset, with
every threshold derived from the data (rewards, γ, μ_Q, returns-to-go), none tuned per task.

The data's scale (:class:`DataScale`): with rewards in [r_min, r_max], no policy's value can leave
[min(r_min, 0), max(r_max, 0)] / (1 - γ) (a terminal makes the return shorter, never larger in
size), shifted by μ_Q when the prior mean is not 0. ``q_max`` = max(|r_min|, |r_max|) / (1 - γ) +
|μ_Q| is therefore a bound no correct critic exceeds, at any action.

The rule (:func:`verdict`), each check with its numbers:

1. **finite** -- every logged loss and Q value is finite.
2. **bounded** -- every logged Q statistic (largest Q at the data's actions, at the actor's
   actions, at the pseudo actions, the target's) stays within ``q_max`` in absolute value.
3. **not heading out** -- a least-squares line through each Q statistic over the last half of the
   logs, continued to ``horizon`` times the run's length (default 2: "trained as long again"),
   stays within ``q_max``: a critic still climbing fast at the end is not stable yet.
4. **Bellman loss within the value range** -- the last logged Bellman loss is below
   (q_max)^2: a squared TD error beyond the squared range of values means the fit has broken down.

*stable* iff all four pass. Beside the verdict, **over-regularised** flags a stable run whose mean
Q at the data's actions ended closer to μ_Q than halfway to the data's mean discounted
return-to-go: the prior term, not the data, set the values (App. H: "strong regularisation
generally leads to stable training ... but poor fitting to the value function").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: the Q statistics of a metric stream the checks read (whichever a run logged)
Q_KEYS = ("q1_max", "q2_max", "q_abs_max", "q_policy_max", "q_pseudo_max", "target_q_max")
#: the losses whose finiteness is checked; the first present is the Bellman loss of check 4
LOSS_KEYS = ("qf1_loss", "qf2_loss", "reg1_loss", "reg2_loss")


def returns_to_go(rewards, terminals, timeouts, gamma: float) -> np.ndarray:
    """Each transition's discounted return to the end of its trajectory in the data (a terminal or
    a timeout ends one; a dataset's last transition ends its trajectory; a timeout's continuation is
    not in the data, so its suffixes are cut there)."""
    out = np.empty(len(rewards))
    g = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        if terminals[i] or timeouts[i]:
            g = 0.0
        g = float(rewards[i]) + gamma * g
        out[i] = g
    return out


def supportable_q(rewards, terminals, timeouts, gamma: float) -> float:
    """The largest discounted return of any trajectory suffix in the data: what a critic of the
    data's own behaviour can support. Its limits: a policy that stitches pieces of trajectories
    can be worth more, and the trainer's q1_max is the largest Q over one batch of data pairs."""
    return float(returns_to_go(rewards, terminals, timeouts, gamma).max())


@dataclass(frozen=True)
class DataScale:
    """What the thresholds are made of: the reward range the critic trains on, γ, μ_Q and the
    data's mean discounted return-to-go."""

    r_min: float
    r_max: float
    gamma: float
    mu_q: float = 0.0
    mean_return_to_go: float | None = None

    @property
    def q_max(self) -> float:
        """max(|r_min|, |r_max|) / (1 - γ) + |μ_Q|: no policy's Q leaves [-q_max, q_max]."""
        return max(abs(self.r_min), abs(self.r_max)) / (1.0 - self.gamma) + abs(self.mu_q)

    @classmethod
    def from_data(cls, rewards, terminals, timeouts, gamma: float, mu_q: float = 0.0) -> DataScale:
        rewards = np.asarray(rewards, dtype=float)
        if rewards.size == 0 or not np.isfinite(rewards).all():
            raise ValueError("the rewards must be a non-empty array of finite numbers")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        rtg = returns_to_go(rewards, np.asarray(terminals), np.asarray(timeouts), gamma)
        return cls(float(rewards.min()), float(rewards.max()), float(gamma), float(mu_q), float(rtg.mean()))


def stability_scale(prepared, gamma: float) -> dict:
    """A run file's ``stability_scale`` (:class:`DataScale`'s fields) for the prepared data
    (:func:`impls.common.preprocess.prepare`: its mean return-to-go is the one it computed)."""
    return {"r_min": float(prepared.rewards.min()), "r_max": float(prepared.rewards.max()), "gamma": float(gamma),
            "mu_q": float(prepared.mu_q), "mean_return_to_go": float(prepared.mean_return_to_go)}


@dataclass
class Verdict:
    """``stable``, the checks ``[(name, passed, numbers)]``, the over-regularisation flag and the
    value fit it is read from, (last mean Q at the data's actions − μ_Q) / (the data's mean
    return-to-go − μ_Q) (both None when the stream or the data cannot say)."""

    stable: bool
    checks: list = field(default_factory=list)
    over_regularised: bool | None = None
    value_fit: float | None = None

    @property
    def reasons(self) -> list[str]:
        return [f"{name}: {numbers}" for name, passed, numbers in self.checks if not passed]

    def summary(self) -> str:
        word = "stable" if self.stable else "unstable (" + "; ".join(self.reasons) + ")"
        if self.over_regularised:
            word += ", over-regularised"
            if self.value_fit is not None:
                word += f" (mean Q at {self.value_fit:.2f} of the return-to-go)"
        return word


def _series(stream: dict, key: str) -> tuple[np.ndarray, np.ndarray] | None:
    values = stream.get(key)
    if values is None:
        return None
    y = np.array([np.nan if v is None else v for v in values], dtype=float)
    x = np.asarray(stream.get("step", np.arange(1, len(y) + 1)), dtype=float)
    if len(x) != len(y):
        raise ValueError(f"the stream's 'step' has {len(x)} entries but {key!r} has {len(y)}")
    return x, y


def verdict(stream: dict, scale: DataScale, horizon: float = 2.0) -> Verdict:
    """The stability verdict of one run's metric stream ({"step": [...], "q1_max": [...], ...},
    the trainer's diagnostics) on data of ``scale`` (see the module docstring for the rule)."""
    if horizon < 1.0:
        raise ValueError(f"horizon is a multiple of the run's length (>= 1), got {horizon}")
    q_series = {k: s for k in Q_KEYS if (s := _series(stream, k)) is not None}
    loss_series = {k: s for k in LOSS_KEYS if (s := _series(stream, k)) is not None}
    if not q_series:
        raise ValueError(f"the stream has none of the Q statistics {list(Q_KEYS)}: was it logged by a CVP agent?")
    bound, checks = scale.q_max, []

    bad = [k for k, (_, y) in {**q_series, **loss_series}.items() if not np.isfinite(y).all()]
    checks.append(("finite", not bad, f"non-finite values in {bad}" if bad else "all finite"))

    peaks = {k: float(np.nanmax(np.abs(y))) for k, (_, y) in q_series.items() if np.isfinite(y).any()}
    worst = max(peaks, key=peaks.get) if peaks else None
    over = {k: v for k, v in peaks.items() if v > bound}
    checks.append(("bounded", not over and not bad,
                   (f"max |{worst}| {peaks[worst]:.4g} vs q_max {bound:.4g}" if worst else "no finite Q")))

    heading = {}
    for k, (x, y) in q_series.items():
        half = slice(len(x) // 2, None)
        xs, ys = x[half], y[half]
        ok = np.isfinite(ys)
        if ok.sum() < 2 or np.ptp(xs[ok]) == 0:
            continue
        slope, intercept = np.polyfit(xs[ok], ys[ok], 1)
        projected = slope * horizon * x[-1] + intercept
        if abs(projected) > bound:
            heading[k] = projected
    checks.append(("not heading out", not heading,
                   ", ".join(f"{k} heads to {v:.4g} at {horizon:g}x the run" for k, v in heading.items())
                   or f"every Q statistic stays within {bound:.4g} at {horizon:g}x the run"))

    if loss_series:
        name, (_, y) = next(iter(loss_series.items()))
        last = y[np.isfinite(y)][-1] if np.isfinite(y).any() else math.inf
        checks.append(("Bellman loss within the value range", bool(last <= bound ** 2),
                       f"last {name} {last:.4g} vs q_max^2 {bound ** 2:.4g}"))

    stable = all(passed for _, passed, _ in checks)
    over_reg = fit = None
    q_mean = _series(stream, "q1_mean")
    if q_mean is not None and scale.mean_return_to_go is not None:
        y = q_mean[1][np.isfinite(q_mean[1])]
        if y.size and abs(scale.mean_return_to_go - scale.mu_q) > 0:
            fit = float((y[-1] - scale.mu_q) / (scale.mean_return_to_go - scale.mu_q))
            if stable:                           # |Q - μ_Q| < half of |return-to-go - μ_Q|
                over_reg = bool(abs(fit) < 0.5)
    return Verdict(stable, checks, over_reg, fit)
