"""The jax CVP-SAC / naive SAC (issue 8): one-update equivalence with the torch agent in float64
(same weights, batch and noise), learning curves of both over 2,000 updates within seed noise,
the framework-free CORL init, vmap over seeds, the training loop's ``--framework jax`` with
checkpoints and exact resume, and one source of truth for the jax contract's Alg. 2 loss."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

from impls.common import deep_configs as dc  # noqa: E402
from impls.common.preprocess import prepare  # noqa: E402
from impls.common.sac_init import sac_initial_parameters  # noqa: E402
from impls.common.training import train  # noqa: E402
from impls.data.offline import OfflineDataset  # noqa: E402
from impls.jax_impl.deep import regularisers as jax_regularisers  # noqa: E402
from impls.jax_impl.deep.agents import make_agent as make_jax_agent  # noqa: E402
from impls.jax_impl.deep.sac import JaxSACAgent, SeedBatch  # noqa: E402
from impls.torch_impl.deep.agents import make_agent as make_torch_agent  # noqa: E402


def random_dataset(n=300, obs_dim=5, action_dim=3, seed=0, env_id=None) -> OfflineDataset:
    """Transitions with a smooth reward and some terminals (shapes other than 2 x 2, so a transposed
    weight or a swapped axis cannot pass)."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, obs_dim))
    a = rng.uniform(-1, 1, (n, action_dim))
    s2 = s + 0.1 * rng.normal(size=(n, obs_dim))
    s2[:, :action_dim] += 0.3 * a
    r = np.tanh(s2[:, 0]) + 0.1 * a.sum(1)
    term = (rng.uniform(size=n) < 0.05).astype(float)
    return OfflineDataset(s, a, r, s2, term, np.zeros(n), env_id=env_id, name="random")


def cfg_for(algorithm, **extra):
    cfg = dc.algorithm_config(algorithm)
    return dc.apply_overrides(cfg, {"actor_hidden": (32, 32, 32), "critic_hidden": (32, 32, 32),
                                    "batch_size": 16, "n_samples": 4, **extra})


def torch_agent_float64(algorithm, cfg, data, seed):
    """The torch agent with every parameter and optimiser state in float64."""
    agent = make_torch_agent(algorithm, cfg, data, seed, 10)
    for m in (agent.actor, agent.critics, agent.target_critics):
        m.double()
    agent.log_ent_coef.data = agent.log_ent_coef.data.double()
    return agent


def _batch_and_noise(data, cfg, rng):
    idx = rng.integers(0, len(data), cfg.batch_size)
    batch = {k: getattr(data, k)[idx].astype(np.float64)
             for k in ("observations", "actions", "rewards", "next_observations", "terminals")}
    B, d_a = cfg.batch_size, data.actions.shape[1]
    noise = {"pi": rng.normal(size=(B, d_a)), "next": rng.normal(size=(B, d_a))}
    if cfg.regulariser == "cvp":
        noise["pseudo"] = rng.normal(size=(2 * B, cfg.n_samples, d_a))
    return batch, noise


@pytest.mark.parametrize("algorithm,extra", [
    ("cvp_sac", {"alpha": 0.5, "mu_q": 1.5}),                      # a prior term that moves the critics
    ("cvp_sac", {"alpha": 0.1, "mu_q": "rp", "bellman_reduction": "sum", "alpha_optimizer": "sgd",
                 "pseudo_next_eval": "state", "backup_entropy": True}),
    ("sac", {}),
])
def test_updates_equal_torch_in_float64(algorithm, extra):
    """From the torch agent's weights, on the same batches and noise, three full updates (α, actor,
    critics, targets; Adam moments carried over) give the same parameters and diagnostics."""
    cfg = cfg_for(algorithm, **extra)
    data = prepare(random_dataset(), cfg)
    t_agent = torch_agent_float64(algorithm, cfg, data, seed=3)
    j_agent = make_jax_agent(algorithm, cfg, data, 3, 10, initial_params=t_agent.parameters_numpy(),
                             dtype=np.float64)
    rng = np.random.default_rng(7)
    for _ in range(3):
        batch, noise = _batch_and_noise(data, cfg, rng)
        t_agent.step += 1
        t_diag = t_agent.update({k: torch.as_tensor(v) for k, v in batch.items()},
                                {k: torch.as_tensor(v) for k, v in noise.items()})
        j_diag = j_agent.update(batch, noise)
        assert set(t_diag) == set(j_diag)
        for k, v in t_diag.items():
            assert j_diag[k] == pytest.approx(float(v), rel=1e-9, abs=1e-11), k
    t_params, j_params = t_agent.parameters_numpy(), j_agent.parameters_numpy()
    assert set(t_params) == set(j_params)
    for k, v in t_params.items():
        assert v.dtype == np.float64
        moved = np.abs(v - torch_agent_float64(algorithm, cfg, data, 3).parameters_numpy()[k]).max()
        np.testing.assert_allclose(j_params[k], v, rtol=1e-9, atol=1e-12 + 1e-7 * moved, err_msg=k)
    assert float(j_agent.state["log_alpha"]) == pytest.approx(float(t_agent.log_ent_coef.detach()), rel=1e-9, abs=1e-14)


