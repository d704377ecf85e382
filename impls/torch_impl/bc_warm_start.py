"""Behaviour-cloning warm start of an Alg. 1 actor (our sensitivity study, not in the paper).

The paper starts Alg. 1 from an actor it does not describe (App. D states only its layers).
To test whether the mountain-car outcome depends on where the actor starts, the sensitivity
study also starts Alg. 1 from an actor first fitted to the dataset's actions: a short
full-batch Adam regression of π_θ(s) onto a (mean squared error), from the same random
initial weights. The result is a list of (W, b) pairs, the layout of
``impls.common.actors`` that ``impls.torch_impl.alg1.train_alg1(init_params=...)`` takes.
"""

from __future__ import annotations

import numpy as np
import torch

from impls.torch_impl.alg1 import MLPActor
from impls.torch_impl.core import F64


def fit_actor_to_actions(init_params, states, actions, steps: int = 300, lr: float = 1e-3):
    """Fit the MLP actor ``init_params`` to the dataset: minimise mean ||π_θ(s) - a||².

    states (N, d_s), actions (N, d_a) in [-1, 1] (the actor's tanh range). Full-batch Adam,
    ``steps`` steps of learning rate ``lr``, float64. Returns (params, mse_history) with
    mse_history[t] the loss before step t (t = 0..steps-1) and params the fitted weights.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if not lr > 0:
        raise ValueError(f"lr must be positive, got {lr!r}")
    S = torch.tensor(np.asarray(states, dtype=np.float64), dtype=F64)   # a copy: the data may be read-only
    A = torch.tensor(np.asarray(actions, dtype=np.float64), dtype=F64)
    if S.dim() != 2 or A.dim() != 2 or len(S) != len(A):
        raise ValueError(f"states (N, d_s) and actions (N, d_a) must be 2-d with the same N; got "
                         f"{tuple(S.shape)} and {tuple(A.shape)}")
    if float(A.abs().max()) > 1.0:
        raise ValueError("actions must lie in [-1, 1] (the actor's tanh output range)")
    actor = MLPActor(init_params)
    if actor.layers[0].in_features != S.shape[1] or actor.layers[-1].out_features != A.shape[1]:
        raise ValueError(f"the actor maps {actor.layers[0].in_features} -> {actor.layers[-1].out_features} dims "
                         f"but the data has d_s = {S.shape[1]}, d_a = {A.shape[1]}")
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    history = np.empty(steps)
    for step in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = (actor(S) - A).pow(2).sum(dim=1).mean()
        loss.backward()
        opt.step()
        history[step] = float(loss.detach())
    return actor.to_params(), history
