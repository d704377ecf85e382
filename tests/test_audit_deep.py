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
from spec_tests import audit
from spec_tests.deep_variants import critic_loss_variant

ROOT = Path(__file__).resolve().parent.parent
LOSS_CLAUSES = ["alg:2", "claim:5", "eq:4", "eq:8"]

#: the shipped critic losses and the clauses each must fail (none: conforms)
EXPECTED = {
    "impls.torch_impl.deep.regularisers:cvp_critic_loss": [],
    "impls.jax_impl.deep.regularisers:cvp_critic_loss": [],
    "examples.deep_variants.critic_losses:half_normaliser": LOSS_CLAUSES,
    "examples.deep_variants.critic_losses:prior_at_batch_actions": LOSS_CLAUSES,
}


def _problem(seed: int):
    rng = np.random.default_rng(seed)
    n_s, n_a, n = 4, 3, 7
    data = dict(states=rng.integers(0, n_s, n), actions=rng.integers(0, n_a, n), rewards=rng.normal(size=n),
                next_states=rng.integers(0, n_s, n), terminals=rng.random(n) < 0.3)
    p = rng.random((n_s, n_a)) * (rng.random((n_s, n_a)) < 0.7)
    return data, rng.integers(0, n_a, n_s), p / p.sum(), rng


@pytest.mark.parametrize("path", list(EXPECTED)[:2])
def test_the_trainers_losses_wrap_into_the_reference_contract(path):
    """Independent of the spec suite: the wrapped loss against the reference on random tables."""
    impl, ref = critic_loss_variant(path), reference_impl.IMPLEMENTATION
    for seed in range(3):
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


@pytest.mark.parametrize("path", list(EXPECTED))
def test_shipped_critic_losses_get_their_verdicts(path, tmp_path):
    # the jax loss on the two clauses that exercise each wrapped method (jax traces every call: slow on CPU)
    clauses = ["alg:2", "eq:8"] if "jax" in path else LOSS_CLAUSES
    status = audit.main(["--critic-loss", path, "--profile", "quick", "--clause", ",".join(clauses),
                         "--out-dir", str(tmp_path)])
    (report,) = tmp_path.glob("*.md")
    text = report.read_text()
    failing = sorted(set(re.findall(r"^\| `([a-z]+:[0-9a-z]+)` \|[^|]*\| \*\*FAIL\*\*", text, flags=re.MULTILINE)))
    assert failing == [c for c in EXPECTED[path] if c in clauses]
    assert status == (1 if EXPECTED[path] else 0)
    if EXPECTED[path]:                       # the first counter-example runs as pasted and fails on the variant
        code = re.findall(r"^```python\n(.*?)^```$", text, flags=re.DOTALL | re.MULTILINE)[0]
        assert "critic_loss_variant(" in code
        proc = subprocess.run([sys.executable, "-"], input=code, text=True, capture_output=True, cwd=ROOT,
                              timeout=120, check=False)
        assert proc.returncode != 0 and "CheckFailure" in proc.stderr


def test_usage_errors_name_the_fix(tmp_path, capsys):
    assert audit.main(["--critic-loss", "examples.deep_variants.critic_losses:nope", "--out-dir", str(tmp_path)]) == 2
    assert "has no function 'nope'" in capsys.readouterr().err
    assert audit.main(["--critic-loss", "numpy:sum", "--out-dir", str(tmp_path)]) == 2
    assert "signature of regularisers.cvp_critic_loss" in capsys.readouterr().err
    assert audit.main(["reference", "--critic-loss", "numpy:sum", "--out-dir", str(tmp_path)]) == 2
    assert "not both" in capsys.readouterr().err


def test_semi_gradient_bias_report_is_zero_without_bootstrapping_and_positive_with_it():
    from spec_tests import semi_gradient_bias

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
    row = next(line for line in text.splitlines() if line.startswith("| 0 |"))
    dist_a, tol, within, _dist_b, bias = (c.strip() for c in row.split("|")[5:10])
    assert (float(dist_a) <= float(tol)) == AGENTS[path] and within == ("yes" if AGENTS[path] else "**no**")
    assert float(bias) > 0.05                  # the drawn MDP bootstraps: (a) and Eq. 8's minimiser differ


def test_agent_audit_matches_the_harness_directly():
    """The harness's closed forms for one problem, computed here from the transitions by hand: Alg. 2's
    prior on the whole dataset is p = C/(2N) with α_ref = 2Nα ("mean" reduction)."""
    from reference.mdp import TabularDataset
    from spec_tests import agent_audit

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
