"""Environments of the exact-inference (GP) experiments: Section 5.2 / App. D and App. F.

* ``mountain_car`` -- ``cvp/SparseMountainCarContinuous-v0``: Gymnasium's
  MountainCarContinuous-v0 dynamics with the paper's sparse reward (1 at the goal, else 0).
* ``maze``         -- ``cvp/ContinuousMaze-v0``: the continuous maze, s' = s + clip(a, -1, 1).

Each module also offers pure NumPy ``step_dynamics`` / ``rollout`` for fast vectorised
rollouts of many start states. Importing this package registers both ids with Gymnasium
(when gymnasium is installed), so ``gymnasium.make("cvp/ContinuousMaze-v0")`` works after
``import impls.envs``.
"""

from __future__ import annotations

from impls.envs import maze, mountain_car

__all__ = ["maze", "mountain_car", "register_envs"]


def register_envs() -> None:
    """Register the two ids with Gymnasium (idempotent; a no-op without gymnasium)."""
    try:
        import gymnasium  # here, not at the top: gymnasium is the optional `envs` extra (NumPy rollouts need none)
    except ImportError:  # pragma: no cover - gymnasium is the `envs` extra
        return
    specs = (
        (mountain_car.ENV_ID, "impls.envs.mountain_car:SparseMountainCarContinuousEnv",
         mountain_car.MAX_EPISODE_STEPS),
        (maze.ENV_ID, "impls.envs.maze:ContinuousMazeEnv", maze.MAX_EPISODE_STEPS),
    )
    for env_id, entry_point, max_steps in specs:
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps)


register_envs()
