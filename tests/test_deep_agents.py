"""The deep agents (issue: CVP-SAC, CVP-TD3 and the Table 1 baselines): every algorithm trains,
CORL's initialisation and actor distribution, RP semantics, overrides, kill -9 and exact resume,
the divergence stop, and one source of truth for Alg. 2's loss."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from impls.common import deep_configs as dc
from impls.common.preprocess import episode_returns, prepare
from impls.common.training import TrainingDiverged, train
from impls.data.offline import OfflineDataset
from impls.torch_impl.deep import regularisers
from impls.torch_impl.deep.agents import make_agent
from impls.torch_impl.deep.networks import StackedCritics, TanhGaussianActor

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"actor_hidden": (32, 32), "critic_hidden": (32, 32), "batch_size": 32}
SMALL_IQL_BC = {"hidden": (32, 32), "batch_size": 32}


def tiny_dataset(n: int = 200, seed: int = 0, env: bool = True) -> OfflineDataset:
    """Random maze-shaped transitions (2-d states and actions), evaluated in the maze env."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 3, (n, 2))
    a = rng.uniform(-1, 1, (n, 2))
    s2 = s + a
    r = ((s2[:, 0] > 2) & (s2[:, 0] < 3) & (s2[:, 1] > 0) & (s2[:, 1] < 1)).astype(float)
    return OfflineDataset(s, a, r, s2, r.copy(), np.zeros(n), env_id="cvp/ContinuousMaze-v0" if env else None,
                          name="tiny")


def small_cfg(algorithm: str, **extra):
    cfg = dc.algorithm_config(algorithm)
    fields = set(cfg.__dataclass_fields__)
    return dc.apply_overrides(cfg, {k: v for k, v in {**SMALL, **SMALL_IQL_BC, **extra}.items() if k in fields})


def run_cfg(**kw):
    return dc.apply_overrides(dc.RunConfig(), {"steps": 40, "log_every": 10, "eval_every": 40, "eval_episodes": 1,
                                               "checkpoint_every": 20, "progress": False, **kw})


@pytest.mark.parametrize("algorithm", sorted(dc.ALGORITHMS))
def test_every_algorithm_trains_and_evaluates(algorithm, tmp_path):
    res = train(algorithm, small_cfg(algorithm), run_cfg(), tiny_dataset(), tmp_path, echo=lambda m: None)
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    train_lines = [x for x in lines if x["kind"] == "train"]
    assert [x["step"] for x in train_lines] == [10, 20, 30, 40]
    assert all(math.isfinite(v) for x in train_lines for k, v in x.items() if k.startswith("train/"))
    assert [x["step"] for x in lines if x["kind"] == "eval"] == [40]
    assert res.evals[-1]["length_mean"] >= 1
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "result.json").exists()


def test_critic_init_is_corls_orthogonal():
    torch.manual_seed(0)
    critics = StackedCritics(17, 6, (256, 256, 256), init="corl_orthogonal")
    for c in range(2):
        W1 = critics.weights[1][c].detach().double()          # a hidden 256 x 256 layer
        assert torch.allclose(W1.T @ W1, 2.0 * torch.eye(256, dtype=torch.float64), atol=1e-4)  # gain √2
        W_last = critics.weights[-1][c].detach().double()      # (256, 1): orthogonal with gain 1e-2
        assert abs(float(W_last.norm()) - 1e-2) < 1e-6
        assert all(float(b[c].detach().abs().max()) == 0.0 for b in critics.biases)
    assert not torch.equal(critics.weights[0][0], critics.weights[0][1])    # two independent critics


