"""Unit tests of the naive offline TD3 baseline (impls/baselines/td3_naive.py). Small networks, few steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from impls.baselines.td3_naive import train_td3_naive
from impls.common.actors import mlp_actor_numpy
from impls.data.gp_datasets import mountain_car_expert_dataset

# one thread: tiny networks gain nothing from two, and a shared, busy machine makes OpenMP
# threads wait on each other
SMALL = {"hidden": (16, 16), "log_every": 10, "num_threads": 1}


@pytest.fixture(scope="module")
def data():
    d = mountain_car_expert_dataset(n_trajectories=1, seed=0)
    return d.arrays()


def test_result_shapes_and_history(data):
    threads_before = torch.get_num_threads()
    res = train_td3_naive(*data, gamma=0.99, steps=40, seed=3, **SMALL)
    shapes = [(W.shape, b.shape) for W, b in res.actor_params]
    assert shapes == [((2, 16), (16,)), ((16, 16), (16,)), ((16, 1), (1,))]
    assert all(W.dtype == np.float64 for W, _ in res.actor_params)
    a = res.policy(data[0])
    assert a.shape == (len(data[0]), 1) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(a, mlp_actor_numpy(res.actor_params, data[0]))
    assert [W.shape for W, _ in res.critic_params["q1"]] == [(3, 16), (16, 16), (16, 1)]
    np.testing.assert_array_equal(res.history["step"], np.arange(10, 41, 10))
    for k in ("critic_loss", "actor_loss", "q_mean"):
        assert res.history[k].shape == (4,) and np.all(np.isfinite(res.history[k]))
    assert res.steps == 40 and res.resumed_from_step == 0 and res.wall_time_s > 0
    assert torch.get_num_threads() == threads_before  # restored after the run


def test_critic_fits_rewards_when_gamma_is_zero():
    """gamma = 0: the TD target is the reward, so the critic loss must fall."""
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (64, 2))
    a = rng.uniform(-1, 1, (64, 1))
    r = np.sin(3 * s[:, 0]) * a[:, 0]
    res = train_td3_naive(s, a, r, s, np.zeros(64), gamma=0.0, steps=300, hidden=(32, 32), log_every=50,
                          num_threads=1)
    assert res.history["critic_loss"][-1] < 0.5 * res.history["critic_loss"][0]


def test_deterministic_and_resume_is_bit_identical(data, tmp_path):
    full = train_td3_naive(*data, gamma=0.9, steps=60, seed=1, **SMALL)
    again = train_td3_naive(*data, gamma=0.9, steps=60, seed=1, **SMALL)
    for (W1, b1), (W2, b2) in zip(full.actor_params, again.actor_params):
        np.testing.assert_array_equal(W1, W2)
        np.testing.assert_array_equal(b1, b2)
    ck = tmp_path / "td3.pt"
    part = train_td3_naive(*data, gamma=0.9, steps=30, seed=1, checkpoint_path=ck,
                           checkpoint_every=10, **SMALL)
    assert ck.exists() and part.steps == 30
    rest = train_td3_naive(*data, gamma=0.9, steps=60, seed=1, checkpoint_path=ck,
                           checkpoint_every=10, **SMALL)
    assert rest.resumed_from_step == 30
    for (W1, b1), (W2, b2) in zip(full.actor_params, rest.actor_params):
        np.testing.assert_array_equal(W1, W2)
        np.testing.assert_array_equal(b1, b2)
    for k in full.history:
        np.testing.assert_array_equal(full.history[k], rest.history[k])
    # a checkpoint for other settings is refused, not silently reused
    with pytest.raises(ValueError, match="other data or settings"):
        train_td3_naive(*data, gamma=0.5, steps=60, seed=1, checkpoint_path=ck, **SMALL)


def test_progress_callback(data):
    seen = []
    train_td3_naive(*data, gamma=0.99, steps=20, progress=lambda t, n, rec: seen.append((t, n)), **SMALL)
    assert seen == [(10, 20), (20, 20)]


@pytest.mark.parametrize("change, match", [
    ({"gamma": 1.0}, "gamma"),
    ({"steps": 0}, "steps"),
    ({"seed": -2}, "seed"),
    ({"matmul_dtype": "float16"}, "matmul_dtype"),
    ({"actions": 2.0}, r"\[-1, 1\]"),
    ({"rewards": np.nan}, "NaN"),
    ({"states": "1d"}, "2-D"),
])
def test_bad_inputs(data, change, match):
    s, a, r, s2, d = (np.array(x) for x in data)
    kwargs = {"gamma": 0.99, "steps": 5, **SMALL}
    if "actions" in change:
        a[0, 0] = change.pop("actions")
    if "rewards" in change:
        r[0] = change.pop("rewards")
    if "states" in change:
        change.pop("states")
        s = s[:, 0]
    kwargs.update(change)
    with pytest.raises(ValueError, match=match):
        train_td3_naive(s, a, r, s2, d, **kwargs)


def test_logged_q_at_policy_actions_matches_a_numpy_forward_pass(data):
    """At the last step (a logging step after the actor's update) q_abs_policy and q_policy_mean are
    mean |Q1(s, π(s))| and mean Q1(s, π(s)) of the returned networks, recomputed here in NumPy."""
    S = data[0]
    res = train_td3_naive(*data, gamma=0.99, steps=40, seed=2, **SMALL)

    def q1(sa):
        h = sa
        for W, b in res.critic_params["q1"][:-1]:
            h = np.maximum(h @ W + b, 0.0)
        W, b = res.critic_params["q1"][-1]
        return (h @ W + b)[:, 0]

    q_pi = q1(np.concatenate([S, mlp_actor_numpy(res.actor_params, S)], axis=1))
    assert res.history["q_abs_policy"][-1] == pytest.approx(np.abs(q_pi).mean(), rel=1e-4, abs=1e-6)
    assert res.history["q_policy_mean"][-1] == pytest.approx(q_pi.mean(), rel=1e-4, abs=1e-6)
    # mean |Q| >= |mean Q| (the signed mean is logged as q_mean), at every logged step
    assert np.all(res.history["q_abs_data"] >= np.abs(res.history["q_mean"]) - 1e-7)
