"""Small NumPy helpers shared by the example variants (the parts of the model they all keep)."""

from __future__ import annotations

import numpy as np


def design(states, actions, next_states, terminals, policy, gamma, shape):
    """Φ with rows e_{x_i} - γ_i e_{x'_i} (Eq. 1) over the flattened table of ``shape``."""
    n_s, n_a = shape
    s, a, s2 = (np.asarray(v, dtype=int) for v in (states, actions, next_states))
    g = np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)
    Phi = np.zeros((len(s), n_s * n_a))
    np.add.at(Phi, (np.arange(len(s)), s * n_a + a), 1.0)
    np.add.at(Phi, (np.arange(len(s)), s2 * n_a + np.asarray(policy, dtype=int)[s2]), -g)
    return Phi


def bellman_loss_and_grad(q, states, actions, rewards, next_states, terminals, next_actions, gamma):
    """L_B = Σ (Q(s,a) - r - γ_i Q(s',a'))² and its gradient with respect to the table."""
    s, a, s2, a2 = (np.asarray(v, dtype=int) for v in (states, actions, next_states, next_actions))
    g = np.where(np.asarray(terminals, dtype=bool), 0.0, gamma)
    td = q[s, a] - np.asarray(rewards, float) - g * q[s2, a2]
    grad = np.zeros_like(q)
    np.add.at(grad, (s, a), 2 * td)
    np.add.at(grad, (s2, a2), -2 * g * td)
    return float(td @ td), grad


def kernel_matrix(name, lengthscales, variance, X1, X2):
    """k(X1_p, X2_q): "delta" (exact equality) or "rbf" (per-dimension lengthscales)."""
    if name == "delta":
        return variance * np.all(X1[:, None, :] == X2[None, :, :], axis=-1).astype(float)
    d = (X1[:, None, :] - X2[None, :, :]) / np.asarray(lengthscales, float)
    return variance * np.exp(-0.5 * (d**2).sum(-1))