def test_actor_init_is_what_corls_code_applies():
    """CORL's actor ignores orthogonal_init: default nn.Linear hidden layers (U(±1/√fan_in) weights,
    non-zero biases), last layer xavier_uniform with gain 1e-2 and zero bias."""
    torch.manual_seed(0)
    actor = TanhGaussianActor(17, 6, (256, 256, 256))
    linears = [m for m in actor.base if isinstance(m, torch.nn.Linear)]
    hidden = linears[1]
    assert float(hidden.weight.detach().abs().max()) <= 1 / math.sqrt(256) + 1e-7
    assert float(hidden.bias.detach().abs().max()) > 0
    W = hidden.weight.detach().double()
    assert not torch.allclose(W @ W.T, 2.0 * torch.eye(256, dtype=torch.float64), atol=0.5)   # not orthogonal
    last = linears[-1]
    bound = 1e-2 * math.sqrt(6.0 / (256 + 12))
    w_max = float(last.weight.detach().abs().max())
    assert 0.5 * bound < w_max <= bound + 1e-8
    assert float(last.bias.detach().abs().max()) == 0.0
    assert float(actor.log_std_multiplier) == 1.0 and float(actor.log_std_offset) == -1.0


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    """Our explicit log π equals CORL's TransformedDistribution(Normal, TanhTransform) log_prob."""
    from torch.distributions import Normal, TanhTransform, TransformedDistribution

    torch.manual_seed(1)
    actor = TanhGaussianActor(5, 3, (16, 16))
    with torch.no_grad():
        for p in actor.base.parameters():
            p.mul_(3.0)                                    # a spread of means and stds (no float32
                                                           # cancellation in u - mean, which torch recomputes)
    obs, eps = torch.randn(64, 5), torch.randn(64, 3)
    a, logp = actor.sample(obs, eps)
    mean, log_std = actor.mean_log_std(obs)
    u = mean + log_std.exp() * eps
    dist = TransformedDistribution(Normal(mean, log_std.exp()), TanhTransform(cache_size=1))
    tanh_u = dist.transforms[0](u)                         # caches u, as CORL's rsample does
    ref = dist.log_prob(tanh_u).sum(-1)
    assert torch.allclose(a, tanh_u)
    assert torch.allclose(logp, ref, rtol=1e-4, atol=1e-3)


def test_rp_matches_reference_reward_preprocessing():
    """μ_Q = "rp": rewards shifted by min_D r and μ_Q = 0, as reference.priors.reward_preprocessing."""
    from reference.mdp import TabularDataset
    from reference.priors import reward_preprocessing

    data = tiny_dataset()
    rng = np.random.default_rng(3)
    data = OfflineDataset(data.observations, data.actions, rng.normal(-2, 1, len(data)), data.next_observations,
                          data.terminals, data.timeouts)
    prepared = prepare(data, dc.apply_overrides(dc.algorithm_config("cvp_sac"), {"mu_q": "rp"}))
    tab = TabularDataset(n_states=1, n_actions=1, states=(0,) * len(data), actions=(0,) * len(data),
                         rewards=tuple(float(r) for r in data.rewards), next_states=(0,) * len(data),
                         terminals=(False,) * len(data))
    shifted, r_min = reward_preprocessing(tab)
    assert prepared.mu_q == 0.0
    assert prepared.reward_shift == pytest.approx(r_min, abs=1e-6)
    np.testing.assert_allclose(prepared.rewards, np.asarray(shifted.rewards), atol=1e-5)


