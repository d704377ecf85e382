"""examples/minimal_cvp_sac.py (issue 37, item 3) is the project's CVP-SAC update: from the same
parameters, on the same batches and noise, three updates of the example and of
``impls.jax_impl.deep.sac.update`` (the trainers' jax update, a second implementation; float64)
give the same parameters, entropy coefficient and losses to ~1e-10, for both Bellman reductions;
the comparison is sharp (a 1% different prior weight fails it); the example's defaults are
SACConfig's; and its ``main`` runs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

from examples import minimal_cvp_sac as example  # noqa: E402
from impls.common import deep_configs as dc  # noqa: E402
from impls.common.sac_init import sac_initial_parameters  # noqa: E402
from impls.jax_impl.deep import sac as project  # noqa: E402  (importing impls.jax_impl turns on float64)

OBS_DIM, ACT_DIM, MU_Q = 5, 3, 1.5        # shapes other than 2 x 2, so a swapped axis cannot pass
LOSSES = ("qf1_loss", "qf2_loss", "reg1_loss", "reg2_loss", "policy_loss", "alpha_loss", "entropy_coef")


def settings(bellman_reduction, alpha=0.5):
    cfg = dc.apply_overrides(dc.algorithm_config("cvp_sac"), {
        "actor_hidden": (32, 32, 32), "critic_hidden": (32, 32, 32), "batch_size": 16, "n_samples": 4,
        "alpha": alpha, "mu_q": MU_Q, "bellman_reduction": bellman_reduction})
    hp = project.Hyper.from_config(cfg, OBS_DIM, ACT_DIM, MU_Q)
    # the defaults the example hard-codes (it states SACConfig's defaults, not every option)
    assert hp.regulariser == "cvp" and hp.use_automatic_entropy_tuning and hp.alpha_multiplier == 1.0
    assert not hp.backup_entropy and hp.target_update_period == 1 and hp.pseudo_next_eval == "next_state"
    assert hp.alpha_optimizer == "adam" and hp.max_action == 1.0 and not hp.full_batch
    ex = example.Config(gamma=hp.gamma, tau=hp.tau, actor_lr=hp.actor_lr, critic_lr=hp.critic_lr, ent_lr=hp.alpha_lr,
                        target_entropy=hp.target_entropy, prior_weight=hp.alpha, mu_q=hp.mu_q,
                        n_samples=hp.n_samples, bellman_reduction=hp.bellman_reduction,
                        log_std_min=hp.log_std_min, log_std_max=hp.log_std_max, batch_size=hp.batch_size)
    return cfg, hp, ex


def batches(n_updates, cfg, seed=7):
    """Random transitions (float64) with some terminals, and the update's noise."""
    rng = np.random.default_rng(seed)
    B, n = cfg.batch_size, cfg.n_samples
    for _ in range(n_updates):
        s = rng.normal(size=(B, OBS_DIM))
        a = rng.uniform(-1, 1, (B, ACT_DIM))
        batch = {"observations": s, "actions": a, "rewards": rng.normal(size=B),
                 "next_observations": s + 0.1 * rng.normal(size=(B, OBS_DIM)),
                 "terminals": (rng.uniform(size=B) < 0.2).astype(float)}
        noise = {"pi": rng.normal(size=(B, ACT_DIM)), "next": rng.normal(size=(B, ACT_DIM)),
                 "pseudo": rng.normal(size=(2 * B, n, ACT_DIM))}
        yield ({k: jax.numpy.asarray(v) for k, v in batch.items()}, {k: jax.numpy.asarray(v) for k, v in noise.items()})


example_update = jax.jit(example.update, static_argnames=("cfg",))


def run_both(bellman_reduction, example_alpha=None, n_updates=3):
    cfg, hp, ex = settings(bellman_reduction)
    if example_alpha is not None:
        ex = dataclasses.replace(ex, prior_weight=example_alpha)
    params = project.params_from_numpy(sac_initial_parameters(OBS_DIM, ACT_DIM, cfg, 3), jax.numpy.float64)
    p_state = project.init_state(params, hp, jax.random.PRNGKey(0))
    e_state = example.init_state(params, ex)                 # the example's own optimiser states
    steps = []
    for batch, noise in batches(n_updates, cfg):
        p_state, p_diag = project.update_jit(p_state, batch, noise, hp)
        e_state, e_diag = example_update(e_state, batch, noise, ex)
        steps.append((p_diag, e_diag))
    return p_state, e_state, steps


