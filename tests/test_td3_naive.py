"""App. D's naive TD3 (impls/experiments/td3_naive.py): a configuration of the one deep TD3 agent.
Small networks, few steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from impls.common.deep_configs import TD3Config, algorithm_config
from impls.data.gp_datasets import mountain_car_expert_dataset
from impls.experiments.td3_naive import NaiveTD3Config, app_d_config, train_td3_naive

SMALL = {"hidden": (16, 16), "log_every": 10, "num_threads": 1}


@pytest.fixture(scope="module")
def data():
    return mountain_car_expert_dataset(n_trajectories=1, seed=0).arrays()


def test_app_d_settings_are_the_td3_algorithm_with_full_batch():
    cfg = app_d_config(0.99)
    base = algorithm_config("td3")                      # the deep td3 algorithm (CVP-TD3 with α = 0)
    assert isinstance(cfg, TD3Config) and cfg.regulariser == base.regulariser == "none" and cfg.alpha == 0.0
    # App. D: Adam 3e-4, τ = 0.005, target noise 0.2 clipped at 0.5, delay 2, 2 x 256, full batch
    assert (cfg.actor_lr, cfg.critic_lr, cfg.tau, cfg.policy_noise, cfg.noise_clip, cfg.policy_freq) == \
        (3e-4, 3e-4, 0.005, 0.2, 0.5, 2)
    assert cfg.actor_hidden == cfg.critic_hidden == (256, 256) and cfg.full_batch and cfg.gamma == 0.99
    assert app_d_config(0.9, lr_actor=1e-3, hidden=[64, 64]).actor_lr == 1e-3
    assert app_d_config(0.9, hidden=[64, 64]).critic_hidden == (64, 64)
    with pytest.raises(ValueError, match="unknown TD3 setting"):
        app_d_config(0.9, lr=1.0)
    assert NaiveTD3Config().full_batch and not TD3Config().__dict__.get("full_batch", False)


def test_one_td3_update_in_the_tree():
    """The baseline trains the deep agent (no update of its own)."""
    from pathlib import Path

    import impls.experiments.td3_naive as mod

    src = Path(mod.__file__).read_text()
    assert "backward" not in src and "optim" not in src


def test_full_batch_uses_every_transition(data):
    from impls.common.preprocess import prepare
    from impls.data.offline import OfflineDataset
    from impls.torch_impl.deep.td3 import TD3Agent

    s, a, r, s2, d = data
    od = OfflineDataset(observations=s, actions=a, rewards=r, next_observations=s2, terminals=d,
                        timeouts=np.zeros(len(r)))
    cfg = app_d_config(0.99, hidden=(8, 8))
    agent = TD3Agent(cfg, prepare(od, cfg), 0)
    batch = agent.sample_batch()
    np.testing.assert_array_equal(batch["observations"].numpy(), s.astype(np.float32))
    state = agent.gen.get_state()
    agent.sample_batch()
    assert torch.equal(agent.gen.get_state(), state)     # no index draw


def test_history_and_policy(data, tmp_path):
    res = train_td3_naive(*data, gamma=0.99, steps=40, seed=3, out_dir=tmp_path / "a", **SMALL)
    a = res.policy(data[0])
    assert a.shape == (len(data[0]), 1) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(res.history["step"], np.arange(10, 41, 10))
    for k in ("critic_loss", "actor_loss", "q_mean", "q_abs_data", "q_abs_policy", "q_policy_mean"):
        assert res.history[k].shape == (4,) and np.all(np.isfinite(res.history[k]))
    assert np.all(res.history["q_abs_data"] >= np.abs(res.history["q_mean"]) - 1e-7)
    assert res.steps == 40 and res.resumed_from_step == 0 and res.wall_time_s > 0


def test_critic_fits_rewards_when_gamma_is_zero(tmp_path):
    """gamma = 0: the TD target is the reward, so the critic loss must fall."""
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (64, 2))
    a = rng.uniform(-1, 1, (64, 1))
    r = np.sin(3 * s[:, 0]) * a[:, 0]
    res = train_td3_naive(s, a, r, s, np.zeros(64), gamma=0.0, steps=300, seed=0, out_dir=tmp_path,
                          hidden=(32, 32), log_every=50)
    assert res.history["critic_loss"][-1] < 0.5 * res.history["critic_loss"][0]


def test_resume_is_identical(data, tmp_path):
    full = train_td3_naive(*data, gamma=0.9, steps=60, seed=1, out_dir=tmp_path / "full", **SMALL)
    train_td3_naive(*data, gamma=0.9, steps=30, seed=1, out_dir=tmp_path / "part", checkpoint_every=10, **SMALL)
    rest = train_td3_naive(*data, gamma=0.9, steps=60, seed=1, out_dir=tmp_path / "part", checkpoint_every=10,
                           **SMALL)
    assert rest.resumed_from_step == 30
    np.testing.assert_array_equal(full.policy(data[0]), rest.policy(data[0]))
    for k in full.history:
        np.testing.assert_array_equal(full.history[k], rest.history[k])


def test_actions_outside_the_box_are_refused(data, tmp_path):
    s, a, r, s2, d = (np.array(x) for x in data)
    a[0, 0] = 2.0
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        train_td3_naive(s, a, r, s2, d, gamma=0.99, steps=5, seed=0, out_dir=tmp_path, **SMALL)