def test_corl_reward_normalisation_uses_episode_return_range():
    r = np.array([1.0, 2.0, 3.0, 10.0, 0.0])
    term = np.array([0, 0, 1, 0, 0.0])
    timeout = np.array([0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(episode_returns(r, term, timeout), [6.0, 10.0])
    n = len(r)
    d = OfflineDataset(np.zeros((n, 2)), np.zeros((n, 1)), r, np.zeros((n, 2)), term, timeout)
    p = prepare(d, dc.apply_overrides(dc.algorithm_config("cql"), {"reward_normalization": "corl"}))
    np.testing.assert_allclose(p.rewards, r * 1000.0 / 4.0, rtol=1e-6)


def test_evaluation_normalises_states_with_dataset_statistics():
    data = tiny_dataset()
    agent = make_agent("cvp_sac", small_cfg("cvp_sac"), prepare(data, small_cfg("cvp_sac")), 0, 10)
    raw = np.array([[1.0, 2.0], [0.5, 0.1]])
    mean = data.observations.astype(np.float64).mean(0)
    std = data.observations.astype(np.float64).std(0) + 1e-3
    with torch.no_grad():
        expected = agent.actor.deterministic(torch.as_tensor((raw - mean) / std, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(agent.act(raw), expected, atol=1e-6)


def test_unknown_override_is_rejected_with_valid_keys():
    from impls.train import build_configs

    with pytest.raises(ValueError, match=r"unknown setting.*alpah.*Did you mean alpha\?.*Valid algorithm keys"):
        build_configs("cvp_sac", {}, {"alpah": "1e-3"})
    with pytest.raises(ValueError, match=r"unknown setting.*'size'.*cvp-train --data-size N"):
        build_configs("cvp_sac", {}, {"size": "5000"})     # a dataset option, not a setting: say where it goes
    with pytest.raises(ValueError, match="fixes regulariser"):
        build_configs("sac", {}, {"regulariser": "cvp"})
    with pytest.raises(ValueError, match="alpha_optimizer must be one of"):
        build_configs("cvp_sac", {}, {"alpha_optimizer": "rmsprop"})
    algo, run = build_configs("cvp_sac", {"alpha": 5e-3, "mu_q": "RP"}, {"steps": "100", "alpha": "1e-3"})
    assert algo.alpha == 1e-3 and algo.mu_q == "rp" and run.steps == 100


def _cli(args, out, **kw):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "impls.train", *args, "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_kill_minus_nine_then_resume_gives_the_uninterrupted_parameters(tmp_path):
    data_path = tmp_path / "tiny.npz"
    d = tiny_dataset(env=False)
    np.savez(data_path, **d.arrays())
    args = ["cvp_sac", "--dataset", str(data_path), "--set", "steps=1500", "checkpoint_every=100", "log_every=50",
            "progress=false", "actor_hidden=[32,32]", "critic_hidden=[32,32]", "batch_size=32", "num_threads=1"]
    ref = _cli(args, tmp_path / "uninterrupted")
    assert ref.wait(timeout=600) == 0, ref.stderr.read()

    killed_at = None
    for attempt in range(3):                  # the kill must land mid-run; retry if the run outran it
        out = tmp_path / f"killed{attempt}"
        proc = _cli(args, out)
        while proc.poll() is None and not (out / "checkpoint.pt").exists():
            time.sleep(0.005)
        time.sleep(0.05 * attempt)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            ck = torch.load(out / "checkpoint.pt", weights_only=False)
            if ck["step"] < 1500 and not (out / "result.json").exists():
                killed_at = int(ck["step"])
                break
    assert killed_at is not None, "could not interrupt the run before it finished"
    resumed = _cli(args, out)
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert f"resuming cvp_sac from step {killed_at}" in resumed.stderr.read()

    a = torch.load(tmp_path / "uninterrupted" / "checkpoint.pt", weights_only=False)["agent"]
    b = torch.load(out / "checkpoint.pt", weights_only=False)["agent"]
    for name in ("actor", "critics", "target_critics"):
        for k in a[name]:
            assert torch.equal(a[name][k], b[name][k]), f"{name}.{k} differs after resume"
    assert torch.equal(a["log_alpha"]["value"], b["log_alpha"]["value"])
    ma = (tmp_path / "uninterrupted" / "metrics.jsonl").read_text()
    mb = (out / "metrics.jsonl").read_text()
    assert ma == mb                            # the same metric lines, none duplicated


@pytest.mark.parametrize("algorithm", sorted(a for a in dc.ALGORITHMS if dc.family_of(a) == "td3"))
def test_td3_logged_every_update_reports_no_nan_before_its_first_actor_step(algorithm, tmp_path):
    """TD3's actor first steps at update policy_freq (CORL); logged at update 1, its actor loss is the
    loss at the initial weights, -mean Q1(s, pi(s)) (TD3+BC: with its BC term), not a NaN that the
    divergence check would stop the run for."""
    res = train(algorithm, small_cfg(algorithm), run_cfg(steps=4, log_every=1, checkpoint_every=4, eval_every=4,
                                                         eval_episodes=0), tiny_dataset(), tmp_path,
                echo=lambda m: None)
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    losses = [x["train/actor_loss"] for x in lines if x["kind"] == "train"]
    assert len(losses) == 4 and all(math.isfinite(v) for v in losses)
    assert res.agent is not None


def test_divergence_stop_on_q_bound_and_on_nan(tmp_path):
    cfg = small_cfg("sac")
    with pytest.raises(TrainingDiverged, match=r"exceeds the bound"):
        train("sac", cfg, run_cfg(divergence_q_factor=1e-12), tiny_dataset(), tmp_path / "bound",
              echo=lambda m: None)
    rec = json.loads((tmp_path / "bound" / "divergence.json").read_text())
    assert rec["step"] == 10 and "q1_mean" in rec["last_diagnostics"]
    assert json.loads((tmp_path / "bound" / "metrics.jsonl").read_text().splitlines()[-1])["kind"] == "divergence"
    assert not (tmp_path / "bound" / "result.json").exists()

    blowup = dc.apply_overrides(cfg, {"critic_lr": 1e12})
    with pytest.raises(TrainingDiverged):
        train("sac", blowup, run_cfg(steps=200), tiny_dataset(), tmp_path / "nan", echo=lambda m: None)

    d = tmp_path / "tiny.npz"
    np.savez(d, **tiny_dataset(env=False).arrays())
    proc = _cli(["sac", "--dataset", str(d), "--set", "steps=20", "log_every=10", "divergence_q_factor=1e-12",
                 "progress=false", "actor_hidden=[16]", "critic_hidden=[16]", "batch_size=16"], tmp_path / "cli")
    assert proc.wait(timeout=300) == 3
    assert "diverged at step 10" in proc.stderr.read()


def test_run_directory_with_other_settings_is_refused(tmp_path):
    train("bc", small_cfg("bc"), run_cfg(steps=20), tiny_dataset(), tmp_path, echo=lambda m: None)
    with pytest.raises(ValueError, match="other settings"):
        train("bc", small_cfg("bc"), run_cfg(steps=20, seed=1), tiny_dataset(), tmp_path, echo=lambda m: None)


def test_trainer_and_contract_share_one_alg2_loss(monkeypatch):
    """The CVP-SAC trainer and the torch contract's alg2_critic_loss call the same function: a
    changed loss reaches both, and the contract then disagrees with the reference (clause alg:2)."""
    from impls.torch_impl import IMPLEMENTATION as torch_impl
    from reference.impl import IMPLEMENTATION as ref_impl

    rng = np.random.default_rng(0)
    n_s, n_a, B, n = 4, 3, 5, 2
    q = rng.normal(size=(n_s, n_a))
    s, a, s2, a2 = (rng.integers(0, k, B) for k in (n_s, n_a, n_s, n_a))
    r, term = rng.normal(size=B), rng.random(B) < 0.3
    sp, ap = rng.integers(0, n_s, 2 * B * n), rng.integers(0, n_a, 2 * B * n)
    kw = dict(n_samples=n, gamma=0.9, alpha=0.7, mu_q=-1.0)
    args = (q, s, a, r, s2, term, a2, sp, ap)
    l_ref, g_ref = ref_impl.alg2_critic_loss(*args, **kw)
    l_t, g_t = torch_impl.alg2_critic_loss(*args, **kw)
    assert l_t == pytest.approx(l_ref, rel=1e-12) and np.allclose(g_t, g_ref, atol=1e-12)

    calls = []
    original = regularisers.cvp_critic_loss

    def doubled_normaliser(*a_, **k_):         # a plausible bug: α / (2|B| n)
        calls.append(1)
        bellman, prior = original(*a_, **k_)
        return bellman, prior / 2

    monkeypatch.setattr(regularisers, "cvp_critic_loss", doubled_normaliser)
    l_bad, _ = torch_impl.alg2_critic_loss(*args, **kw)
    assert abs(l_bad - l_ref) > 1e-6
    data = tiny_dataset()
    agent = make_agent("cvp_sac", small_cfg("cvp_sac"), prepare(data, small_cfg("cvp_sac")), 0, 10)
    before = len(calls)
    agent.train_steps(2, 1)
    assert len(calls) - before == 2             # the trainer called the patched function each update


def test_changing_the_trainers_loss_breaks_clause_alg2(tmp_path):
    """The spec suite's alg:2 tests on --impl torch fail when the trainer's loss function is changed."""
    plugin = tmp_path / "break_alg2.py"
    plugin.write_text(
        "from impls.torch_impl.deep import regularisers\n"
        "_orig = regularisers.cvp_critic_loss\n"
        "def _bad(*a, **k):\n"
        "    b, p = _orig(*a, **k)\n"
        "    return b, 2 * p\n"
        "regularisers.cvp_critic_loss = _bad\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "pytest", "spec_tests/test_losses.py", "-q", "--impl", "torch", "-m", "clause",
           "-k", "test_alg2_loss_and_gradient", "--hypothesis-profile", "ci", "-p", "no:cacheprovider"]
    ok = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    broken = subprocess.run([*cmd, "-p", "break_alg2"], cwd=ROOT, env=env, capture_output=True, text=True,
                            check=False)
    assert ok.returncode == 0, ok.stdout[-2000:]
    assert broken.returncode == 1 and "failed" in broken.stdout, broken.stdout[-2000:]


def test_task_configs_load_and_cvp_values_are_table4s():
    """Every shipped per-task YAML is valid for its algorithm; CVP-SAC's α and μ_Q equal Table 4 (the
    paper's table as extracted into reports/paper/, read independently here)."""
    import csv

    import yaml

    from impls.train import build_configs

    config_dir = ROOT / "impls/experiments/configs/deep"
    files = sorted(config_dir.glob("*/*.yaml"))
    assert len(files) == 6 * 15
    for f in files:
        build_configs(f.parent.name, yaml.safe_load(f.read_text()) or {}, {})
    with open(ROOT / "reports/paper/table4_cvp_hyperparameters.csv") as fh:
        table4 = list(csv.DictReader(fh))
    assert len(table4) == 15
    for row in table4:
        algo, _ = build_configs("cvp_sac", yaml.safe_load((config_dir / "cvp_sac" / f"{row['Task']}.yaml").read_text()), {})
        assert algo.alpha == float(row["alpha"])
        assert algo.mu_q == ("rp" if row["mu_Q"] == "RP" else float(row["mu_Q"]))


def test_a_finished_run_extends_to_the_same_state_as_a_longer_run(tmp_path):
    """Rerunning with more steps continues from the checkpoint: 20 then 40 updates = 40 updates."""
    cfg = small_cfg("cvp_sac")
    train("cvp_sac", cfg, run_cfg(steps=20, eval_every=20), tiny_dataset(), tmp_path / "ext", echo=lambda m: None)
    res = train("cvp_sac", cfg, run_cfg(steps=40, eval_every=20), tiny_dataset(), tmp_path / "ext", echo=lambda m: None)
    assert res.resumed_from == 20
    train("cvp_sac", cfg, run_cfg(steps=40, eval_every=20), tiny_dataset(), tmp_path / "direct", echo=lambda m: None)
    a = torch.load(tmp_path / "ext" / "checkpoint.pt", weights_only=False)["agent"]
    b = torch.load(tmp_path / "direct" / "checkpoint.pt", weights_only=False)["agent"]
    for name in ("actor", "critics", "target_critics"):
        assert all(torch.equal(a[name][k], b[name][k]) for k in a[name])
    assert (tmp_path / "ext" / "metrics.jsonl").read_text() == (tmp_path / "direct" / "metrics.jsonl").read_text()
