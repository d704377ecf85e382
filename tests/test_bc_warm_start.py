"""The behaviour-cloning warm start of the mountain-car sensitivity study (impls/torch_impl/bc_warm_start.py).

Checked against the data: the fitted actor, evaluated by the NumPy forward pass, is closer to the
dataset's actions than the random start, and recovers a known smooth target function."""

from __future__ import annotations

import numpy as np
import pytest

from impls.common.actors import mlp_actor_numpy, mlp_init
from impls.data.gp_datasets import mountain_car_expert_dataset
from impls.experiments.gp import actor_input_transform, load_config
from impls.torch_impl.bc_warm_start import fit_actor_to_actions


def _mse(params, states, actions):
    return float(np.mean(np.sum((mlp_actor_numpy(params, states) - actions) ** 2, axis=1)))


@pytest.mark.parametrize("expert", ["proportional", "bang_bang"])
def test_fits_the_mountain_car_actions_better_than_the_random_start(expert):
    data = mountain_car_expert_dataset(4, 0, expert)
    to_input, _ = actor_input_transform(load_config("mountain_car", smoke=False), "normalised")
    S, A = to_input(data.states), data.actions
    start = mlp_init(np.random.default_rng(0), (2, 64, 64, 1))
    fitted, history = fit_actor_to_actions(start, S, A, steps=200, lr=1e-3)
    before, after = _mse(start, S, A), _mse(fitted, S, A)
    # the expert's actions have mean square ~0.5-1; the fit must remove most of the error
    assert after < 0.2 * before
    assert after < 0.1 * float(np.mean(A ** 2))
    # the pushes' directions: the fit agrees with the expert on (nearly) every state; the start does not
    sign = lambda p: float(np.mean(np.sign(mlp_actor_numpy(p, S)[:, 0]) == np.sign(A[:, 0])))  # noqa: E731
    assert sign(fitted) > 0.9 and sign(fitted) > sign(start)
    # history[0] is the loss of the start, computed by torch: the same as NumPy's forward pass
    assert history[0] == pytest.approx(before, rel=1e-9)
    assert history.shape == (200,)


def test_recovers_a_known_smooth_target():
    """a = tanh(2 s_0 - s_1) on random states: a 2 x 32 ReLU MLP fits it to a small error."""
    rng = np.random.default_rng(1)
    S = rng.uniform(-1, 1, (256, 2))
    A = np.tanh(2 * S[:, :1] - S[:, 1:])
    fitted, _ = fit_actor_to_actions(mlp_init(np.random.default_rng(2), (2, 32, 32, 1)), S, A, steps=1000, lr=3e-3)
    assert _mse(fitted, S, A) < 1e-3
    S_new = rng.uniform(-1, 1, (256, 2))         # and between the training states
    assert _mse(fitted, S_new, np.tanh(2 * S_new[:, :1] - S_new[:, 1:])) < 5e-3


def test_the_start_is_not_modified():
    start = mlp_init(np.random.default_rng(0), (2, 8, 1))
    copy = [(W.copy(), b.copy()) for W, b in start]
    fit_actor_to_actions(start, np.zeros((4, 2)), np.full((4, 1), 0.5), steps=5)
    for (W, b), (W0, b0) in zip(start, copy):
        np.testing.assert_array_equal(W, W0)
        np.testing.assert_array_equal(b, b0)


def test_bad_input_is_refused_with_a_clear_message():
    start = mlp_init(np.random.default_rng(0), (2, 8, 1))
    S, A = np.zeros((4, 2)), np.zeros((4, 1))
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        fit_actor_to_actions(start, S, A, steps=0)
    with pytest.raises(ValueError, match="lr must be positive"):
        fit_actor_to_actions(start, S, A, lr=0.0)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        fit_actor_to_actions(start, S, A + 2.0)
    with pytest.raises(ValueError, match="same N"):
        fit_actor_to_actions(start, S, A[:3])
    with pytest.raises(ValueError, match="d_s = 3"):
        fit_actor_to_actions(start, np.zeros((4, 3)), A)
