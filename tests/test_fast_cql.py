"""The fused torch CQL update (FastSACAgent with regulariser "cql", impls/torch_impl/deep/sac.py):
in float64 it is the faithful update (same weights, batch, noise -> same parameters and
diagnostics); the hand-written backward of its sampled-action pass equals autograd's; the
bfloat16 variants stay close to float32 over one update; and it still computes CQL's penalty with
``regularisers.cql_penalty``, the one source of truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from impls.common import deep_configs as dc
from impls.common.preprocess import prepare
from impls.torch_impl.deep import networks, regularisers
from impls.torch_impl.deep.agents import make_agent
from tests.test_fast_sac import batch_of, dataset, in_float64


def cfg_for(path, **extra):
    return dc.apply_overrides(dc.algorithm_config("cql"), {
        "actor_hidden": (32, 32, 32), "critic_hidden": (32, 32, 32), "batch_size": 16, "cql_n_actions": 4,
        "cql_alpha": 5.0, "update_path": path, **extra})


def agent_f64(path, data, seed=2, **extra):
    return in_float64(make_agent("cql", cfg_for(path, **extra), data, seed, 10))


def draws(data, cfg, rng, dtype=torch.float64):
    """A batch and CQL's noise (SACAgent.sample_noise's keys for regulariser cql)."""
    batch = batch_of(data, cfg.batch_size, rng, dtype)
    B, n, d_a = cfg.batch_size, cfg.cql_n_actions, data.actions.shape[1]
    noise = {"pi": rng.normal(size=(B, d_a)), "next": rng.normal(size=(B, d_a)),
             "cql_random": rng.uniform(-1, 1, (B, n, d_a)), "cql_current": rng.normal(size=(B, n, d_a)),
             "cql_next": rng.normal(size=(B, n, d_a))}
    return batch, {k: torch.as_tensor(v, dtype=dtype) for k, v in noise.items()}


SETTINGS = [
    {"cql_importance_sample": True},
    {"cql_importance_sample": False},
    # the other reductions and switches, a temperature, an active clip and SGD on log α
    {"cql_importance_sample": True, "bellman_reduction": "sum", "backup_entropy": True, "cql_temp": 0.7,
     "cql_clip_diff_min": -0.5, "cql_clip_diff_max": 3.0, "alpha_optimizer": "sgd", "max_action": 2.0},
]


@pytest.mark.parametrize("extra", SETTINGS, ids=["is", "no_is", "sum_backup_clip"])
def test_fused_cql_update_is_the_faithful_update_in_float64(extra):
    data = prepare(dataset(), cfg_for("fused", **extra))
    faithful, fused = agent_f64("faithful", data, **extra), agent_f64("fused", data, **extra)
    assert type(fused).__name__ == "FastSACAgent" and type(faithful).__name__ == "SACAgent"
    rng = np.random.default_rng(5)
    for _ in range(3):
        batch, noise = draws(data, faithful.cfg, rng)
        faithful.step += 1
        fused.step += 1
        d_ref, d_new = faithful.update(batch, noise), fused.update(batch, noise)
        assert set(d_ref) == set(d_new) and {"cql_std_q1", "q_rand_mean"} <= set(d_new)
        for k in d_ref:
            assert float(d_new[k]) == pytest.approx(float(d_ref[k]), rel=1e-9, abs=1e-12), k
    assert float(fused.log_ent_coef.detach()) == pytest.approx(float(faithful.log_ent_coef.detach()), rel=1e-9, abs=1e-15)
    assert float(faithful.log_ent_coef.detach()) != 0.0                               # log c did move
    ref, new = faithful.parameters_numpy(), fused.parameters_numpy()
    assert ref.keys() == new.keys() and {k.split(".")[0] for k in ref} == {"actor", "critics", "target_critics"}
    start = agent_f64("faithful", data, **extra).parameters_numpy()
    for k in ref:
        # Adam divides by sqrt(v) + 1e-8: where a gradient is ~1e-9 it amplifies float64 rounding of
        # the gradient ~1e4-fold, so the tolerance scales with how far the parameter moved
        moved = np.abs(ref[k] - start[k]).max()
        np.testing.assert_allclose(new[k], ref[k], rtol=1e-9, atol=1e-12 + 1e-8 * moved, err_msg=k)


def test_clip_is_active_in_the_clipped_setting():
    """The third setting's clip bounds do bind (else that case would not test the clip)."""
    extra = SETTINGS[2]
    data = prepare(dataset(), cfg_for("fused", **extra))
    agent = agent_f64("fused", data, **extra)
    batch, noise = draws(data, agent.cfg, np.random.default_rng(5))
    cfg = agent.cfg
    with torch.no_grad():
        obs, nxt = batch["observations"], batch["next_observations"]
        a_cur, lp_cur = agent.actor.sample(obs, noise["cql_current"])
        a_nxt, lp_nxt = agent.actor.sample(nxt, noise["cql_next"])
        q_pred = agent.critics(obs, batch["actions"])
        args = (q_pred, agent.critics(obs, noise["cql_random"] * cfg.max_action), agent.critics(obs, a_cur),
                agent.critics(obs, a_nxt), lp_cur, lp_nxt)
        kw = {"action_dim": agent.action_dim, "importance_sample": True, "temp": cfg.cql_temp}
        clipped, _ = regularisers.cql_penalty(*args, **kw, clip_min=cfg.cql_clip_diff_min,
                                              clip_max=cfg.cql_clip_diff_max)
        free, _ = regularisers.cql_penalty(*args, **kw, clip_min=-np.inf, clip_max=np.inf)
    assert not torch.allclose(clipped, free)


