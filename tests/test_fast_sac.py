"""The fused torch CVP-SAC update (FastSACAgent, impls/torch_impl/deep/sac.py): in float64 it is
the faithful update (same weights, batch, noise -> same parameters and diagnostics); its pseudo
pass's hand-written backward equals autograd's; the bfloat16 variant stays close to float32 over
one update; and it still uses Alg. 2's one source of truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from impls.common import deep_configs as dc
from impls.common.preprocess import prepare
from impls.data.offline import OfflineDataset
from impls.torch_impl.deep import networks, regularisers
from impls.torch_impl.deep.agents import make_agent


def dataset(n=300, obs_dim=5, action_dim=3, seed=0):
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, obs_dim))
    a = rng.uniform(-1, 1, (n, action_dim))
    s2 = s + 0.1 * rng.normal(size=(n, obs_dim))
    r = np.tanh(s2[:, 0]) + 0.1 * a.sum(1)
    term = (rng.uniform(size=n) < 0.05).astype(float)
    return OfflineDataset(s, a, r, s2, term, np.zeros(n), name="random")


def cfg_for(path, **extra):
    return dc.apply_overrides(dc.algorithm_config("cvp_sac"), {
        "actor_hidden": (32, 32, 32), "critic_hidden": (32, 32, 32), "batch_size": 16, "n_samples": 4,
        "alpha": 0.5, "mu_q": 1.5, "update_path": path, **extra})


def in_float64(agent):
    """A SAC-family agent with its networks and log α in float64 (for the equivalence tests)."""
    for m in (agent.actor, agent.critics, agent.target_critics):
        m.double()
    agent.log_ent_coef.data = agent.log_ent_coef.data.double()
    return agent


def agent_f64(path, data, seed=2, **extra):
    return in_float64(make_agent("cvp_sac", cfg_for(path, **extra), data, seed, 10))


def batch_of(data, batch_size, rng, dtype=torch.float64):
    """``batch_size`` transitions drawn uniformly, as tensors of ``dtype``."""
    idx = rng.integers(0, len(data), batch_size)
    return {k: torch.as_tensor(getattr(data, k)[idx], dtype=dtype)
            for k in ("observations", "actions", "rewards", "next_observations", "terminals")}


def draws(data, cfg, rng, dtype=torch.float64):
    batch = batch_of(data, cfg.batch_size, rng, dtype)
    B, d_a = cfg.batch_size, data.actions.shape[1]
    noise = {"pi": rng.normal(size=(B, d_a)), "next": rng.normal(size=(B, d_a)),
             "pseudo": rng.normal(size=(2 * B, cfg.n_samples, d_a))}
    return batch, {k: torch.as_tensor(v, dtype=dtype) for k, v in noise.items()}


@pytest.mark.parametrize("extra", [{}, {"pseudo_next_eval": "state", "bellman_reduction": "sum",
                                        "backup_entropy": True, "alpha_optimizer": "sgd"}])
def test_fused_update_is_the_faithful_update_in_float64(extra):
    data = prepare(dataset(), cfg_for("fused", **extra))
    faithful, fused = agent_f64("faithful", data, **extra), agent_f64("fused", data, **extra)
    assert type(fused).__name__ == "FastSACAgent" and type(faithful).__name__ == "SACAgent"
    rng = np.random.default_rng(5)
    for _ in range(3):
        batch, noise = draws(data, faithful.cfg, rng)
        faithful.step += 1
        fused.step += 1
        d_ref, d_new = faithful.update(batch, noise), fused.update(batch, noise)
        assert set(d_ref) == set(d_new)
        for k in d_ref:
            assert float(d_new[k]) == pytest.approx(float(d_ref[k]), rel=1e-10, abs=1e-12), k
    ref, new = faithful.parameters_numpy(), fused.parameters_numpy()
    start = agent_f64("faithful", data, **extra).parameters_numpy()
    for k in ref:
        # Adam divides by sqrt(v) + 1e-8: where a gradient is ~1e-9 it amplifies float64 rounding of
        # the gradient ~1e4-fold, so the tolerance scales with how far the parameter moved
        moved = np.abs(ref[k] - start[k]).max()
        np.testing.assert_allclose(new[k], ref[k], rtol=1e-10, atol=1e-12 + 1e-8 * moved, err_msg=k)


def test_hand_written_backward_equals_autograd():
    torch.manual_seed(0)
    C, P, d, H = 2, 50, 7, 16
    weights = [torch.randn(C, d, H, dtype=torch.float64), torch.randn(C, H, H, dtype=torch.float64),
               torch.randn(C, H, 1, dtype=torch.float64)]
    biases = [torch.randn(C, 1, H, dtype=torch.float64), torch.randn(C, 1, H, dtype=torch.float64),
              torch.randn(C, 1, 1, dtype=torch.float64)]
    x, g = torch.randn(P, d, dtype=torch.float64), torch.randn(C, P, dtype=torch.float64)
    q, acts, h_out = networks.pseudo_forward(weights, biases, x, torch.float64)
    dW, db = networks.pseudo_backward(weights, acts, h_out, g, torch.float64)
    params = [p.clone().requires_grad_() for p in (*weights, *biases)]
    h = x.unsqueeze(0).expand(C, -1, -1)
    for W, b in zip(params[:2], params[3:5]):
        h = torch.relu(torch.baddbmm(b, h, W))
    q_ref = torch.baddbmm(params[5], h, params[2]).squeeze(-1)
    torch.testing.assert_close(q, q_ref.detach(), rtol=1e-12, atol=1e-12)
    grads = torch.autograd.grad((q_ref * g).sum(), params)
    for got, want in zip([*dW, *db], grads):
        torch.testing.assert_close(got, want, rtol=1e-11, atol=1e-11)


def test_bf16_path_stays_close_to_float32_over_one_update():
    """One update from the same state: with bfloat16 hidden layers in the pseudo pass the critics'
    gradients (Bellman + prior, what Adam is given) stay within 2% of float32's, the Bellman
    term is float32's exactly (it is not rounded), the prior within 3%."""
    data = prepare(dataset(), cfg_for("fused"))
    a32 = make_agent("cvp_sac", cfg_for("fused"), data, 2, 10)
    a16 = make_agent("cvp_sac", cfg_for("fused_bf16"), data, 2, 10)
    batch, noise = draws(data, a32.cfg, np.random.default_rng(5), torch.float32)
    d32, d16 = a32.update(batch, noise), a16.update(batch, noise)
    assert float(d16["qf1_loss"]) == float(d32["qf1_loss"])
    assert float(d16["reg1_loss"]) == pytest.approx(float(d32["reg1_loss"]), rel=3e-2)
    assert float(d16["reg1_loss"]) != float(d32["reg1_loss"])            # the bf16 path did round
    for p32, p16 in zip([*a32.critics.weights, *a32.critics.biases], [*a16.critics.weights, *a16.critics.biases]):
        g32, g16 = p32.grad, p16.grad                   # kept until the next update's zero_grad
        assert float((g16 - g32).norm()) < 0.02 * float(g32.norm())


