"""The overestimation diagnostics the D4RL report draws beside the supportable-Q bound (issue 19):
``q_policy_max`` (the largest min-Q at the actor's sampled actions over the batch) and
``q_pseudo_max`` (the largest Q1 over Alg. 2's 2|B|n pseudo pairs), recomputed here from the
agent's networks at the update's starting parameters, on the faithful and the fused update; and
the data's returns-to-go (impls.common.stability.returns_to_go) by brute force in test_d4rl_plan."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from impls.common.preprocess import prepare
from tests.test_fast_sac import agent_f64, cfg_for, dataset, draws


@pytest.mark.parametrize("path", ["faithful", "fused"])
def test_policy_and_pseudo_maxima_are_those_of_the_updates_draws(path):
    data = prepare(dataset(), cfg_for(path))
    agent = agent_f64(path, data)
    batch, noise = draws(data, agent.cfg, np.random.default_rng(1))
    with torch.no_grad():                       # by hand, before the update moves anything
        obs, nxt = batch["observations"], batch["next_observations"]
        a_pi, _ = agent.actor.sample(obs, noise["pi"])
        q_pi = agent.critics(obs, a_pi)
        states_p = torch.cat([obs, nxt], 0)
        a_p, _ = agent.actor.sample(states_p, noise["pseudo"])                  # (2B, n, d_a)
        q_p = agent.critics(states_p, a_p)                                      # (2, 2B, n)
    diag = agent.update(batch, noise)
    assert float(diag["q_policy_max"]) == pytest.approx(float(torch.min(q_pi[0], q_pi[1]).max()), rel=1e-12)
    assert float(diag["q_pseudo_max"]) == pytest.approx(float(q_p[0].max()), rel=1e-12)
    assert float(diag["q_pseudo_max"]) >= float(diag["q_pseudo_mean"])