def test_cql_rows_hand_written_backward_equals_autograd():
    """One pass of the fused CQL term, direct: the 3|B|n sampled rows forward by hand
    (networks.pseudo_forward) and the penalty's gradient backpropagated by hand
    (networks.pseudo_backward) give the critics' gradients that autograd gives for
    cql_alpha · cql_penalty through the critics (its Q(s, a) part held fixed here)."""
    torch.manual_seed(0)
    C, B, n, d_s, d_a, H = 2, 8, 3, 5, 2, 16
    weights = [torch.randn(C, d_s + d_a, H, dtype=torch.float64) / 2, torch.randn(C, H, H, dtype=torch.float64) / 4,
               torch.randn(C, H, 1, dtype=torch.float64) / 4]
    biases = [torch.randn(C, 1, H, dtype=torch.float64) / 4, torch.randn(C, 1, H, dtype=torch.float64) / 4,
              torch.randn(C, 1, 1, dtype=torch.float64)]
    obs = torch.randn(B, d_s, dtype=torch.float64)
    a_rand, a_cur, a_nxt = (torch.rand(B, n, d_a, dtype=torch.float64) * 2 - 1 for _ in range(3))
    lp_cur, lp_nxt = torch.randn(B, n, dtype=torch.float64), torch.randn(B, n, dtype=torch.float64)
    q_pred = torch.randn(C, B, dtype=torch.float64)
    kw = {"action_dim": d_a, "importance_sample": True, "temp": 1.0, "clip_min": -np.inf, "clip_max": np.inf}

    # by hand: the rows as FastSACAgent lays them out, (s, random), (s, a ~ π(·|s)), (s, a ~ π(·|s'))
    a_rows = torch.cat([a_rand, a_cur, a_nxt], 1)
    rows = torch.cat([obs.unsqueeze(1).expand(-1, 3 * n, -1), a_rows], -1).reshape(-1, d_s + d_a)
    q_rows, acts, h_out = networks.pseudo_forward(weights, biases, rows, torch.float64)
    q_rows.requires_grad_(True)
    q_rand, q_c, q_n = q_rows.reshape(C, B, 3, n).unbind(2)
    diff, _ = regularisers.cql_penalty(q_pred, q_rand, q_c, q_n, lp_cur, lp_nxt, **kw)
    (g,) = torch.autograd.grad(3.0 * diff.sum(), q_rows)
    dW, db = networks.pseudo_backward(weights, acts, h_out, g, torch.float64)

    # autograd through the critics' parameters
    params = [p.clone().requires_grad_() for p in (*weights, *biases)]

    def q_at(actions):
        h = torch.cat([obs.unsqueeze(1).expand(-1, n, -1), actions], -1).reshape(-1, d_s + d_a)
        h = h.unsqueeze(0).expand(C, -1, -1)
        for W, b in zip(params[:2], params[3:5]):
            h = torch.relu(torch.baddbmm(b, h, W))
        return torch.baddbmm(params[5], h, params[2]).reshape(C, B, n)

    q_ref = [q_at(a) for a in (a_rand, a_cur, a_nxt)]
    torch.testing.assert_close(q_rand.detach(), q_ref[0].detach(), rtol=1e-12, atol=1e-12)
    diff_ref, _ = regularisers.cql_penalty(q_pred, q_ref[0], q_ref[1], q_ref[2], lp_cur, lp_nxt, **kw)
    grads = torch.autograd.grad(3.0 * diff_ref.sum(), params)
    for got, want in zip([*dW, *db], grads):
        torch.testing.assert_close(got, want, rtol=1e-11, atol=1e-12)