def test_bf16_everywhere_path_stays_close_to_float32_over_one_update():
    """``bf16`` (every hidden layer in bfloat16, Q and everything after it float32): one update
    from the same state and draws gives the float32 path's losses and gradients to bfloat16's
    relative precision -- Q and the Bellman loss within 1%, every parameter's gradient within 10%
    of float32's by norm (2^-8 per rounded activation and backpropagated signal, compounded through
    the layers; measured 0.1-8% at initialisation, where gradients are small sums that partly
    cancel; minibatch noise is far larger) -- and does round (it is not float32 under another
    name). Whether *training* is unchanged is benchmarks/precision_check.py's question."""
    data = prepare(dataset(), cfg_for("fused"))
    a32 = make_agent("cvp_sac", cfg_for("fused"), data, 2, 10)
    a16 = make_agent("cvp_sac", cfg_for("bf16"), data, 2, 10)
    batch, noise = draws(data, a32.cfg, np.random.default_rng(5), torch.float32)
    d32, d16 = a32.update(batch, noise), a16.update(batch, noise)
    for k in ("q1_mean", "q2_mean", "target_q_mean", "qf1_loss", "qf2_loss", "q_pseudo_mean", "policy_loss", "log_pi"):
        assert float(d16[k]) == pytest.approx(float(d32[k]), rel=1e-2, abs=1e-3), k
    assert float(d16["reg1_loss"]) == pytest.approx(float(d32["reg1_loss"]), rel=3e-2)
    assert float(d16["qf1_loss"]) != float(d32["qf1_loss"])              # the Bellman term is rounded too
    for m32, m16 in ((a32.critics, a16.critics), (a32.actor, a16.actor)):
        for (name, p32), p16 in zip(m32.named_parameters(), m16.parameters()):
            g32, g16 = p32.grad, p16.grad
            assert float((g16 - g32).norm()) <= 0.10 * float(g32.norm()) + 1e-12, name


