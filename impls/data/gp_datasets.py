"""Datasets of the exact-inference (GP) experiments: mountain car (Section 5.2 / App. D) and the
continuous maze (App. F).

Every dataset is a :class:`TransitionDataset` of float64 arrays
``states (N, d_s), actions (N, d_a), rewards (N,), next_states (N, d_s), terminals (N,)``
(terminals as 0.0 / 1.0; terminal[i] = 1 means s'_i ends the episode, γ_i = 0 in Eq. 1) plus a
``metadata`` dict that says how it was made.

Mountain car expert (a stand-in, see :func:`mountain_car_expert_dataset`)
--------------------------------------------------------------------------
The paper's 4 expert trajectories come from the public SB3 SAC agent
``sb3/sac-MountainCarContinuous-v0`` on the Hugging Face hub, which cannot be downloaded on the
project's machines. We use a physics-based expert instead: energy pumping, i.e. always push in
the direction of motion. Mechanical energy E = ½ v² + g/3 sin(3x) (the potential of Gymnasium's
gravity term 0.0025 cos(3x)) changes per step by about POWER · a · v, so a = sign(v) at full power
adds energy as fast as the action bound allows; the car swings up and over the right hill in a
few oscillations. It is a textbook near-optimal policy for this task and, like a SAC agent
trained on the original reward, it uses (near-)saturated actions. We have not checked how
closely it matches the SB3 agent's actions.

Profiles (``expert=``; a later sensitivity study varies the expert's action profile):

* ``"bang_bang"`` (default): a = +1 if v >= 0 else -1 (from rest it pushes right first).
  Reaches the goal from every one of the 15 uniform start states in 105-111 steps.
* ``"bang_bang_left"``: a = +1 if v > 0 else -1 (from rest it pushes left first, gaining height
  on the left hill before the first swing right). 75-85 steps from the 15 uniform starts.
* ``"proportional"``: a = clip(v / 0.01, -1, 1), a smooth, unsaturated-near-rest profile.
  81-129 steps from the 15 uniform starts.

Maze (App. F), see :func:`maze_dataset`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from impls.data.offline import validate_arrays
from impls.envs import maze as _maze
from impls.envs import mountain_car as _mc

# --------------------------------------------------------------------------------------------
# container


@dataclass(frozen=True)
class TransitionDataset:
    """A set of deterministic transitions (s_i, a_i, r_i, s'_i, terminal_i), float64."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray
    terminals: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = validate_transitions(self.states, self.actions, self.rewards, self.next_states,
                                      self.terminals)
        for name, arr in zip(("states", "actions", "rewards", "next_states", "terminals"), arrays):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.rewards)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(states, actions, rewards, next_states, terminals), the order of the training APIs."""
        return self.states, self.actions, self.rewards, self.next_states, self.terminals

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"states": self.states, "actions": self.actions, "rewards": self.rewards,
                "next_states": self.next_states, "terminals": self.terminals}


#: the GP datasets' names of the offline datasets' fields (impls.data.offline.FIELDS)
GP_NAMES = {"observations": "states", "actions": "actions", "rewards": "rewards",
            "next_observations": "next_states", "terminals": "terminals"}


def validate_transitions(states, actions, rewards, next_states, terminals):
    """Check a transition set and return it as float64 arrays (states, actions, rewards,
    next_states, terminals); ValueError with a clear message. The checks are the offline
    datasets' (:func:`impls.data.offline.validate_arrays`), in float64 and under these names:
    states (N, d_s), actions (N, d_a), rewards (N,), next_states (N, d_s), terminals (N,) with
    entries 0/1 (booleans accepted); all finite; N >= 1.
    """
    given = dict(zip(GP_NAMES, (states, actions, rewards, next_states, terminals)))
    out = validate_arrays(given, fields=tuple(GP_NAMES), dtype=np.float64, labels=GP_NAMES)
    return tuple(out[k] for k in GP_NAMES)


# --------------------------------------------------------------------------------------------
# mountain car


def _bang_bang(states: np.ndarray) -> np.ndarray:
    return np.where(states[:, 1:2] >= 0.0, 1.0, -1.0)


def _bang_bang_left(states: np.ndarray) -> np.ndarray:
    return np.where(states[:, 1:2] > 0.0, 1.0, -1.0)


def _proportional(states: np.ndarray) -> np.ndarray:
    return np.clip(states[:, 1:2] / 0.01, -1.0, 1.0)


#: expert profile name -> (policy (M, 2) -> (M, 1), description)
MOUNTAIN_CAR_EXPERTS: dict[str, tuple[Callable[[np.ndarray], np.ndarray], str]] = {
    "bang_bang": (_bang_bang, "a = +1 if v >= 0 else -1 (energy pumping, right push from rest)"),
    "bang_bang_left": (_bang_bang_left, "a = +1 if v > 0 else -1 (energy pumping, left push from rest)"),
    "proportional": (_proportional, "a = clip(v / 0.01, -1, 1)"),
}


def mountain_car_expert(expert: str = "bang_bang") -> Callable[[np.ndarray], np.ndarray]:
    """The expert policy (M, 2) states -> (M, 1) actions of the named profile."""
    if expert not in MOUNTAIN_CAR_EXPERTS:
        raise ValueError(f"unknown expert {expert!r}; choose one of {sorted(MOUNTAIN_CAR_EXPERTS)}")
    return MOUNTAIN_CAR_EXPERTS[expert][0]


def mountain_car_expert_dataset(n_trajectories: int = 4, seed: int = 0, expert: str = "bang_bang",
                                *, max_steps: int = _mc.MAX_EPISODE_STEPS) -> TransitionDataset:
    """The Section 5.2 dataset: ``n_trajectories`` (4) full expert episodes in the sparse mountain car.

    Start states are drawn from Gymnasium's reset distribution (x ~ U[-0.6, -0.4], v = 0) with
    ``seed``: exactly the starts ``env.reset(seed=seed)``, ``env.reset()``, ... give (see
    :func:`impls.envs.mountain_car.reset_start_states`). Each episode runs with the float64
    :func:`impls.envs.mountain_car.step_dynamics` until the goal (last transition: reward 1,
    terminal 1) or ``max_steps`` steps. The expert is a physics-based stand-in for the paper's
    SB3 SAC agent (module docstring); ``expert`` picks its action profile.

    metadata: env, expert, expert_description, seed, start_states (n, 2), trajectory_lengths,
    trajectory_offsets (index of each episode's first transition), reached_goal, source.
    """
    if isinstance(n_trajectories, bool) or not isinstance(n_trajectories, (int, np.integer)) \
            or n_trajectories < 1:
        raise ValueError(f"n_trajectories must be a positive integer, got {n_trajectories!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    policy = mountain_car_expert(expert)
    starts = _mc.reset_start_states(int(n_trajectories), int(seed))
    ro = _mc.rollout(policy, starts, max_steps=max_steps)
    parts = {k: [] for k in ("states", "actions", "rewards", "next_states", "terminals")}
    for i in range(ro.n):
        tr = ro.trajectory(i)
        T = int(ro.lengths[i])
        terminals = np.zeros(T)
        terminals[-1] = float(ro.reached_goal[i])
        parts["states"].append(tr["states"][:-1])
        parts["next_states"].append(tr["states"][1:])
        parts["actions"].append(tr["actions"])
        parts["rewards"].append(tr["rewards"])
        parts["terminals"].append(terminals)
    lengths = ro.lengths.copy()
    metadata = {
        "env": _mc.ENV_ID,
        "expert": expert,
        "expert_description": MOUNTAIN_CAR_EXPERTS[expert][1],
        "seed": int(seed),
        "start_states": starts,
        "trajectory_lengths": lengths,
        "trajectory_offsets": np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
        "reached_goal": ro.reached_goal.copy(),
        "max_steps": int(max_steps),
        "source": ("physics-based stand-in for the SB3 SAC agent sb3/sac-MountainCarContinuous-v0 "
                   "(not downloadable here); float64 step_dynamics"),
    }
    return TransitionDataset(**{k: np.concatenate(v) for k, v in parts.items()}, metadata=metadata)


# --------------------------------------------------------------------------------------------
# maze

MAZE_STEP = 0.6
MAZE_SPACING = 0.2
#: the four cardinal actions, in the order App. F lists them
MAZE_CARDINAL_ACTIONS = np.array([[MAZE_STEP, 0.0], [0.0, MAZE_STEP], [-MAZE_STEP, 0.0],
                                  [0.0, -MAZE_STEP]])
MAZE_KINDS = ("goal_directed", "all_directions")
MAZE_GOAL_ACTIONS = ("down", "stay", "drop")

#: The App. F maze datasets by name (ids ``maze/<name>`` in :mod:`impls.data.builtin`): every choice
#: that makes one, in this one place. The GP rows, the deep rows, ``cvp-train --dataset maze/<name>``
#: and the figures all read them through :func:`maze_dataset`; nothing else has a default.
MAZE_DATASETS: dict[str, dict] = {
    # paper (Fig. 7): 100 transitions, at each state the one action of size 0.6 that "makes progress
    # towards the goal while remaining in the in-support region"; ours: at the 25 states inside the goal
    # square (where "progress" is undefined) an action that stays in the goal (see maze_dataset)
    "goal_directed": {"kind": "goal_directed", "goal_action": "stay"},
    # paper (Fig. 9): 400 transitions, the four actions at every state
    "all_directions": {"kind": "all_directions", "goal_action": None},
    # ours, for comparison only (no experiment reads it by default): the goal square continues the
    # column's "down", so 15 transitions leave the support below the maze
    "goal_directed_goal_down": {"kind": "goal_directed", "goal_action": "down"},
}


def maze_grid_states() -> np.ndarray:
    """The 100 "uniformly spaced states" of App. F, shape (100, 2).

    Our choice of grid: the centres of a 0.2 x 0.2 tiling of the support region. The goal square
    (2, 3) x (0, 1) gives 5 x 5 = 25 states x ∈ {2.1, ..., 2.9}, y ∈ {0.1, ..., 0.9}; the strip
    (0, 3) x (1, 2) gives 15 x 5 = 75 states x ∈ {0.1, ..., 2.9}, y ∈ {1.1, ..., 1.9}; area 4,
    density 25 per unit area, 100 states in all. The grid contains the state (2.5, 1.1) that
    App. F / Fig. 8 names as a dataset state. All coordinates are odd multiples of 0.1 and the
    actions move by ±0.6, so no state or next state lies on a region boundary (an integer).
    Order: goal square first (row-major in y then x), then the strip.
    """
    def centres(lo, hi):
        n = round((hi - lo) / MAZE_SPACING)
        return np.round(lo + MAZE_SPACING * (np.arange(n) + 0.5), 12)

    blocks = []
    for x_lo, x_hi, y_lo, y_hi in (_maze.GOAL_BOX, _maze.STRIP_BOX):
        xx, yy = np.meshgrid(centres(x_lo, x_hi), centres(y_lo, y_hi))
        blocks.append(np.stack([xx.ravel(), yy.ravel()], axis=1))
    return np.concatenate(blocks)


def _goal_directed_actions(states: np.ndarray, goal_action: str) -> np.ndarray:
    """App. F's one action per state: right (+0.6, 0) while x < 2, then down (0, -0.6)."""
    down, right, left, up = (MAZE_CARDINAL_ACTIONS[3], MAZE_CARDINAL_ACTIONS[0],
                             MAZE_CARDINAL_ACTIONS[2], MAZE_CARDINAL_ACTIONS[1])
    acts = np.where((states[:, 0] < 2.0)[:, None], right, down)
    if goal_action == "stay":
        goal = _maze.in_goal(states)
        for i in np.flatnonzero(goal):
            order = (down, right, left, up)
            stays = [a for a in order if _maze.in_goal((states[i] + a)[None])[0]]
            # first cardinal action that stays inside G; where none does (the centre), the first
            # that stays in the support
            acts[i] = stays[0] if stays else next(a for a in order if _maze.in_support((states[i] + a)[None])[0])
    return acts


def maze_dataset(name: str) -> TransitionDataset:
    """The App. F dataset called ``name`` (a key of :data:`MAZE_DATASETS`) on the 100 grid states
    of :func:`maze_grid_states`.

    kind "goal_directed" (Fig. 7; 100 transitions): at each state the one action of size 0.6
        along x or y that makes progress towards the goal while staying in the support: in the
        strip, right (+0.6, 0) while x < 2, down (0, -0.6) once x > 2 (which lands in the goal
        square or, from y >= 1.7, lower in the strip).
    kind "all_directions" (Fig. 9; 400 transitions): the four actions (0.6, 0), (0, 0.6),
        (-0.6, 0), (0, -0.6) at every state (state-major order); some lead out of the support.

    goal_action -- what a goal-directed dataset does at the 25 states inside the goal square,
        where "progress towards the goal" is undefined (the paper does not say):
        "stay" (dataset goal_directed): the first of down, right, left, up that keeps s' inside G
            (reward 1, terminal); the centre (2.5, 0.5) has none (G is 1 wide, the step 0.6) and
            takes the first that keeps s' in the support: up, to (2.5, 1.1) (reward 0). Every
            transition then ends in the support or in the goal.
        "down": the same rule as the rest of the column x > 2, i.e. (0, -0.6). From
            y ∈ {0.7, 0.9} it stays in G (reward 1, terminal); from y ∈ {0.1, 0.3, 0.5} it
            leaves the support below the maze (reward 0, not terminal).
        "drop": leave these 25 transitions out (75 transitions).
    Rewards and terminals come from :func:`impls.envs.maze.step_dynamics` (1 exactly when s'
    lies in G). metadata: name, kind, goal_action, n_grid_states, starts_in_goal (N,) bool,
    next_in_support (N,) bool.
    """
    if name not in MAZE_DATASETS:
        raise ValueError(f"unknown maze dataset {name!r}; choose one of {sorted(MAZE_DATASETS)}")
    definition = MAZE_DATASETS[name]
    return build_maze_dataset(definition["kind"], definition["goal_action"], name=name)


def build_maze_dataset(kind: str, goal_action: str | None, *, name: str | None = None) -> TransitionDataset:
    """A maze dataset from its two choices (no defaults: the named datasets are :func:`maze_dataset`'s)."""
    if kind not in MAZE_KINDS:
        raise ValueError(f"unknown maze dataset kind {kind!r}; choose one of {MAZE_KINDS}")
    if kind == "all_directions" and goal_action is not None:
        raise ValueError("goal_action applies to kind='goal_directed' only")
    if kind == "goal_directed" and goal_action not in MAZE_GOAL_ACTIONS:
        raise ValueError(f"unknown goal_action {goal_action!r}; choose one of {MAZE_GOAL_ACTIONS}")
    grid = maze_grid_states()
    if kind == "goal_directed":
        states = grid
        if goal_action == "drop":
            states = grid[~_maze.in_goal(grid)]
        actions = _goal_directed_actions(states, goal_action)
    else:
        states = np.repeat(grid, len(MAZE_CARDINAL_ACTIONS), axis=0)
        actions = np.tile(MAZE_CARDINAL_ACTIONS, (len(grid), 1))
    next_states, rewards, terminals = _maze.step_dynamics(states, actions)
    metadata = {
        "env": _maze.ENV_ID,
        "name": name,
        "kind": kind,
        "goal_action": goal_action,
        "grid_spacing": MAZE_SPACING,
        "step_size": MAZE_STEP,
        "n_grid_states": len(grid),
        "starts_in_goal": _maze.in_goal(states),
        "next_in_support": _maze.in_support(next_states),
    }
    return TransitionDataset(states=states, actions=actions, rewards=rewards,
                             next_states=next_states, terminals=terminals.astype(np.float64),
                             metadata=metadata)
