"""The D4RL locomotion tasks (Table 1) and the Gymnasium MuJoCo v5 environments they map to.

D4RL v2 was recorded on Gym's ``Hopper-v3`` / ``HalfCheetah-v3`` / ``Walker2d-v3``; Gymnasium's
v5 environments have the same observation and action spaces (11/3, 17/6, 17/6) and are what
this project evaluates in and forges data from.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: task name (as in D4RL's dataset ids) -> the Gymnasium environment we evaluate in and forge from
TASK_ENVS = {
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
}

#: D4RL's dataset kinds for each locomotion task (Table 1)
D4RL_KINDS = ("random", "medium", "medium-replay", "medium-expert", "expert")


def check_task(task: str) -> str:
    if task not in TASK_ENVS:
        raise ValueError(f"unknown task {task!r}; expected one of {sorted(TASK_ENVS)}")
    return task


def task_of_env(env_id: str | None) -> str | None:
    """``"Hopper-v5"`` -> ``"hopper"`` (any version of the three locomotion envs), else None."""
    if env_id is None:
        return None
    base = env_id.split("/")[-1].split("-v")[0].lower()
    return base if base in TASK_ENVS else None


@dataclass(frozen=True)
class EnvSpaces:
    """What validation needs to know about an environment's spaces."""

    env_id: str
    obs_dim: int
    action_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    max_episode_steps: int | None


@functools.cache
def env_spaces(env_id: str) -> EnvSpaces:
    """Observation / action dimensions and action bounds of a Gymnasium environment."""
    import gymnasium as gym  # here, not at the top: gymnasium is the optional `envs` extra

    try:
        env = gym.make(env_id)
    except Exception as exc:  # noqa: BLE001 - gymnasium raises several error types for unknown / unbuildable ids
        raise ValueError(f"cannot make the evaluation environment {env_id!r}: {exc}") from None
    try:
        obs, act = env.observation_space, env.action_space
        if len(obs.shape) != 1 or len(act.shape) != 1:
            raise ValueError(f"environment {env_id!r} must have flat Box observation and action spaces")
        return EnvSpaces(env_id, int(obs.shape[0]), int(act.shape[0]), np.asarray(act.low, np.float32),
                         np.asarray(act.high, np.float32), env.spec.max_episode_steps if env.spec else None)
    finally:
        env.close()
