"""The continuous maze of Appendix F.

State s = (x, y) in R², action a in [-1, 1]² (clipped), deterministic dynamics s' = s + a.
Reward 1 on a step whose next state lies in the goal region G = {2 < x < 3, 0 < y < 1}, where
the episode terminates; 0 otherwise. The dataset of App. F covers the support region
G ∪ {0 < x < 3, 1 < y < 2} (the goal square plus the strip above it, area 1 + 3 = 4).

Choices the paper leaves open (documented here and in the report):

* The regions are open sets, as the paper writes them (strict inequalities); the line y = 1
  between the strip and the goal square belongs to neither (measure zero; no dataset state or
  dataset next state lies on a boundary, see ``impls.data.gp_datasets``).
* Reward / termination is "next state in G" for every transition, also one that starts inside
  G (the dataset has transitions from goal states; an episode of the environment itself never
  steps from inside G, because it ends on entering it).
* Default start state (0.3, 1.5): a dataset grid state in the strip, at the far (left) end from
  the goal; the dataset's goal-directed path from it takes 4 steps (3 x right, 1 x down).
* Episodes are truncated after 50 steps (the paper gives no horizon; 50 is ample: any state of
  the support is at most a few steps of size <= sqrt(2) from G).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from impls.envs._common import PolicyFn, Rollout, as_batch, check_same_length
from impls.envs._common import rollout as _rollout

ENV_ID = "cvp/ContinuousMaze-v0"
MAX_EPISODE_STEPS = 50
DEFAULT_START = (0.3, 1.5)
STATE_DIM, ACTION_DIM = 2, 2
MIN_ACTION, MAX_ACTION = -1.0, 1.0

#: open boxes (x_lo, x_hi, y_lo, y_hi)
GOAL_BOX = (2.0, 3.0, 0.0, 1.0)
STRIP_BOX = (0.0, 3.0, 1.0, 2.0)


def _in_box(s: np.ndarray, box) -> np.ndarray:
    x_lo, x_hi, y_lo, y_hi = box
    return (s[:, 0] > x_lo) & (s[:, 0] < x_hi) & (s[:, 1] > y_lo) & (s[:, 1] < y_hi)


def in_goal(states) -> np.ndarray:
    """(N,) bool: whether each state lies in the goal region {2 < x < 3, 0 < y < 1}."""
    return _in_box(as_batch(states, STATE_DIM, "states"), GOAL_BOX)


def in_support(states) -> np.ndarray:
    """(N,) bool: whether each state lies in the dataset's region {2<x<3, 0<y<1} ∪ {0<x<3, 1<y<2}."""
    s = as_batch(states, STATE_DIM, "states")
    return _in_box(s, GOAL_BOX) | _in_box(s, STRIP_BOX)


def step_dynamics(states, actions):
    """One vectorised maze step: s' = s + clip(a, -1, 1).

    states (N, 2), actions (N, 2). Returns (next_states (N, 2), rewards (N,), terminals (N,) bool)
    with reward 1.0 and terminal exactly where s' lies in the goal region.
    """
    s = as_batch(states, STATE_DIM, "states")
    a = as_batch(actions, ACTION_DIM, "actions")
    check_same_length(states=s, actions=a)
    nxt = s + np.clip(a, MIN_ACTION, MAX_ACTION)
    term = _in_box(nxt, GOAL_BOX)
    return nxt, term.astype(np.float64), term


def rollout(policy_fn: PolicyFn, starts=None, max_steps: int = MAX_EPISODE_STEPS) -> Rollout:
    """Roll a deterministic policy out from every start state (default: the single DEFAULT_START).

    policy_fn maps (M, 2) float64 states to (M, 2) actions. See :func:`support_fraction` for the
    fraction of steps spent in the data's support.
    """
    if starts is None:
        starts = np.asarray([DEFAULT_START])
    return _rollout(step_dynamics, policy_fn, starts, state_dim=STATE_DIM,
                    action_dim=ACTION_DIM, max_steps=max_steps)


def support_fraction(result: Rollout) -> np.ndarray:
    """(n,) fraction of each episode's steps that depart from a state in the data's support.

    Step t of an episode goes from s_t to s_{t+1}; it counts as "in support" when s_t does
    (t = 0 .. T-1, T = the episode's length). The goal state an episode ends in is not a
    departure state and does not count.
    """
    out = np.empty(result.n)
    for i in range(result.n):
        T = int(result.lengths[i])
        out[i] = in_support(result.states[i, :T]).mean()
    return out


try:  # the Gymnasium environment; the NumPy functions above work without gymnasium
    import gymnasium as _gym
    from gymnasium import spaces as _spaces
except ImportError:  # pragma: no cover - gymnasium is the `envs` extra
    _gym = None

if _gym is not None:

    class ContinuousMazeEnv(_gym.Env):
        """Gymnasium environment of the App. F maze (float64 observations and actions).

        start_state -- the reset state (default (0.3, 1.5)); ``reset(options={"start_state": s})``
                       overrides it for one episode. A start inside the goal region is refused
                       (the episode would already be over).
        """

        metadata: ClassVar[dict] = {"render_modes": []}

        def __init__(self, start_state=DEFAULT_START, render_mode=None):
            self.start_state = self._check_start(start_state)
            self.render_mode = render_mode
            self.observation_space = _spaces.Box(-np.inf, np.inf, shape=(STATE_DIM,),
                                                 dtype=np.float64)
            self.action_space = _spaces.Box(MIN_ACTION, MAX_ACTION, shape=(ACTION_DIM,),
                                            dtype=np.float64)
            self.state = None

        @staticmethod
        def _check_start(start) -> np.ndarray:
            if np.shape(start) != (STATE_DIM,):
                raise ValueError(f"start_state must have shape (2,), got {np.shape(start)}")
            s = as_batch(np.reshape(start, (1, STATE_DIM)), STATE_DIM, "start_state")
            if in_goal(s)[0]:
                raise ValueError(f"start_state {s[0]} lies in the goal region; the episode would be over")
            return s[0].copy()

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            start = self.start_state
            if options and "start_state" in options:
                start = self._check_start(options["start_state"])
            self.state = start.copy()
            return self.state.copy(), {"in_support": bool(in_support(self.state[None])[0])}

        def step(self, action):
            if self.state is None:
                raise RuntimeError("call reset() before step()")
            nxt, rew, term = step_dynamics(self.state[None], np.reshape(action, (1, ACTION_DIM)))
            self.state = nxt[0]
            return (self.state.copy(), float(rew[0]), bool(term[0]), False,
                    {"in_support": bool(in_support(nxt)[0])})
