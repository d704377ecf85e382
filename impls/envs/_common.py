"""Shared helpers for the exact-inference (GP) environments: input checks and vectorised rollouts.

Both environments of the GP experiments (the sparse mountain car of Section 5.2 / App. D and
the continuous maze of App. F) are deterministic, so a rollout of a deterministic policy from
many start states is a loop over time steps in which every still-running episode advances by
one vectorised call of the environment's ``step_dynamics``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

PolicyFn = Callable[[np.ndarray], np.ndarray]
StepFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def as_batch(x, dim: int, name: str, *, allow_flat: bool = False) -> np.ndarray:
    """``x`` as a finite float64 array of shape (N, dim); raise ValueError with a clear message.

    allow_flat -- also accept a 1-D array of length N when dim == 1 (a batch of scalars).
    """
    arr = np.asarray(x, dtype=np.float64)
    if allow_flat and dim == 1 and arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {np.shape(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf entries")
    return arr


def check_same_length(**arrays: np.ndarray) -> int:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"batch sizes differ: {lengths}")
    return next(iter(lengths.values()))


@dataclass(frozen=True)
class Rollout:
    """Trajectories of a deterministic policy from n start states, padded to a common length.

    states      -- (n, max_steps + 1, d_s); states[i, t] is s_t of episode i, NaN after its end
                   (states[i, lengths[i]] is the last state, the goal state if it reached it).
    actions     -- (n, max_steps, d_a); the action the policy returned (before the environment
                   clips it), NaN after the end.
    rewards     -- (n, max_steps); 0 after the end.
    lengths     -- (n,) number of steps taken (= steps to goal when reached_goal).
    reached_goal-- (n,) bool; True if the episode terminated at the goal within max_steps.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    lengths: np.ndarray
    reached_goal: np.ndarray

    @property
    def n(self) -> int:
        return len(self.lengths)

    @property
    def returns(self) -> np.ndarray:
        """Undiscounted return of each episode (1.0 for a goal-reaching episode: sparse reward)."""
        return self.rewards.sum(axis=1)

    @property
    def steps_to_goal(self) -> np.ndarray:
        """(n,) int: steps needed to reach the goal, -1 where the goal was not reached."""
        return np.where(self.reached_goal, self.lengths, -1)

    def trajectory(self, i: int) -> dict[str, np.ndarray]:
        """Unpadded arrays of episode i: states (T+1, d_s), actions (T, d_a), rewards (T,)."""
        T = int(self.lengths[i])
        return {
            "states": self.states[i, : T + 1],
            "actions": self.actions[i, :T],
            "rewards": self.rewards[i, :T],
        }


def rollout(step_fn: StepFn, policy_fn: PolicyFn, starts, *, state_dim: int, action_dim: int,
            max_steps: int) -> Rollout:
    """Run ``policy_fn`` from every row of ``starts`` until termination or ``max_steps`` steps.

    policy_fn receives the (M, state_dim) float64 states of the M episodes still running and must
    return (M, action_dim) actions (a flat (M,) array is accepted when action_dim == 1).
    """
    starts = as_batch(starts, state_dim, "starts")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    n = len(starts)
    states = np.full((n, max_steps + 1, state_dim), np.nan)
    actions = np.full((n, max_steps, action_dim), np.nan)
    rewards = np.zeros((n, max_steps))
    lengths = np.zeros(n, dtype=np.int64)
    reached = np.zeros(n, dtype=bool)
    states[:, 0] = starts
    active = np.arange(n)
    current = starts.copy()
    for t in range(max_steps):
        if active.size == 0:
            break
        raw = np.asarray(policy_fn(current), dtype=np.float64)
        if raw.shape == (len(active),) and action_dim == 1:
            raw = raw[:, None]
        if raw.shape != (len(active), action_dim):
            raise ValueError(
                f"policy_fn returned shape {raw.shape} for {len(active)} states; "
                f"expected ({len(active)}, {action_dim})")
        if not np.all(np.isfinite(raw)):
            raise ValueError(f"policy_fn returned NaN or inf actions at step {t}")
        nxt, rew, term = step_fn(current, raw)
        actions[active, t] = raw
        rewards[active, t] = rew
        states[active, t + 1] = nxt
        lengths[active] = t + 1
        reached[active[term]] = True
        keep = ~term
        active = active[keep]
        current = nxt[keep]
    return Rollout(states=states, actions=actions, rewards=rewards, lengths=lengths,
                   reached_goal=reached)
