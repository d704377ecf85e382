"""The sparse-reward continuous mountain car of Section 5.2 and Appendix D.

Dynamics are exactly Gymnasium's ``MountainCarContinuous-v0``
(``gymnasium.envs.classic_control.continuous_mountain_car.Continuous_MountainCarEnv``):

    force = clip(a, -1, 1)
    v'    = clip(v + 0.0015 * force - 0.0025 * cos(3 x), -0.07, 0.07)
    x'    = clip(x + v', -1.2, 0.6);   v' = 0 if x' == -1.2 and v' < 0   (inelastic left wall)
    terminated  <=>  x' >= 0.45 and v' >= goal_velocity (= 0, Gymnasium's default)

Only the reward differs (paper, App. D): 1.0 on the step that reaches the goal (the episode
terminates there), 0 otherwise -- instead of Gymnasium's +100 minus 0.1 a² per step.
Episodes are truncated after 999 steps, as in the original registration.

Numerics. The Gymnasium env (and :class:`SparseMountainCarContinuousEnv`, which calls its
``step``) stores the state as float32 after every step. :func:`step_dynamics` and
:func:`rollout` compute in float64 throughout, the precision the GP experiments use; one step of
the two agrees to float32 rounding (|Δ| < 1e-6, checked in ``tests/test_envs.py``).
"""

from __future__ import annotations

import numpy as np

from impls.envs._common import PolicyFn, Rollout, as_batch, check_same_length
from impls.envs._common import rollout as _rollout

ENV_ID = "cvp/SparseMountainCarContinuous-v0"
MAX_EPISODE_STEPS = 999

# Gymnasium's constants (continuous_mountain_car.py, gymnasium 1.x)
MIN_ACTION, MAX_ACTION = -1.0, 1.0
MIN_POSITION, MAX_POSITION = -1.2, 0.6
MAX_SPEED = 0.07
GOAL_POSITION = 0.45
GOAL_VELOCITY = 0.0
POWER = 0.0015
GRAVITY = 0.0025
START_LOW, START_HIGH = -0.6, -0.4  # reset: position ~ U[-0.6, -0.4], velocity 0

STATE_DIM, ACTION_DIM = 2, 1


def step_dynamics(states, actions, *, goal_velocity: float = GOAL_VELOCITY):
    """One vectorised mountain-car step.

    states  -- (N, 2) [position, velocity];  actions -- (N, 1) (a flat (N,) array is accepted),
               clipped to [-1, 1] as Gymnasium does.
    Returns (next_states (N, 2), rewards (N,), terminals (N,) bool), float64; the sparse reward
    is 1.0 exactly where the step terminates at the goal.
    """
    s = as_batch(states, STATE_DIM, "states")
    a = as_batch(actions, ACTION_DIM, "actions", allow_flat=True)
    check_same_length(states=s, actions=a)
    x, v = s[:, 0], s[:, 1]
    force = np.clip(a[:, 0], MIN_ACTION, MAX_ACTION)
    v = v + force * POWER - GRAVITY * np.cos(3.0 * x)
    v = np.clip(v, -MAX_SPEED, MAX_SPEED)
    x = np.clip(x + v, MIN_POSITION, MAX_POSITION)
    v = np.where((x == MIN_POSITION) & (v < 0.0), 0.0, v)
    terminals = (x >= GOAL_POSITION) & (v >= goal_velocity)
    return np.stack([x, v], axis=1), terminals.astype(np.float64), terminals


def uniform_start_states(n: int = 15) -> np.ndarray:
    """The evaluation start states of Fig. 2 / App. D: ``n`` (default 15) states, shape (n, 2).

    The paper says only "15 uniformly spaced starting states". Our choice: positions
    ``np.linspace(-0.6, -0.4, n)`` -- uniformly spaced over Gymnasium's reset range, both end
    points included -- with velocity 0, i.e. the states Gymnasium's ``reset`` can produce.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    return np.stack([np.linspace(START_LOW, START_HIGH, n), np.zeros(n)], axis=1)


def reset_start_states(n: int, seed: int) -> np.ndarray:
    """``n`` start states from Gymnasium's reset distribution (x ~ U[-0.6, -0.4], v = 0).

    ``np.random.default_rng(seed).uniform(-0.6, -0.4, n)`` is the same generator (PCG64 from
    ``SeedSequence(seed)``) and the same draws that ``env.reset(seed=seed)`` followed by n - 1
    plain ``env.reset()`` calls produce, so the positions equal Gymnasium's own episode starts.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(START_LOW, START_HIGH, n), np.zeros(n)], axis=1)


def rollout(policy_fn: PolicyFn, starts=None, max_steps: int = MAX_EPISODE_STEPS) -> Rollout:
    """Roll a deterministic policy out from every start state (default: the 15 uniform starts).

    policy_fn maps (M, 2) float64 states to (M, 1) actions. Each episode ends when it reaches
    the goal (``Rollout.reached_goal``) or after ``max_steps`` steps (999, Gymnasium's limit).
    """
    if starts is None:
        starts = uniform_start_states()
    return _rollout(step_dynamics, policy_fn, starts, state_dim=STATE_DIM,
                    action_dim=ACTION_DIM, max_steps=max_steps)


try:  # the Gymnasium environment; the NumPy functions above work without gymnasium
    from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv
except ImportError:  # pragma: no cover - gymnasium is the `envs` extra
    Continuous_MountainCarEnv = None

if Continuous_MountainCarEnv is not None:

    class SparseMountainCarContinuousEnv(Continuous_MountainCarEnv):
        """Gymnasium's ``Continuous_MountainCarEnv`` with the paper's sparse reward.

        ``step`` is Gymnasium's own (dynamics, clipping, float32 state, termination at
        x >= 0.45 with v >= goal_velocity); only the reward is replaced: 1.0 on the
        terminating step, 0.0 otherwise.
        """

        def step(self, action):
            obs, _, terminated, truncated, info = super().step(action)
            return obs, (1.0 if terminated else 0.0), terminated, truncated, info