def test_equivalence_check_detects_a_wrong_prior_weight():
    """The float64 check is sharp: the same comparison with α off by 1% fails."""
    cfg = cfg_for("cvp_sac", alpha=0.5, mu_q=1.5)
    data = prepare(random_dataset(), cfg)
    t_agent = torch_agent_float64("cvp_sac", cfg, data, seed=3)
    wrong = dc.apply_overrides(cfg, {"alpha": 0.505})
    j_agent = JaxSACAgent(wrong, data, 3, initial_params=t_agent.parameters_numpy(), dtype=np.float64)
    batch, noise = _batch_and_noise(data, cfg, np.random.default_rng(7))
    t_agent.step += 1
    t_agent.update({k: torch.as_tensor(v) for k, v in batch.items()}, {k: torch.as_tensor(v) for k, v in noise.items()})
    j_agent.update(batch, noise)
    k = "critics.weights.0"
    assert not np.allclose(j_agent.parameters_numpy()[k], t_agent.parameters_numpy()[k], rtol=1e-9, atol=1e-12)


def _curves(framework, cfg, dataset, seeds, steps, log_every):
    data = prepare(dataset, cfg)
    out = []
    for seed in seeds:
        if framework == "torch":
            agent = make_torch_agent("cvp_sac", cfg, data, seed, steps)
        else:
            agent = make_jax_agent("cvp_sac", cfg, data, seed, steps)
        logs = agent.train_steps(steps, log_every)
        out.append({k: np.array([d[k] for _, d in logs]) for k in logs[0][1]})
    return {k: np.stack([o[k] for o in out]) for k in out[0]}            # (seeds, log points)


CURVE_CFG = dict(alpha=0.05, mu_q=0.0, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3)
CURVE_KEYS = ("q1_mean", "q2_mean", "target_q_mean", "qf1_loss", "reg1_loss", "q_pseudo_mean",
              "entropy_coef", "log_pi", "policy_loss")
STEPS, EVERY, SEEDS = 2000, 250, (0, 1, 2)