def _one_update(path, monkeypatch=None):
    """One update from the same state and draws; with ``monkeypatch``, also the sampled rows' own
    gradient (what networks.pseudo_backward returned: the part computed in bfloat16)."""
    data = prepare(dataset(), cfg_for("fused"))
    agent = make_agent("cql", cfg_for(path), data, 2, 10)
    batch, noise = draws(data, agent.cfg, np.random.default_rng(5), torch.float32)
    by_hand = {}
    if monkeypatch is not None:
        original = networks.pseudo_backward

        def spy(*args, **kw):
            by_hand["dW"], by_hand["db"] = original(*args, **kw)
            return by_hand["dW"], by_hand["db"]

        monkeypatch.setattr(networks, "pseudo_backward", spy)
    return agent, agent.update(batch, noise), by_hand


def test_fused_bf16_cql_stays_close_to_float32_over_one_update(monkeypatch):
    """``fused_bf16``: only the sampled-action pass's hidden layers are bfloat16, so the Bellman
    term, Q(s, a) and the actor are float32's exactly, and the CQL term's value moves by bfloat16's
    relative rounding (2^-8 = 0.4% per rounded activation; Q's through three hidden layers: within
    2%). The critics' gradients: the sampled rows' part (by hand, in bfloat16) is within 3% of
    float32's by its own norm (input, activations and backpropagated signals each rounded to 2^-8,
    compounded through three layers: measured 0.2-2%). The *total* gradient is that part minus
    cql_alpha/|B| Σ ∂Q(s, a) and the Bellman term's, which nearly cancel it (at initialisation the
    sampled part's norm is 1.4-9x the total's), so the bound is relative to the sampled part."""
    a32, d32, hand32 = _one_update("fused", monkeypatch)
    a16, d16, _ = _one_update("fused_bf16", monkeypatch)
    for k in ("qf1_loss", "qf2_loss", "q1_mean", "q2_mean", "target_q_mean", "policy_loss", "log_pi"):
        assert float(d16[k]) == float(d32[k]), k
    for k in ("reg1_loss", "reg2_loss", "q_rand_mean", "cql_std_q1"):
        assert float(d16[k]) == pytest.approx(float(d32[k]), rel=2e-2, abs=1e-3), k
    assert float(d16["q_rand_mean"]) != float(d32["q_rand_mean"])     # the bf16 path did round
    params32 = [*a32.critics.weights, *a32.critics.biases]
    params16 = [*a16.critics.weights, *a16.critics.biases]
    for p32, p16, part in zip(params32, params16, [*hand32["dW"], *hand32["db"]]):
        g32, g16 = p32.grad, p16.grad                   # kept until the next update's zero_grad
        assert float((g16 - g32).norm()) < 0.03 * float(part.norm()) + 1e-12
    for p32, p16 in zip(a32.actor.parameters(), a16.actor.parameters()):
        torch.testing.assert_close(p16.grad, p32.grad, rtol=0, atol=0)


