"""Framework-free actor initialisation, so torch and jax runs can start from identical weights.

The deep actors of Alg. 1 are MLPs  s -> ReLU(W1 s + b1) -> ... -> tanh(W_L h + b_L), their
parameters a list of (W, b) pairs with W of shape (fan_in, fan_out). The paper states only
the layer sizes (2 x 256, App. D); ReLU hidden units and a tanh output squashing actions to
[-1, 1] are our choice (the usual TD3/SAC actor).
"""

from __future__ import annotations

import itertools

import numpy as np


def mlp_init(rng: np.random.Generator, sizes: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """PyTorch's nn.Linear default: W, b ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)), float64."""
    params = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        bound = 1.0 / np.sqrt(fan_in)
        W = rng.uniform(-bound, bound, (fan_in, fan_out))
        b = rng.uniform(-bound, bound, fan_out)
        params.append((W, b))
    return params


def mlp_actor_numpy(params, states: np.ndarray) -> np.ndarray:
    """Evaluate the MLP actor in NumPy (for rollouts and cross-framework checks)."""
    h = np.atleast_2d(states)
    for W, b in params[:-1]:
        h = np.maximum(h @ W + b, 0.0)
    W, b = params[-1]
    return np.tanh(h @ W + b)
