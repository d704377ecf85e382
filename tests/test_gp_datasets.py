"""Unit tests of the GP-experiment datasets (impls/data/gp_datasets.py)."""

from __future__ import annotations

import numpy as np
import pytest

from impls.data import gp_datasets as gd
from impls.envs import maze
from impls.envs import mountain_car as mc


@pytest.mark.parametrize("expert", sorted(gd.MOUNTAIN_CAR_EXPERTS))
def test_expert_reaches_goal_from_all_15_uniform_starts(expert):
    ro = mc.rollout(gd.mountain_car_expert(expert), mc.uniform_start_states(15))
    assert ro.reached_goal.all(), ro.steps_to_goal
    assert ro.lengths.max() < 200


def test_mountain_car_dataset_structure():
    d = gd.mountain_car_expert_dataset(n_trajectories=4, seed=0)
    lengths = d.metadata["trajectory_lengths"]
    assert len(lengths) == 4 and lengths.sum() == len(d) and d.metadata["reached_goal"].all()
    assert d.states.shape == (len(d), 2) and d.actions.shape == (len(d), 1)
    assert d.next_states.shape == (len(d), 2) and d.rewards.shape == d.terminals.shape == (len(d),)
    assert all(x.dtype == np.float64 for x in d.arrays())
    # one reward-1 terminal transition at the end of each trajectory, nothing else
    ends = d.metadata["trajectory_offsets"] + lengths - 1
    np.testing.assert_array_equal(np.flatnonzero(d.terminals), ends)
    np.testing.assert_array_equal(d.rewards, d.terminals)
    # consistent with the dynamics, and contiguous within each trajectory
    nxt, rew, _term = mc.step_dynamics(d.states, d.actions)
    np.testing.assert_array_equal(nxt, d.next_states)
    np.testing.assert_array_equal(rew, d.rewards)
    starts = d.metadata["trajectory_offsets"]
    np.testing.assert_array_equal(d.states[starts], mc.reset_start_states(4, 0))
    inner = np.setdiff1d(np.arange(len(d)), ends)
    np.testing.assert_array_equal(d.states[inner + 1], d.next_states[inner])
    assert np.all(np.abs(d.actions) == 1.0)  # bang-bang
    assert d.metadata["expert"] == "bang_bang" and d.metadata["seed"] == 0
    with pytest.raises(ValueError):
        d.states[0, 0] = 1.0  # read-only


def test_mountain_car_dataset_seed_and_profile():
    a = gd.mountain_car_expert_dataset(seed=0)
    b = gd.mountain_car_expert_dataset(seed=0)
    c = gd.mountain_car_expert_dataset(seed=1)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.metadata["start_states"], c.metadata["start_states"])
    p = gd.mountain_car_expert_dataset(expert="proportional", n_trajectories=2)
    assert len(p.metadata["trajectory_lengths"]) == 2 and np.abs(p.actions).min() < 1.0
    np.testing.assert_allclose(p.actions[:, 0], np.clip(p.states[:, 1] / 0.01, -1, 1))


@pytest.mark.parametrize("kwargs, match", [
    ({"expert": "sac"}, "unknown expert"),
    ({"n_trajectories": 0}, "n_trajectories"),
    ({"n_trajectories": 2.5}, "n_trajectories"),
    ({"seed": -1}, "seed"),
])
def test_mountain_car_dataset_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gd.mountain_car_expert_dataset(**kwargs)


def test_maze_grid():
    g = gd.maze_grid_states()
    assert g.shape == (100, 2) and len(np.unique(g, axis=0)) == 100
    assert maze.in_support(g).all() and maze.in_goal(g).sum() == 25
    assert any(np.allclose(s, [2.5, 1.1]) for s in g)  # the App. F / Fig. 8 state
    # no state within 0.1 - eps of a region boundary (integers)
    assert np.all(np.abs(g - np.round(g)) > 0.099)


def test_maze_goal_directed_dataset():
    d = gd.maze_dataset("goal_directed")
    assert len(d) == 100
    np.testing.assert_allclose(np.linalg.norm(d.actions, axis=1), 0.6)
    assert np.all((d.actions == 0.0).sum(axis=1) == 1)  # along x or y
    strip = ~d.metadata["starts_in_goal"]
    assert strip.sum() == 75
    # every strip transition stays in the support and makes progress (right, or down once x > 2)
    assert maze.in_support(d.next_states[strip]).all()
    right = d.states[strip, 0] < 2.0
    np.testing.assert_array_equal(d.actions[strip][right], np.tile([0.6, 0.0], (right.sum(), 1)))
    np.testing.assert_array_equal(d.actions[strip][~right], np.tile([0.0, -0.6], ((~right).sum(), 1)))
    nxt, rew, term = maze.step_dynamics(d.states, d.actions)
    np.testing.assert_allclose(d.next_states, nxt)
    np.testing.assert_array_equal(d.rewards, rew)
    np.testing.assert_array_equal(d.terminals, term.astype(float))
    i = np.flatnonzero(np.all(np.isclose(d.states, [2.5, 1.1]), axis=1))[0]
    assert np.allclose(d.actions[i], [0.0, -0.6]) and d.rewards[i] == 1.0 and d.terminals[i] == 1.0
    assert d.rewards[strip].sum() == 15  # x > 2 and y in {1.1, 1.3, 1.5}


