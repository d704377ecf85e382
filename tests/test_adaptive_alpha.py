"""The adaptive α (``adaptive_alpha``; impls/torch_impl/deep/regularisers.py PriorWeight) on a tabular
critic with a fixed policy, against the closed form of its dual step computed here from the
table and the transitions: log α' = log α + η ((mean Q(s_p, π(s_p)) - μ_Q) - (RTG - μ_Q)) / V,
V = max|r| / (1 - γ), RTG the data's mean discounted return-to-go; each update's prior term uses
the α of the step before. Off, α stays the config's exactly; on, it survives a checkpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest

from examples.deep_variants import agents as factories
from spec_tests.tools import agent_audit


def _problem(seed=3):
    data, policy = agent_audit.random_problem(np.random.default_rng(seed))
    return data, np.asarray(policy), agent_audit.one_hot_dataset(data)


def _rtg(data, gamma):
    """Mean discounted return-to-go, by hand: consecutive transitions form a trajectory until a
    terminal (no timeouts here); the last transition ends the data."""
    out, g = [], 0.0
    for r, d in zip(reversed(data.rewards), reversed(data.terminals)):
        g = r + (0.0 if d else gamma * g)
        out.append(g)
    return float(np.mean(out))


def _pseudo_mean(table, data, policy):
    """Mean over S_B = {s, s'} of both critics' Q(s_p, π(s_p)) (the fixed policy's pseudo actions)."""
    states = [*data.states, *data.next_states]
    return float(np.mean([table[c, s * data.n_actions + policy[s]] for c in range(2) for s in states]))


@pytest.mark.parametrize("factory", [factories.cvp_sac, factories.cvp_td3])
def test_the_dual_step_is_the_closed_form(factory, monkeypatch):
    data, policy, dataset = _problem()
    settings = {**agent_audit.SETTINGS, "alpha": 0.05}
    eta = 0.5
    monkeypatch.setattr(factories, "_sac_config", _with_adaptive(factories._sac_config, eta))
    if factory is factories.cvp_td3:
        import impls.common.deep_configs as dc
        monkeypatch.setattr(dc, "TD3Config", _td3_with_adaptive(dc.TD3Config, eta))
    agent = factory(dataset, policy, settings)
    gamma, mu = settings["gamma"], settings["mu_q"]
    v_scale = max(abs(r) for r in data.rewards) / (1 - gamma)
    bound = _rtg(data, gamma) - mu
    alpha = settings["alpha"]
    for _ in range(3):
        table = agent.critics.table.detach().numpy().astype(float).copy()      # at the step's start
        diag = agent.update(agent.sample_batch())
        assert float(diag["cvp_alpha"]) == pytest.approx(alpha, rel=1e-6)     # this update used the last α (float32 Q)
        g = _pseudo_mean(table, data, policy) - mu
        alpha = math.exp(math.log(alpha) + eta * (g - bound) / v_scale)
        assert agent.prior_weight.value == pytest.approx(alpha, rel=1e-6)
    restored = factory(dataset, policy, settings)
    restored.prior_weight.load_state_dict(agent.modules()["cvp_alpha"].state_dict())
    assert restored.prior_weight.value == agent.prior_weight.value


def test_off_alpha_is_the_configs_exactly():
    _, policy, dataset = _problem()
    agent = factories.cvp_sac(dataset, policy, {**agent_audit.SETTINGS, "alpha": 1e-3})
    for _ in range(3):
        diag = agent.update(agent.sample_batch())
    assert agent.prior_weight.value == 1e-3 and "cvp_alpha" not in diag and "cvp_alpha" not in agent.modules()


def test_adaptive_alpha_needs_a_positive_start():
    from impls.common.deep_configs import SACConfig
    from impls.common.preprocess import prepare
    from impls.torch_impl.deep.sac import SACAgent

    _, _, dataset = _problem()
    cfg = SACConfig(alpha=0.0, adaptive_alpha=True, normalize_states=False, batch_size=4)
    with pytest.raises(ValueError, match="alpha > 0"):
        SACAgent(cfg, prepare(dataset, cfg), 0)


def _with_adaptive(make, eta):
    def config(dataset, settings, **extra):
        return make(dataset, settings, adaptive_alpha=True, adaptive_alpha_lr=eta, **extra)
    return config


def _td3_with_adaptive(cls, eta):
    def config(**kw):
        return cls(**kw, adaptive_alpha=True, adaptive_alpha_lr=eta)
    return config
