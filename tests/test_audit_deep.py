"""`cvp-audit --critic-loss`: a deep critic loss (torch or jax, the signature of
regularisers.cvp_critic_loss) audited on a tabular critic, with the shipped examples' verdicts,
pasteable counter-examples, and the wrapping checked against the reference directly."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reference import impl as reference_impl
from spec_tests import deep_variants
from spec_tests.deep_variants import critic_loss_variant
from spec_tests.tools import audit

ROOT = Path(__file__).resolve().parent.parent
LOSS_CLAUSES = ["alg:2", "claim:5", "eq:4", "eq:8"]
TORCH_LOSS = "impls.torch_impl.deep.regularisers:cvp_critic_loss"
JAX_LOSS = "impls.jax_impl.deep.regularisers:cvp_critic_loss"
VARIANTS = "examples.deep_variants.critic_losses"

#: the shipped critic losses and the clauses each must fail (none: conforms); examples/deep_variants
EXPECTED = {
    TORCH_LOSS: [],
    JAX_LOSS: [],
    f"{VARIANTS}:half_normaliser": [*LOSS_CLAUSES, "alg:2-target"],
    f"{VARIANTS}:prior_at_batch_actions": [*LOSS_CLAUSES, "alg:2-target"],
    # issue 36: only the "mean" reduction is wrong / only the (2, |B|) stack is wrong
    f"{VARIANTS}:mean_rescales_prior": [*LOSS_CLAUSES, "alg:2-target"],
    f"{VARIANTS}:batch_from_leading_axis": ["alg:2"],
    # correct rewrites: ‖x‖² by vector_norm (NaN second derivative at 0), a detached TD target
    f"{VARIANTS}:prior_by_vector_norm": [],
    f"{VARIANTS}:detached_target": [],
    # issue 36, item 3: float32-aware verdicts -- right up to float32 rounding, and wrong in any precision
    f"{VARIANTS}:in_float32": [],
    f"{VARIANTS}:half_normaliser_in_float32": [*LOSS_CLAUSES, "alg:2-target"],
}
#: the losses that compute in float32: judged at float32 tolerances, the report's first lines say so
FLOAT32 = {f"{VARIANTS}:in_float32", f"{VARIANTS}:half_normaliser_in_float32"}
#: conforms under the target-network reading only (the full-gradient reading's gradient is the semi-gradient)
TARGET_NETWORK_ONLY = {f"{VARIANTS}:detached_target": ["alg:2", "claim:5", "eq:8"]}
#: audited by cvp-audit itself (the CLI, one process each); the example variants share one suite run
BY_THE_CLI = [TORCH_LOSS, JAX_LOSS]
FAIL_ROW = r"^\| `([a-z]+:[0-9a-z-]+)` \|[^|]*\| \*\*FAIL\*\*"


def _problem(seed: int):
    rng = np.random.default_rng(seed)
    n_s, n_a, n = 4, 3, 7
    data = dict(states=rng.integers(0, n_s, n), actions=rng.integers(0, n_a, n), rewards=rng.normal(size=n),
                next_states=rng.integers(0, n_s, n), terminals=rng.random(n) < 0.3)
    p = rng.random((n_s, n_a)) * (rng.random((n_s, n_a)) < 0.7)
    return data, rng.integers(0, n_a, n_s), p / p.sum(), rng


@pytest.mark.parametrize("reduction", ["sum", "mean"])
@pytest.mark.parametrize("path", [TORCH_LOSS, JAX_LOSS, f"{VARIANTS}:prior_by_vector_norm"])
def test_the_trainers_losses_wrap_into_the_reference_contract(path, reduction):
    """Independent of the spec suite: the wrapped loss against the reference on random tables, under both
    Bellman reductions (the "mean" one called at α/|B|, scaled by |B|)."""
    impl, ref = critic_loss_variant(path, bellman_reduction=reduction), reference_impl.IMPLEMENTATION
    for seed in range(3 if reduction == "sum" else 1):            # "mean": the same code, another α and scale
        data, pi, p, rng = _problem(seed)
        args = [data[k] for k in ("states", "actions", "rewards", "next_states", "terminals")]
        q = impl.fit_tabular_q(*args, pi, p, gamma=0.8, alpha=0.7, mu_q=-0.2)
        np.testing.assert_allclose(q, ref.fit_tabular_q(*args, pi, p, gamma=0.8, alpha=0.7, mu_q=-0.2), atol=1e-10)
        table, n_samples = rng.normal(size=p.shape), 2
        sp = np.concatenate([data["states"], data["next_states"]]).repeat(n_samples)
        ap = rng.integers(0, p.shape[1], len(sp))
        got = impl.alg2_critic_loss(table, *args, pi[data["next_states"]], sp, ap, n_samples=n_samples, gamma=0.8,
                                    alpha=0.7, mu_q=-0.2)
        want = ref.alg2_critic_loss(table, *args, pi[data["next_states"]], sp, ap, n_samples=n_samples, gamma=0.8,
                                    alpha=0.7, mu_q=-0.2)
        assert got[0] == pytest.approx(want[0], rel=1e-12)
        np.testing.assert_allclose(got[1], want[1], atol=1e-12)


def test_mean_reduction_is_the_sum_loss_at_batch_times_alpha():
    """The relation the "mean" reading rests on, by hand: (1/|B|) Σ δ² + α/(|B|n) Σ d² at α/|B|, times |B|,
    is Σ δ² + α/(|B|n) Σ d² at α; so "mean" at α is Eq. 8 at 2|B|α (eq8_alpha, the agent audit's α_ref)."""
    import torch

    from impls.torch_impl.deep import regularisers

    rng = np.random.default_rng(3)
    batch, n, alpha, mu = 5, 2, 0.3, -0.4
    q, y, qp = rng.normal(size=batch), rng.normal(size=batch), rng.normal(size=2 * batch * n)
    by_hand = ((q - y) ** 2).sum() + alpha / (batch * n) * ((qp - mu) ** 2).sum()
    b, pr = regularisers.cvp_critic_loss(*(torch.as_tensor(x) for x in (q, y, qp)), alpha=alpha / batch, mu_q=mu,
                                         n_samples=n, bellman_reduction="mean")
    assert batch * float(b + pr) == pytest.approx(by_hand, rel=1e-13)
    assert deep_variants.eq8_alpha(alpha, "sum", batch) == pytest.approx(2 * alpha)
    assert deep_variants.eq8_alpha(alpha, "mean", batch) == pytest.approx(2 * batch * alpha)
    from reference.mdp import TabularDataset
    from spec_tests.tools import agent_audit

    data = TabularDataset(n_states=1, n_actions=1, states=(0,) * batch, actions=(0,) * batch, rewards=(0.0,) * batch,
                          next_states=(0,) * batch, terminals=(True,) * batch)
    for reduction in ("sum", "mean"):
        settings = {**agent_audit.SETTINGS, "alpha": alpha, "bellman_reduction": reduction}
        assert agent_audit.alg2_prior(data, (0,), settings)[1] == deep_variants.eq8_alpha(alpha, reduction, batch)


def test_curvature_from_gradient_differences_is_exact_where_the_norm_is_not_twice_differentiable():
    """The fit's Hessian for ‖x‖² written as vector_norm(x) ** 2: double backward gives NaN at x = 0 (the
    failure issue 36 reports), gradient differences give 2I there and anywhere else."""
    import torch

    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(torch.linalg.vector_norm(x) ** 2, x, create_graph=True)
    assert torch.isnan(torch.autograd.grad(g[0], x)[0]).any()

    def grads(points):
        out = []
        for p in points:
            t = torch.as_tensor(p).clone().requires_grad_(True)
            out.append(torch.autograd.grad(torch.linalg.vector_norm(t) ** 2 + 3.0 * t[0] * t[2], t)[0].numpy())
        return np.stack(out)

    want = np.array([[2.0, 0, 3], [0, 2, 0], [3, 0, 2]])
    for q in (np.zeros(3), np.array([1e-9, -2.0, 5.0]), np.array([-40.0, 0.0, 0.0])):
        np.testing.assert_allclose(deep_variants._curvature(grads, q), want, atol=1e-13 * (1 + np.abs(q).max()))


@pytest.mark.parametrize("path", [TORCH_LOSS, f"{VARIANTS}:detached_target"])
def test_target_network_reading_against_the_reference(path):
    """Both correct losses under the target-network reading: the table where the semi-gradient vanishes is
    reference.losses.semi_gradient_fixed_point, for either reduction; the gradient against a fixed Q̄ is the
    semi-gradient, by hand. Only the detached loss's own gradient is the semi-gradient too."""
    from reference import losses
    from reference.mdp import TabularDataset

    for reduction in ("sum", "mean"):
        impl = critic_loss_variant(path, bellman_reduction=reduction)
        data, pi, p, rng = _problem(4)
        args = [data[k] for k in ("states", "actions", "rewards", "next_states", "terminals")]
        dataset = TabularDataset(n_states=p.shape[0], n_actions=p.shape[1], states=tuple(data["states"]),
                                 actions=tuple(data["actions"]), rewards=tuple(data["rewards"]),
                                 next_states=tuple(data["next_states"]), terminals=tuple(data["terminals"]))
        want = losses.semi_gradient_fixed_point(dataset, tuple(pi), 0.8, p, 0.7, -0.2)
        np.testing.assert_allclose(impl.fit_target_network(*args, pi, p, gamma=0.8, alpha=0.7, mu_q=-0.2), want,
                                   atol=1e-10)
        q, q_bar = rng.normal(size=p.shape), rng.normal(size=p.shape)
        s, a, s2 = data["states"], data["actions"], data["next_states"]
        sp, ap = np.concatenate([s, s2]), pi[np.concatenate([s, s2])]
        td = q[s, a] - data["rewards"] - np.where(data["terminals"], 0.0, 0.8) * q_bar[s2, pi[s2]]
        grad = np.zeros_like(q)
        np.add.at(grad, (s, a), 2 * td)
        np.add.at(grad, (sp, ap), 2 * 0.7 / len(s) * (q[sp, ap] + 0.2))
        value, got = impl.target_network_loss(q, q_bar, *args, pi[s2], sp, ap, n_samples=1, gamma=0.8, alpha=0.7,
                                              mu_q=-0.2)
        np.testing.assert_allclose(got, grad, atol=1e-12)
        assert value == pytest.approx((td ** 2).sum() + 0.7 / len(s) * ((q[sp, ap] + 0.2) ** 2).sum(), rel=1e-12)
        full = impl.alg2_critic_loss(q, *args, pi[s2], sp, ap, n_samples=1, gamma=0.8, alpha=0.7, mu_q=-0.2)[1]
        semi = impl.target_network_loss(q, q, *args, pi[s2], sp, ap, n_samples=1, gamma=0.8, alpha=0.7, mu_q=-0.2)[1]
        assert np.allclose(full, semi) == ("detached" in path)
        assert impl.target_is_detached() == ("detached" in path)


def test_twin_stack_check_catches_the_leading_axis_batch():
    """The (2, |B|) stack by hand: the prior term is α/(|B|n) Σ d² per row; read from the leading axis, |B| = 2."""
    from spec_tests.checks import CheckFailure
    from spec_tests.test_deep_critic_loss import check_twin_stack_is_row_by_row

    rng = np.random.default_rng(5)
    batch, n, alpha, mu = 3, 1, 1.0, 0.5
    q, y, qp = rng.normal(size=(2, batch)), rng.normal(size=(2, batch)), rng.normal(size=(2, 2 * batch * n))
    by_hand = alpha / (batch * n) * ((qp - mu) ** 2).sum(-1)
    for path, ok in ((TORCH_LOSS, True), (f"{VARIANTS}:batch_from_leading_axis", False)):
        impl = critic_loss_variant(path)
        stacked = impl.loss_terms(q, y, qp, alpha=alpha, mu_q=mu, n_samples=n, bellman_reduction="sum")[1]
        np.testing.assert_allclose(stacked, by_hand if ok else by_hand * batch / 2, rtol=1e-12)
        if ok:
            check_twin_stack_is_row_by_row(impl, q, y, qp, alpha, mu, n)
        else:
            with pytest.raises(CheckFailure, match="twin stack"):
                check_twin_stack_is_row_by_row(impl, q, y, qp, alpha, mu, n)


def _failing(text: str) -> list[str]:
    return sorted(set(re.findall(FAIL_ROW, text, flags=re.MULTILINE)))


def _check_report(path: str, text: str, status: int, clauses: list[str]) -> None:
    want = [c for c in EXPECTED[path] if c in clauses]
    assert _failing(text) == sorted(want)
    assert status == (1 if want else 0)
    verdict = next(line for line in text.splitlines() if line.startswith("**Verdict"))
    for cid in want:                                    # named in the verdict, with a counter-example
        assert f"`{cid}`" in verdict and re.search(rf"^### .*`{cid}`", text, flags=re.MULTILINE)
    head = text.split("**Verdict", 1)[0]                # the first lines state the precision judged at
    if path in FLOAT32:
        assert "**Precision: float32** -- the loss computes in float32" in head
        assert "float32 tolerances derived from float32 rounding of each check's inputs" in head
        if want:
            assert verdict.endswith("it is wrong in any precision.")
        else:
            assert verdict.startswith("**Verdict: conforms up to float32 rounding** -- ")
    else:
        assert "Precision: **float64**" in head and "float32" not in verdict
    if path in TARGET_NETWORK_ONLY:
        assert verdict.startswith("**Verdict: conforms under the target-network reading** -- " + audit.DETACHED)
        for cid in TARGET_NETWORK_ONLY[path]:
            assert re.search(rf"^\| `{cid}` \|[^|]*\| semi-gradient \(", text, flags=re.MULTILINE)
    elif not want:
        assert verdict.startswith("**Verdict: conforms")
    if want:                       # the first counter-example runs as pasted and fails on the variant
        codes = re.findall(r"^```python\n(.*?)^```$", text, flags=re.DOTALL | re.MULTILINE)
        code = next((c for c in codes if "bellman_reduction='mean'" in c), codes[0])
        assert "critic_loss_variant(" in code
        proc = subprocess.run([sys.executable, "-"], input=code, text=True, capture_output=True, cwd=ROOT,
                              timeout=120, check=False)
        assert proc.returncode != 0 and "CheckFailure" in proc.stderr


@pytest.mark.parametrize("path", BY_THE_CLI)
def test_the_trainers_losses_conform_by_the_cli(path, tmp_path):
    # the jax loss on the clauses that exercise each wrapped method and reading (jax traces every call: slow on CPU)
    clauses = ["alg:2", "eq:8"] if "jax" in path else [*LOSS_CLAUSES, "alg:2-target"]
    status = audit.main(["--critic-loss", path, "--profile", "quick", "--clause", ",".join(clauses),
                         "--out-dir", str(tmp_path)])
    (report,) = tmp_path.glob("*.md")
    text = report.read_text()
    assert 'with `bellman_reduction` "sum" and "mean"' in text        # both reductions ran
    assert re.search(r"^\| `alg:2` \|[^|]*\| pass \(3 tests", text, flags=re.MULTILINE)   # + the twin stack
    _check_report(path, text, status, clauses)


@pytest.fixture(scope="module")
def example_results():
    """One suite run (quick profile) over every example critic loss, each under both reductions."""
    examples = [p for p in EXPECTED if p not in BY_THE_CLI]
    return audit.run_suite([t for p in examples for t in deep_variants.audit_targets(p)], profile="quick")


@pytest.mark.parametrize("path", [p for p in EXPECTED if p not in BY_THE_CLI])
def test_shipped_critic_losses_get_their_verdicts(path, example_results):
    target = deep_variants.PREFIX + path
    impl = audit.load_variant(target)
    text, status = audit.audit_markdown(target, impl, example_results, problems=audit.contract_problems(impl),
                                        selection=[], readings=audit.readings_of(target, impl))
    _check_report(path, text, status, [*LOSS_CLAUSES, "alg:2-target"])


def test_semi_gradient_verdict_needs_every_failure_to_be_the_gradient():
    """The detached-target verdict holds only when the target-network reading passed and each full-gradient
    failure is Alg. 2's gradient or Eq. 8's fit."""
    grad = {"nodeid": "spec_tests/test_losses.py::test_alg2_loss_and_gradient[x]", "clauses": ["alg:2"],
            "outcome": "failed", "counterexamples": [{"message": "Alg. 2 gradient ∂L/∂Q at index (0, 0): ..."}]}
    fit = {"nodeid": "spec_tests/test_losses.py::test_fit_reaches_eq8_minimiser[x]", "clauses": ["eq:8"],
           "outcome": "failed"}
    target = {"nodeid": "spec_tests/test_deep_critic_loss.py::test_target_held_fixed_gives_the_semi_gradient[x]",
              "clauses": ["alg:2-target"], "outcome": "passed"}
    ok = audit._only_the_semi_gradient
    assert ok([grad, fit], [grad, fit, target])
    assert not ok([grad, fit], [grad, fit])                                            # target reading not run
    assert not ok([grad], [grad, {**target, "outcome": "failed"}])                     # ... or failed
    value = {**grad, "counterexamples": [{"message": "Alg. 2 loss L: got 1, expected 2"}]}
    assert not ok([value], [value, target])                                            # a wrong loss value
    eq4 = {**fit, "clauses": ["eq:4"]}
    assert not ok([eq4], [eq4, target])
    twin = {**grad, "nodeid": "spec_tests/test_deep_critic_loss.py::test_twin_stack_is_row_by_row[x]"}
    assert not ok([twin], [twin, target])


def test_usage_errors_name_the_fix(tmp_path, capsys):
    assert audit.main(["--critic-loss", "examples.deep_variants.critic_losses:nope", "--out-dir", str(tmp_path)]) == 2
    assert "has no function 'nope'" in capsys.readouterr().err
    assert audit.main(["--critic-loss", "numpy:sum", "--out-dir", str(tmp_path)]) == 2
    assert "signature of regularisers.cvp_critic_loss" in capsys.readouterr().err
    assert audit.main(["reference", "--critic-loss", "numpy:sum", "--out-dir", str(tmp_path)]) == 2
    assert "not both" in capsys.readouterr().err


def test_semi_gradient_bias_report_is_zero_without_bootstrapping_and_positive_with_it():
    from spec_tests.tools import semi_gradient_bias

    none, some = semi_gradient_bias.measure(20, seed=1, gammas=(0.0, 0.9), alphas=(1.0,))
    assert none["abs"][-1] < 1e-9                 # γ = 0: semi-gradient = gradient (Eq. 8's minimiser)
    assert some["abs"][0] > 1e-3                  # γ = 0.9: the fixed point is not Claim 5's posterior mean
    text = semi_gradient_bias.markdown([none, some], seed=1)
    assert "\n| 0 | 1 | 20 |" in text and "\n| 0.9 | 1 | 20 |" in text


#: the shipped agent factories and whether each must conform (examples/deep_variants/agents.py, torch;
#: jax_agents.py, the jax trainer's agent through its network hook)
AGENTS = {"examples.deep_variants.agents:cvp_sac": True, "examples.deep_variants.agents:cvp_td3": True,
          "examples.deep_variants.agents:cvp_sac_prior_on_target": False,
          "examples.deep_variants.agents:cvp_sac_pseudo_at_source": False,
          "examples.deep_variants.jax_agents:cvp_sac": True,
          "examples.deep_variants.jax_agents:cvp_sac_pseudo_at_source": False}
#: the clauses the failing ones fail: the end point and the one-step clause of their bug (the one-step clauses'
#: own tests and known-bad variants: tests/test_audit_agent_one_step.py)
AGENT_FAILS = {"examples.deep_variants.agents:cvp_sac_prior_on_target": ["agent:prior-mu", "alg:2-target"],
               "examples.deep_variants.agents:cvp_sac_pseudo_at_source": ["agent:pseudo-pairs", "alg:2-target"],
               "examples.deep_variants.jax_agents:cvp_sac_pseudo_at_source": ["agent:pseudo-pairs", "alg:2-target"]}


@pytest.mark.parametrize("path", list(AGENTS))
def test_agent_audit_verdicts(path, tmp_path):
    """`cvp-audit --agent` on one drawn MDP (4000 updates): the project's CVP-SAC (torch and jax) and
    CVP-TD3 reach the semi-gradient fixed point; a prior term read from the target critics, or pseudo
    pairs at the wrong states, does not."""
    status = audit.main(["--agent", path, "--draws", "1", "--steps", "4000", "--out-dir", str(tmp_path)])
    (report,) = tmp_path.glob("agent_*.md")
    text = report.read_text()
    assert status == (0 if AGENTS[path] else 1)
    assert ("**Verdict: conforms" in text) == AGENTS[path]
    assert _failing(text) == AGENT_FAILS.get(path, [])
    row = next(line for line in text.splitlines() if line.startswith("| 0 |"))
    dist_a, tol, within, _dist_b, bias = (c.strip() for c in row.split("|")[5:10])
    assert (float(dist_a) <= float(tol)) == AGENTS[path] and within == ("yes" if AGENTS[path] else "**no**")
    assert float(bias) > 0.05                  # the drawn MDP bootstraps: (a) and Eq. 8's minimiser differ


def test_agent_audit_matches_the_harness_directly():
    """The harness's closed forms for one problem, computed here from the transitions by hand: Alg. 2's
    prior on the whole dataset is p = C/(2N) with α_ref = 2Nα ("mean" reduction)."""
    from reference.mdp import TabularDataset
    from spec_tests.tools import agent_audit

    data = TabularDataset(n_states=2, n_actions=2, states=(0, 0, 1), actions=(0, 1, 1), rewards=(1.0, 0.0, 0.5),
                          next_states=(1, 1, 0), terminals=(False, True, False))
    p, alpha_ref = agent_audit.alg2_prior(data, (1, 0), {**agent_audit.SETTINGS, "alpha": 0.1})
    np.testing.assert_allclose(p, [[0, 3 / 6], [3 / 6, 0]])      # s_p ∈ {0, 0, 1, 1, 1, 0}, a_p = π(s_p)
    assert alpha_ref == pytest.approx(2 * 3 * 0.1)


def test_agent_audit_usage_errors(tmp_path, capsys):
    assert audit.main(["--agent", "examples.deep_variants.agents:nope", "--out-dir", str(tmp_path)]) == 2
    assert "no function 'nope'" in capsys.readouterr().err
    assert audit.main(["--agent", "examples.deep_variants.agents:cvp_sac", "--steps", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