def _close(a, b, what):
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-10, atol=1e-10, err_msg=what)


@pytest.mark.parametrize("bellman_reduction", ["mean", "sum"])
def test_example_update_equals_the_projects(bellman_reduction):
    p_state, e_state, steps = run_both(bellman_reduction)
    for i, (p_diag, e_diag) in enumerate(steps):
        for k in LOSSES:
            _close(p_diag[k], e_diag[k], f"update {i + 1}: {k}")
        assert float(p_diag["reg1_loss"]) > 1e-3 * float(p_diag["qf1_loss"])   # the prior term matters here
    for part in ("actor", "critics", "target_critics"):
        leaves_p, tree_p = jax.tree_util.tree_flatten(p_state[part])
        leaves_e, tree_e = jax.tree_util.tree_flatten(e_state[part])
        assert tree_p == tree_e, part                        # the same pytree layout
        for j, (lp, le) in enumerate(zip(leaves_p, leaves_e)):
            assert le.dtype == np.float64 and lp.shape == le.shape
            _close(lp, le, f"{part} leaf {j}")
    _close(p_state["log_alpha"], e_state["log_ent_coef"], "log of the entropy coefficient")
    assert float(p_state["log_alpha"]) != 0.0                # it moved, so the comparison means something
    assert int(e_state["step"]) == int(p_state["step"]) == 3


def test_comparison_detects_a_wrong_prior_weight():
    """The same comparison with the example's α off by 1% fails, on the losses and on the critics'
    parameters after one update (Adam's first step is nearly sign(gradient), so this is the sharp part)."""
    p_state, e_state, steps = run_both("mean", example_alpha=0.505, n_updates=1)
    p_diag, e_diag = steps[0]
    assert not np.isclose(float(e_diag["reg1_loss"]), float(p_diag["reg1_loss"]), rtol=1e-10, atol=1e-10)
    for part in ("critics", "target_critics"):
        W_p, W_e = np.asarray(p_state[part]["W"][0]), np.asarray(e_state[part]["W"][0])
        assert not np.allclose(W_e, W_p, rtol=1e-10, atol=1e-10), part
    np.testing.assert_allclose(np.asarray(e_state["actor"]["W"][0]), np.asarray(p_state["actor"]["W"][0]),
                               rtol=1e-10, atol=1e-10)   # the prior weight reaches the critics only


def test_example_defaults_are_sacconfigs():
    cfg, ex = dc.SACConfig(), example.Config()
    assert (ex.gamma, ex.tau, ex.actor_lr, ex.critic_lr, ex.ent_lr) == (
        cfg.gamma, cfg.tau, cfg.actor_lr, cfg.critic_lr, cfg.alpha_lr)
    assert (ex.prior_weight, ex.mu_q, ex.n_samples, ex.bellman_reduction) == (
        cfg.alpha, cfg.mu_q, cfg.n_samples, cfg.bellman_reduction)
    assert (ex.log_std_min, ex.log_std_max, ex.batch_size, ex.hidden) == (
        cfg.log_std_min, cfg.log_std_max, cfg.batch_size, cfg.actor_hidden)
    assert ex.hidden == cfg.critic_hidden


def test_example_main_runs(capsys):
    state, logs = example.main(n_updates=20, log_every=10)
    assert int(state["step"]) == 20 and len(logs) == 2
    assert all(np.isfinite(v) for log in logs for v in log.values())
    assert "update   20" in capsys.readouterr().out


def test_example_imports_nothing_of_the_project():
    """A standalone statement of the algorithm: the standard library, numpy, jax and optax only."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(example.__file__).read_text())
    roots = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    roots |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert roots <= {"__future__", "math", "time", "dataclasses", "functools", "jax", "numpy", "optax"}, roots