def test_bf16_cql_stays_close_to_float32_over_one_update():
    """``bf16`` (every hidden layer in bfloat16, Q and everything after it float32): losses and Q
    within 1-2% (bfloat16's 2^-8 relative rounding per activation, three hidden layers), every
    parameter's gradient within 10% by norm (as test_fast_sac.py's bf16 bound: rounded activations
    and backpropagated signals compounded through the layers; gradients at initialisation are
    small sums that partly cancel), and the Bellman term does round."""
    a32, d32, _ = _one_update("fused")
    a16, d16, _ = _one_update("bf16")
    for k in ("q1_mean", "q2_mean", "target_q_mean", "qf1_loss", "qf2_loss", "policy_loss", "log_pi", "q_rand_mean"):
        assert float(d16[k]) == pytest.approx(float(d32[k]), rel=1e-2, abs=1e-3), k
    for k in ("reg1_loss", "reg2_loss", "cql_std_q1"):
        assert float(d16[k]) == pytest.approx(float(d32[k]), rel=2e-2, abs=1e-3), k
    assert float(d16["qf1_loss"]) != float(d32["qf1_loss"])
    for m32, m16 in ((a32.critics, a16.critics), (a32.actor, a16.actor)):
        for (name, p32), p16 in zip(m32.named_parameters(), m16.parameters()):
            assert float((p16.grad - p32.grad).norm()) <= 0.10 * float(p32.grad.norm()) + 1e-12, name


@pytest.mark.parametrize("path", ["fused", "fused_bf16", "bf16"])
def test_fused_cql_uses_the_one_cql_penalty(monkeypatch, path):
    """Every fused path computes CQL's term with regularisers.cql_penalty, once per update, and a
    change to it changes the update (value and gradient)."""
    data = prepare(dataset(), cfg_for(path))
    a, b = make_agent("cql", cfg_for(path), data, 2, 10), make_agent("cql", cfg_for(path), data, 2, 10)
    batch, noise = draws(data, a.cfg, np.random.default_rng(5), torch.float32)
    d_ref = a.update(batch, noise)
    original, calls = regularisers.cql_penalty, []

    def doubled(*args, **kw):
        calls.append(1)
        diff, std = original(*args, **kw)
        return 2.0 * diff, std

    monkeypatch.setattr(regularisers, "cql_penalty", doubled)
    d_new = b.update(batch, noise)
    assert len(calls) == 1
    assert float(d_new["reg1_loss"]) == pytest.approx(2 * float(d_ref["reg1_loss"]), rel=1e-6)
    assert not np.allclose(a.parameters_numpy()["critics.weights.0"], b.parameters_numpy()["critics.weights.0"])


def test_cql_fast_path_is_not_the_fallback(monkeypatch):
    """make_agent sends cql with a non-faithful path to FastSACAgent, and its update is the fused
    one, not SACAgent.update."""
    from impls.torch_impl.deep import sac

    data = prepare(dataset(), cfg_for("fused"))
    agent = make_agent("cql", cfg_for("fused"), data, 2, 10)
    assert isinstance(agent, sac.FastSACAgent)

    def refuse(*args, **kw):
        raise AssertionError("fell back to SACAgent.update")

    monkeypatch.setattr(sac.SACAgent, "update", refuse)
    logs = agent.train_steps(2, 1)
    assert np.isfinite(logs[-1][1]["reg1_loss"])