def test_maze_goal_directed_transitions_end_in_support_or_goal():
    """App. F: every goal-directed action "makes progress towards the goal while remaining in the
    in-support region" -- checked against the environment's own support and goal functions."""
    d = gd.maze_dataset("goal_directed")
    nxt, rew, term = maze.step_dynamics(d.states, d.actions)        # the environment, not the dataset code
    assert (maze.in_support(nxt) | maze.in_goal(nxt)).all()
    assert maze.in_support(d.states).all()
    # inside the goal square: stay in the goal (reward 1, terminal) wherever a step of 0.6 can
    g = maze.in_goal(d.states)
    assert g.sum() == 25 and maze.in_goal(nxt[g]).sum() == 24 and rew[g].sum() == 24 and term[g].sum() == 24
    centre = np.flatnonzero(np.all(np.isclose(d.states, [2.5, 0.5]), axis=1))[0]
    np.testing.assert_allclose(d.actions[centre], [0.0, 0.6])      # the one goal state no step stays in G from
    assert maze.in_support(nxt[centre:centre + 1])[0]


def test_maze_named_datasets():
    assert set(gd.MAZE_DATASETS) >= {"goal_directed", "all_directions"}
    assert gd.MAZE_DATASETS["goal_directed"]["goal_action"] == "stay"
    down = gd.maze_dataset("goal_directed_goal_down")
    leave = ~maze.in_support(down.next_states) & ~maze.in_goal(down.next_states)
    assert leave.sum() == 15                                            # the data the deep rows had before
    drop = gd.build_maze_dataset("goal_directed", "drop")
    assert len(drop) == 75 and not drop.metadata["starts_in_goal"].any()
    with pytest.raises(ValueError, match="unknown maze dataset"):
        gd.maze_dataset("random")


def test_gp_and_deep_rows_read_identical_arrays():
    """The GP rows read gp_datasets.maze_dataset(name); the deep rows and cvp-train read
    load_dataset('maze/<name>'): the same arrays for every named dataset."""
    from impls.data.builtin import MAZE_IDS
    from impls.data.loaders import load_dataset

    assert set(MAZE_IDS) == {f"maze/{n}" for n in gd.MAZE_DATASETS}
    for name in gd.MAZE_DATASETS:
        gp_data, deep = gd.maze_dataset(name), load_dataset(f"maze/{name}")
        for a, b in zip(gp_data.arrays(), (deep.observations, deep.actions, deep.rewards, deep.next_observations,
                                            deep.terminals)):
            # OfflineDataset keeps float32 (what the deep agents compute in): the same arrays, rounded once
            np.testing.assert_array_equal(np.asarray(a, dtype=np.float32), np.asarray(b))


def test_maze_all_directions_dataset():
    d = gd.maze_dataset("all_directions")
    assert len(d) == 400
    np.testing.assert_array_equal(d.actions[:4], gd.MAZE_CARDINAL_ACTIONS)
    np.testing.assert_array_equal(d.states[:4], np.repeat(d.states[:1], 4, axis=0))
    assert len(np.unique(d.states, axis=0)) == 100
    assert (~d.metadata["next_in_support"]).any()  # some actions leave the support
    _, rew, _ = maze.step_dynamics(d.states, d.actions)
    np.testing.assert_array_equal(d.rewards, rew)


@pytest.mark.parametrize("args, match", [
    (("random", None), "unknown maze dataset kind"),
    (("goal_directed", "left"), "unknown goal_action"),
    (("goal_directed", None), "unknown goal_action"),
    (("all_directions", "stay"), "applies to kind=.goal_directed. only"),
])
def test_maze_dataset_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        gd.build_maze_dataset(*args)


def test_transition_validation():
    s, a, r = np.zeros((3, 2)), np.zeros((3, 1)), np.zeros(3)
    gd.TransitionDataset(s, a, r, s, np.array([0, 1, 0], dtype=bool))
    cases = [
        ((s[:, 0], a, r, s, r), "field 'states' must be 2-D"),
        ((s, a, np.zeros((3, 2)), s, r), "field 'rewards' must be 1-D"),
        ((s, a[:2], r, s, r), r"different numbers of transitions: .*'actions': 2"),
        ((s, a, r, np.zeros((3, 3)), r), "field 'next_states' has dimension 3, 'states' has 2"),
        ((s, a, np.array([0.0, np.nan, 0.0]), s, r), "field 'rewards' has a NaN or inf value at index 1"),
        ((s, a, r, s, np.array([0.0, 0.5, 1.0])), "field 'terminals' must be 0/1, got 0.5 at index 1"),
        ((s[:0], a[:0], r[:0], s[:0], r[:0]), "empty"),
        ((s, [["x"]] * 3, r, s, r), "field 'actions' is not a numeric array"),
    ]
    for args, match in cases:
        with pytest.raises(ValueError, match=match):
            gd.validate_transitions(*args)
