"""Unit tests of the GP-experiment environments (impls/envs): mountain car (App. D), maze (App. F)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import impls.envs  # registers the ids
from impls.envs import maze
from impls.envs import mountain_car as mc

# Gymnasium stores the mountain-car state as float32; our step_dynamics is float64.
FLOAT32_STATE_TOL = 1e-6


# ------------------------------------------------------------------ mountain car


def test_ids_registered():
    assert mc.ENV_ID in gym.registry and maze.ENV_ID in gym.registry
    assert gym.spec(mc.ENV_ID).max_episode_steps == 999
    assert gym.spec(maze.ENV_ID).max_episode_steps == maze.MAX_EPISODE_STEPS
    impls.envs.register_envs()  # idempotent


def test_mountain_car_matches_gymnasium_step_for_random_actions():
    """Our env and step_dynamics against Gymnasium's MountainCarContinuous-v0, step by step."""
    ref = gym.make("MountainCarContinuous-v0").unwrapped
    ours = gym.make(mc.ENV_ID).unwrapped
    rng = np.random.default_rng(0)
    n_checked = 0
    for episode in range(5):
        o_ref, _ = ref.reset(seed=episode)
        o_ours, _ = ours.reset(seed=episode)
        np.testing.assert_array_equal(o_ref, o_ours)
        for _ in range(300):
            a = rng.uniform(-1.5, 1.5, size=1).astype(np.float32)  # includes clipped actions
            before = ref.state.astype(np.float64)
            o_ref, _r_ref, term_ref, _, _ = ref.step(a)
            o_ours, r_ours, term_ours, _, _ = ours.step(a)
            np.testing.assert_array_equal(o_ref, o_ours)  # same dynamics, bit for bit
            assert term_ref == term_ours
            assert r_ours == (1.0 if term_ref else 0.0)
            nxt, rew, term = mc.step_dynamics(before[None], a[None].astype(np.float64))
            np.testing.assert_allclose(nxt[0], o_ref, rtol=0, atol=FLOAT32_STATE_TOL)
            assert bool(term[0]) == term_ref and rew[0] == float(term_ref)
            n_checked += 1
            if term_ref:
                break
    assert n_checked > 500


def test_mountain_car_step_dynamics_edge_cases():
    s = np.array([[-1.19, -0.07], [0.44, 0.07], [-0.5, 0.0695], [-0.5, 0.0]])
    a = np.array([[-1.0], [1.0], [5.0], [np.float64(-3.0)]])
    nxt, rew, term = mc.step_dynamics(s, a)
    assert nxt[0, 0] == mc.MIN_POSITION and nxt[0, 1] == 0.0          # inelastic left wall
    assert term[1] and rew[1] == 1.0 and nxt[1, 0] >= mc.GOAL_POSITION  # goal reached
    assert nxt[2, 1] == mc.MAX_SPEED                                   # speed clipped
    np.testing.assert_allclose(nxt[3, 1], -0.0015 - 0.0025 * np.cos(-1.5))  # action clipped to -1
    assert not term[[0, 2, 3]].any() and rew[[0, 2, 3]].sum() == 0.0
    flat, _, _ = mc.step_dynamics(s, a[:, 0])
    np.testing.assert_array_equal(flat, nxt)


def test_sparse_reward_and_termination_in_gym_env():
    env = gym.make(mc.ENV_ID)
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.44, 0.06])
    _, r, terminated, truncated, _ = env.step(np.array([1.0], dtype=np.float32))
    assert terminated and not truncated and r == 1.0
    env.reset(seed=0)
    _, r, terminated, _, _ = env.step(np.array([1.0], dtype=np.float32))
    assert not terminated and r == 0.0


def test_uniform_and_reset_start_states():
    starts = mc.uniform_start_states()
    assert starts.shape == (15, 2)
    np.testing.assert_allclose(starts[:, 0], np.linspace(-0.6, -0.4, 15))
    assert np.all(starts[:, 1] == 0.0)
    # reset_start_states reproduces Gymnasium's own reset draws
    env = gym.make("MountainCarContinuous-v0")
    gym_starts = [env.reset(seed=7)[0]] + [env.reset()[0] for _ in range(3)]
    np.testing.assert_allclose(mc.reset_start_states(4, 7), np.array(gym_starts), atol=1e-7)


def test_mountain_car_rollout_matches_gym_env_episode_lengths():
    """Energy pumping from 3 starts: our vectorised rollout and the Gymnasium env agree."""
    def policy(s):
        return np.where(s[:, 1:2] >= 0, 1.0, -1.0)

    starts = mc.reset_start_states(3, 1)
    ro = mc.rollout(policy, starts)
    env = gym.make(mc.ENV_ID)
    env.reset(seed=1)
    for i in range(3):
        if i:
            env.reset()
        t, done = 0, False
        obs = env.unwrapped.state.copy()
        while not done:
            obs, _r, term, trunc, _ = env.step(policy(np.asarray(obs, dtype=np.float64)[None])[0].astype(np.float32))
            t += 1
            done = term or trunc
        assert term and t == ro.lengths[i] and ro.reached_goal[i]
        assert ro.returns[i] == 1.0
    tr = ro.trajectory(0)
    assert tr["states"].shape == (ro.lengths[0] + 1, 2) and tr["actions"].shape == (ro.lengths[0], 1)
    assert np.isnan(ro.states[0, ro.lengths[0] + 1:]).all()