def curve_disagreements(t: dict, j: dict) -> list[str]:
    """Diagnostics whose seed means differ, at some logged point after the first, by more than
    4 standard errors of the difference plus 2% of the diagnostic's scale."""
    bad = []
    for k in CURVE_KEYS:
        assert t[k].shape == j[k].shape == (len(SEEDS), STEPS // EVERY)
        se = np.sqrt(t[k].var(0, ddof=1) / len(SEEDS) + j[k].var(0, ddof=1) / len(SEEDS))
        scale = np.abs(np.concatenate([t[k], j[k]])).mean()
        gap = np.abs(t[k].mean(0) - j[k].mean(0))
        if np.any(gap[1:] > 4 * se[1:] + 0.02 * scale):
            bad.append(k)
    return bad


@pytest.fixture(scope="module")
def torch_curves():
    torch.set_num_threads(1)
    return _curves("torch", cfg_for("cvp_sac", **CURVE_CFG), random_dataset(n=500, seed=1), SEEDS, STEPS, EVERY)


def test_learning_curves_match_torch_within_seed_noise(torch_curves):
    """2,000 updates of each framework (3 seeds each, own random streams) on the same small
    dataset: the Appendix H diagnostics' curves agree within seed noise (curve_disagreements)."""
    j = _curves("jax", cfg_for("cvp_sac", **CURVE_CFG), random_dataset(n=500, seed=1), SEEDS, STEPS, EVERY)
    assert curve_disagreements(torch_curves, j) == []
    # the runs learned something: Q moved from its near-zero init to the data's value scale
    for c in (torch_curves, j):
        assert np.abs(c["q1_mean"][:, -1]).mean() > 0.5


def test_learning_curve_check_detects_a_wrong_prior_weight(torch_curves):
    """The curve check is not vacuous: a jax run with α = 1 instead of 0.05 is told apart."""
    wrong = cfg_for("cvp_sac", **{**CURVE_CFG, "alpha": 1.0})
    j = _curves("jax", wrong, random_dataset(n=500, seed=1), SEEDS, STEPS, EVERY)
    assert len(curve_disagreements(torch_curves, j)) >= 2


def test_framework_free_init_is_corls():
    cfg = dc.algorithm_config("cvp_sac")
    p = sac_initial_parameters(17, 6, cfg, seed=0)
    for c in range(2):
        W1 = p["critics.weights.1"][c].astype(np.float64)
        np.testing.assert_allclose(W1.T @ W1, 2.0 * np.eye(256), atol=1e-4)          # orthogonal, gain √2
        assert abs(np.linalg.norm(p["critics.weights.3"][c]) - 1e-2) < 1e-6
    assert all(not p[f"critics.biases.{l}"].any() for l in range(4))
    assert not np.allclose(p["critics.weights.0"][0], p["critics.weights.0"][1])
    hidden = p["actor.base.2.weight"]
    assert np.abs(hidden).max() <= 1 / math.sqrt(256) + 1e-7 and np.abs(p["actor.base.2.bias"]).max() > 0
    bound = 1e-2 * math.sqrt(6.0 / (256 + 12))
    assert 0.5 * bound < np.abs(p["actor.base.6.weight"]).max() <= bound + 1e-8
    assert not p["actor.base.6.bias"].any()
    np.testing.assert_array_equal(p["target_critics.weights.2"], p["critics.weights.2"])
    # the same names and shapes as the torch agent's parameters
    t_agent = make_torch_agent("cvp_sac", cfg, prepare(random_dataset(obs_dim=17, action_dim=6), cfg), 0, 10)
    t_params = t_agent.parameters_numpy()
    assert {k: v.shape for k, v in t_params.items()} == {k: v.shape for k, v in p.items()}


def test_training_state_stays_float32():
    cfg = cfg_for("cvp_sac")
    agent = JaxSACAgent(cfg, prepare(random_dataset(), cfg), 0)
    agent.train_steps(5, 5)
    dtypes = {str(x.dtype) for x in jax.tree_util.tree_leaves(agent.state) if x.dtype.kind == "f"}
    assert dtypes == {"float32"}


def test_vmap_over_seeds_equals_single_seed_runs():
    cfg = cfg_for("cvp_sac", alpha=0.5)
    data = prepare(random_dataset(), cfg)
    batch = SeedBatch(cfg, data, seeds=[0, 4], dtype=np.float64)
    diags = batch.train_steps(20)
    assert diags["q1_mean"].shape == (2,)
    for i, seed in enumerate((0, 4)):
        single = JaxSACAgent(cfg, data, seed, dtype=np.float64)
        logs = single.train_steps(20, 10)
        assert logs[-1][1]["qf1_loss"] == pytest.approx(float(diags["qf1_loss"][i]), rel=1e-9)
        for k, v in single.parameters_numpy().items():
            np.testing.assert_allclose(batch.agent(i).parameters_numpy()[k], v, rtol=1e-9, atol=1e-12)
    assert diags["qf1_loss"][0] != diags["qf1_loss"][1]


def test_chunking_does_not_change_a_run():
    """Random numbers depend on the step number only: 7 + 13 updates equal 20 in one call."""
    cfg = cfg_for("cvp_sac", alpha=0.5)
    data = prepare(random_dataset(), cfg)
    a, b = JaxSACAgent(cfg, data, 1), JaxSACAgent(cfg, data, 1)
    a.train_steps(20, 20)
    b.train_steps(7, 20)
    b.train_steps(13, 20)
    for k, v in a.parameters_numpy().items():
        np.testing.assert_allclose(b.parameters_numpy()[k], v, rtol=1e-6, atol=1e-7)


def test_training_loop_with_framework_jax_resumes_exactly(tmp_path):
    """``--framework jax`` through the one training loop: metrics, evaluation, checkpoint; a run
    stopped at its checkpoint and resumed ends where the uninterrupted run ends."""
    cfg = cfg_for("cvp_sac", alpha=0.5)
    dataset = random_dataset()

    def run(out, steps):
        rc = dc.apply_overrides(dc.RunConfig(), {"steps": steps, "log_every": 10, "eval_every": 1000,
                                                 "eval_episodes": 0, "checkpoint_every": 20, "progress": False,
                                                 "framework": "jax"})
        return train("cvp_sac", cfg, rc, dataset, out, echo=lambda m: None)

    full = run(tmp_path / "full", 40)
    assert full.steps == 40
    lines = [json.loads(x) for x in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines if x["kind"] == "train"] == [10, 20, 30, 40]
    assert all(math.isfinite(v) for x in lines for k, v in x.items() if k.startswith("train/"))
    cfg_json = json.loads((tmp_path / "full" / "config.json").read_text())
    assert cfg_json["framework"] == "jax"

    # the same run interrupted after its step-20 checkpoint: a 20-step run has another fingerprint,
    # so emulate the crash by copying the full run's step-20 state (written by a 40-step run) instead
    part = tmp_path / "part"
    rc40 = dc.apply_overrides(dc.RunConfig(), {"steps": 40, "log_every": 10, "eval_every": 1000,
                                               "eval_episodes": 0, "checkpoint_every": 20, "progress": False,
                                               "framework": "jax"})
    from impls.common import training

    class StopAt20(Exception):
        pass

    original = training._check_divergence

    def stop_after_checkpoint(diag, *a, **k):
        original(diag, *a, **k)
        if diag["step"] == 30:             # after the step-20 checkpoint, before the step-40 one
            raise StopAt20

    training._check_divergence = stop_after_checkpoint
    try:
        with pytest.raises(StopAt20):
            train("cvp_sac", cfg, rc40, dataset, part, echo=lambda m: None)
    finally:
        training._check_divergence = original
    resumed_msgs = []
    res = train("cvp_sac", cfg, rc40, dataset, part, echo=resumed_msgs.append)
    assert res.resumed_from == 20 and "resuming cvp_sac from step 20" in resumed_msgs[0]
    from impls.jax_impl.deep.agents import load_checkpoint  # the jax entry's container (pickle)

    ck_full = load_checkpoint(tmp_path / "full" / "checkpoint.pt")
    ck_part = load_checkpoint(part / "checkpoint.pt")
    for a, b in zip(ck_full["agent"]["leaves"], ck_part["agent"]["leaves"]):
        np.testing.assert_array_equal(a, b)
    full_lines = (tmp_path / "full" / "metrics.jsonl").read_text()
    assert (part / "metrics.jsonl").read_text() == full_lines


def test_jax_rejects_algorithms_it_does_not_implement():
    cfg = dc.algorithm_config("cql")
    with pytest.raises(ValueError, match=r"no jax implementation.*--framework torch"):
        make_jax_agent("cql", cfg, prepare(random_dataset(), cfg), 0, 10)


def test_jax_contract_alg2_loss_is_the_trainers(monkeypatch):
    """The jax contract's alg2_critic_loss computes with impls.jax_impl.deep.regularisers.cvp_critic_loss:
    swapping that function changes the contract's answer."""
    from impls.jax_impl import IMPLEMENTATION

    rng = np.random.default_rng(0)
    n_s, n_a, B, n = 4, 3, 5, 2
    q = rng.normal(size=(n_s, n_a))
    args = dict(states=rng.integers(0, n_s, B), actions=rng.integers(0, n_a, B), rewards=rng.normal(size=B),
                next_states=rng.integers(0, n_s, B), terminals=np.zeros(B, bool),
                next_actions=rng.integers(0, n_a, B), pseudo_states=rng.integers(0, n_s, 2 * B * n),
                pseudo_actions=rng.integers(0, n_a, 2 * B * n))
    kw = dict(n_samples=n, gamma=0.9, alpha=0.3, mu_q=0.7)
    loss, _ = IMPLEMENTATION.alg2_critic_loss(q, **args, **kw)
    # the closed form of Alg. 2 for a table
    s, a, s2, a2 = args["states"], args["actions"], args["next_states"], args["next_actions"]
    td = q[s, a] - args["rewards"] - 0.9 * q[s2, a2]
    dev = q[args["pseudo_states"], args["pseudo_actions"]] - 0.7
    assert loss == pytest.approx(td @ td + 0.3 / (B * n) * dev @ dev, rel=1e-12)

    def doubled(*a, **k):
        bellman, prior = original(*a, **k)
        return bellman, 2.0 * prior

    original = jax_regularisers.cvp_critic_loss
    monkeypatch.setattr(jax_regularisers, "cvp_critic_loss", doubled)
    jax.clear_caches()
    try:
        swapped, _ = IMPLEMENTATION.alg2_critic_loss(q, **args, **kw)
    finally:
        monkeypatch.undo()
        jax.clear_caches()
    assert swapped == pytest.approx(td @ td + 2 * 0.3 / (B * n) * dev @ dev, rel=1e-12)


def _rc(seed, steps=40, **extra):
    return dc.apply_overrides(dc.RunConfig(), {"steps": steps, "log_every": 10, "eval_every": 1000, "eval_episodes": 0,
                                               "checkpoint_every": 20, "progress": False, "framework": "jax",
                                               "seed": seed, **extra})


def test_seed_batch_training_writes_what_train_writes_per_seed(tmp_path):
    """training.train_seed_batch (vmap over seeds): each seed's directory gets the metrics and
    checkpoint that train() gives that seed alone (to float32 rounding: the batched products may
    sum in another order), and train() then finds the run finished -- one format for both."""
    from impls.common.training import train_seed_batch

    cfg = cfg_for("cvp_sac", alpha=0.5)
    dataset = random_dataset()
    seeds = [0, 3]
    outs = [tmp_path / f"batch{s}" for s in seeds]
    results = train_seed_batch("cvp_sac", cfg, [_rc(s) for s in seeds], dataset, outs, echo=lambda m: None)
    assert [r.steps for r in results] == [40, 40] and not any(r.diverged for r in results)
    for seed, out in zip(seeds, outs):
        single = train("cvp_sac", cfg, _rc(seed), dataset, tmp_path / f"single{seed}", echo=lambda m: None)
        got = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
        want = [json.loads(x) for x in (tmp_path / f"single{seed}" / "metrics.jsonl").read_text().splitlines()]
        assert [x["step"] for x in got] == [x["step"] for x in want] == [10, 20, 30, 40]
        for g, w in zip(got, want):
            for k, v in w.items():
                if k.startswith("train/"):
                    assert g[k] == pytest.approx(v, rel=1e-4, abs=1e-6), (seed, g["step"], k)
        for k, v in single.agent.parameters_numpy().items():
            np.testing.assert_allclose(results[seeds.index(seed)].agent.parameters_numpy()[k], v, rtol=1e-4, atol=1e-6)
        again = train("cvp_sac", cfg, _rc(seed), dataset, out, echo=lambda m: None)   # the batch's own directory
        assert again.resumed_from == 40
    assert json.loads((outs[0] / "config.json").read_text())["fingerprint"] != \
        json.loads((outs[1] / "config.json").read_text())["fingerprint"]


def test_seed_batch_resumes_and_records_divergence_per_seed(tmp_path):
    from impls.common import training

    cfg = cfg_for("cvp_sac", alpha=0.5)
    dataset = random_dataset()
    outs = [tmp_path / "a", tmp_path / "b"]
    training.train_seed_batch("cvp_sac", cfg, [_rc(s, steps=20) for s in (0, 1)], dataset, outs, echo=lambda m: None)
    # more updates continue from the step-20 checkpoints (the step count is not in the fingerprint)
    msgs = []
    res = training.train_seed_batch("cvp_sac", cfg, [_rc(s) for s in (0, 1)], dataset, outs, echo=msgs.append)
    assert res[0].resumed_from == 20 and "resuming cvp_sac seeds [0, 1] from step 20" in msgs[0]
    straight = training.train_seed_batch("cvp_sac", cfg, [_rc(s) for s in (0, 1)], dataset,
                                         [tmp_path / "c", tmp_path / "d"], echo=lambda m: None)
    for r, s in zip(res, straight):
        for k, v in s.agent.parameters_numpy().items():
            np.testing.assert_array_equal(r.agent.parameters_numpy()[k], v)
    # a bound no Q can stay under: every seed is recorded as diverged at its first log and stops there
    tiny = [_rc(s, divergence_q_factor=1e-9) for s in (0, 1)]
    res = training.train_seed_batch("cvp_sac", cfg, tiny, dataset, [tmp_path / "e", tmp_path / "f"],
                                    echo=lambda m: None)
    assert all(r.diverged for r in res)
    for out in (tmp_path / "e", tmp_path / "f"):
        assert json.loads((out / "divergence.json").read_text())["step"] == 10
        assert [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()] == [10, 10]
    with pytest.raises(ValueError, match="differ only in their seed"):
        training.train_seed_batch("cvp_sac", cfg, [_rc(0), _rc(1, steps=60)], dataset, outs)
    with pytest.raises(ValueError, match="no jax implementation"):
        training.train_seed_batch("cql", dc.algorithm_config("cql"), [_rc(0), _rc(1)], dataset, outs)