def test_pseudo_pass_with_rounded_output_keeps_q_minus_mu_relative():
    """``round_output`` (the ``bf16`` path's pseudo pass) folds μ_Q into the output layer's float32
    bias: Q - μ_Q is rounded relative to itself, so with μ_Q = 1e4 and Q - μ_Q of order 1 it is
    still right to bfloat16's precision (rounding Q first would leave an error of ~1e4 / 2^8 = 40)."""
    torch.manual_seed(0)
    C, P, d, H, mu = 2, 64, 7, 32, 1.0e4
    weights = [torch.randn(C, d, H) / d ** 0.5, torch.randn(C, H, H) / H ** 0.5, torch.randn(C, H, 1) / H ** 0.5]
    biases = [torch.zeros(C, 1, H), torch.zeros(C, 1, H), torch.full((C, 1, 1), mu)]
    x = torch.randn(P, d)
    q32, _, _ = networks.pseudo_forward(weights, biases, x, torch.float32)
    q16, acts, h_out = networks.pseudo_forward(weights, biases, x, torch.bfloat16, round_output=True, mu_q=mu)
    dev32, dev16 = q32 - mu, q16 - mu
    assert float(dev32.abs().max()) < 10                                  # Q - μ_Q is of order 1
    assert float((dev16 - dev32).abs().max()) < 0.05 * float(dev32.abs().max())
    dW, _db = networks.pseudo_backward(weights, acts, h_out, torch.ones(C, P), torch.bfloat16)
    assert [w.shape for w in dW] == [w.shape for w in weights] and all(w.dtype == torch.float32 for w in dW)


def test_fused_path_uses_the_one_alg2_loss(monkeypatch):
    data = prepare(dataset(), cfg_for("fused"))
    a, b = agent_f64("fused", data), agent_f64("fused", data)
    batch, noise = draws(data, a.cfg, np.random.default_rng(5))
    d_ref = a.update(batch, noise)
    original = regularisers.cvp_critic_loss

    def doubled_prior(*args, **kw):
        bellman, prior = original(*args, **kw)
        return bellman, 2.0 * prior

    monkeypatch.setattr(regularisers, "cvp_critic_loss", doubled_prior)
    d_new = b.update(batch, noise)
    assert float(d_new["reg1_loss"]) == pytest.approx(2 * float(d_ref["reg1_loss"]), rel=1e-12)
    assert not np.allclose(a.parameters_numpy()["critics.weights.0"], b.parameters_numpy()["critics.weights.0"])


def test_unknown_update_path_is_rejected():
    with pytest.raises(ValueError, match="update_path must be one of"):
        dc.validate(dc.apply_overrides(dc.algorithm_config("cvp_sac"), {"update_path": "fast"}), "sac")


@pytest.mark.parametrize("path", ["fused", "bf16"])
def test_fast_paths_resume_exactly_from_their_state(path):
    """A checkpoint of a fast path (fused Adam's state included) continues bit for bit."""
    data = prepare(dataset(), cfg_for(path))
    straight = make_agent("cvp_sac", cfg_for(path), data, 3, 10)
    straight.train_steps(6, 6)
    first = make_agent("cvp_sac", cfg_for(path), data, 3, 10)
    first.train_steps(4, 4)
    state = first.state_dict()
    resumed = make_agent("cvp_sac", cfg_for(path), data, 3, 10)
    resumed.load_state_dict(state)
    resumed.train_steps(2, 2)
    want, got = straight.parameters_numpy(), resumed.parameters_numpy()
    assert want.keys() == got.keys()
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