def test_rollout_truncates_and_reports_failure():
    ro = mc.rollout(lambda s: np.zeros((len(s), 1)), max_steps=50)
    assert not ro.reached_goal.any() and np.all(ro.lengths == 50)
    assert np.all(ro.steps_to_goal == -1) and ro.returns.sum() == 0.0


@pytest.mark.parametrize("bad_states, bad_actions, match", [
    (np.zeros((3, 3)), np.zeros((3, 1)), "states must have shape"),
    (np.zeros((3, 2)), np.zeros((3, 2)), "actions must have shape"),
    (np.zeros((3, 2)), np.zeros((2, 1)), "batch sizes differ"),
    (np.array([[np.nan, 0.0]]), np.zeros((1, 1)), "NaN"),
    (np.zeros((1, 2)), np.array([[np.inf]]), "NaN"),
])
def test_mountain_car_bad_inputs(bad_states, bad_actions, match):
    with pytest.raises(ValueError, match=match):
        mc.step_dynamics(bad_states, bad_actions)


def test_rollout_bad_policy_outputs():
    with pytest.raises(ValueError, match="policy_fn returned shape"):
        mc.rollout(lambda s: np.zeros((len(s), 2)))
    with pytest.raises(ValueError, match="NaN"):
        mc.rollout(lambda s: np.full((len(s), 1), np.nan))
    with pytest.raises(ValueError, match="max_steps"):
        mc.rollout(lambda s: np.zeros((len(s), 1)), max_steps=0)
    with pytest.raises(ValueError, match="positive integer"):
        mc.uniform_start_states(0)


# ------------------------------------------------------------------ maze


def test_maze_dynamics_and_goal():
    s = np.array([[2.5, 1.1], [0.3, 1.5], [1.9, 1.3], [2.9, 0.5], [0.0, 0.0]])
    a = np.array([[0.0, -0.6], [0.6, 0.0], [0.0, -0.6], [0.6, 0.0], [3.0, -0.5]])
    nxt, rew, term = maze.step_dynamics(s, a)
    np.testing.assert_allclose(nxt, [[2.5, 0.5], [0.9, 1.5], [1.9, 0.7], [3.5, 0.5], [1.0, -0.5]])
    np.testing.assert_array_equal(rew, [1.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(term, [True, False, False, False, False])


def test_maze_regions():
    pts = np.array([[2.5, 0.5], [1.0, 1.5], [1.0, 0.5], [2.5, 1.0], [3.0, 0.5], [2.5, 2.5], [-0.1, 1.5]])
    np.testing.assert_array_equal(maze.in_goal(pts), [True, False, False, False, False, False, False])
    np.testing.assert_array_equal(maze.in_support(pts), [True, True, False, False, False, False, False])


def test_maze_gym_env_and_rollout():
    env = gym.make(maze.ENV_ID)
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, maze.DEFAULT_START)
    assert info["in_support"]
    for a in ([0.6, 0.0], [0.6, 0.0], [0.6, 0.0]):
        obs, r, term, _, _ = env.step(np.array(a))
        assert r == 0.0 and not term
    obs, r, term, _, _ = env.step(np.array([0.0, -0.6]))
    assert r == 1.0 and term
    np.testing.assert_allclose(obs, [2.1, 0.9])
    obs, _ = env.reset(options={"start_state": [1.0, 1.0]})
    np.testing.assert_array_equal(obs, [1.0, 1.0])
    with pytest.raises(ValueError, match="goal region"):
        env.reset(options={"start_state": [2.5, 0.5]})

    def goal_directed(s):
        return np.where((s[:, 0] < 2.0)[:, None], [[0.6, 0.0]], [[0.0, -0.6]])

    def wander(s):
        return np.tile([[0.0, -1.0]], (len(s), 1))

    ro = maze.rollout(goal_directed, np.array([maze.DEFAULT_START, [2.5, 1.9]]))
    np.testing.assert_array_equal(ro.lengths, [4, 2])
    assert ro.reached_goal.all()
    np.testing.assert_array_equal(maze.support_fraction(ro), [1.0, 1.0])
    ro = maze.rollout(wander, max_steps=10)
    assert not ro.reached_goal[0] and ro.lengths[0] == 10
    np.testing.assert_allclose(maze.support_fraction(ro), [0.1])  # only s_0 = (0.3, 1.5) in support


def test_maze_bad_inputs():
    with pytest.raises(ValueError, match="actions must have shape"):
        maze.step_dynamics(np.zeros((2, 2)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="NaN"):
        maze.in_support(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="shape"):
        gym.make(maze.ENV_ID, start_state=(1.0, 1.0, 1.0))
