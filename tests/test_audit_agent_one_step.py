"""`cvp-audit --agent`'s one-step clauses (spec_tests/tools/agent_audit.py): one update of the torch CVP-SAC on a
problem small enough to work out by hand (the recorded gradients, Adam's first step, the Polyak average),
each clause against hand-made wrong updates, the project's agents holding every clause, and the known-bad
variants of examples/deep_variants/ failing theirs with a counter-example that pastes and reproduces."""

from __future__ import annotations

import copy
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reference.mdp import TabularDataset
from spec_tests.checks import CheckFailure
from spec_tests.tools import agent_audit, audit

ROOT = Path(__file__).resolve().parent.parent
TORCH, JAX = "examples.deep_variants.agents", "examples.deep_variants.jax_agents"
FAIL_ROW = r"^\| `([a-z]+:[0-9a-z-]+)` \|[^|]*\| \*\*FAIL\*\*"

#: the known-bad variants the end point cannot see and the one-step clauses each must fail
ONE_STEP_BAD = {f"{TORCH}:cvp_sac_reversed_tau": ["agent:polyak"],
                f"{TORCH}:cvp_sac_frozen_pseudo": ["agent:pseudo-pairs"],
                f"{TORCH}:cvp_sac_max_target": ["agent:min-target"],
                f"{TORCH}:cvp_td3_max_target": ["agent:min-target"],
                f"{JAX}:cvp_sac_reversed_tau": ["agent:polyak"],
                f"{JAX}:cvp_sac_frozen_pseudo_draws": ["agent:pseudo-pairs"],
                f"{JAX}:cvp_sac_max_target": ["agent:min-target"]}
#: the project's agents hold every one-step clause (the jax CVP-SAC: tests/test_audit_deep.py's CLI run)
CONFORMING = [f"{TORCH}:cvp_sac", f"{TORCH}:cvp_td3"]

# ---- one update by hand: one transition (s, a, r, s') = (0, 1, 0.5, 1), π(·|0) = (½, ½), π(·|1) = (0, 1)
DATA = TabularDataset(n_states=2, n_actions=2, states=(0,), actions=(1,), rewards=(0.5,), next_states=(1,),
                      terminals=(False,))
POLICY = np.array([[0.5, 0.5], [0.0, 1.0]])
ONLINE = np.array([[[0.1, 0.2], [0.3, 0.4]], [[1.0, -1.0], [0.5, -0.5]]])
TARGET = np.array([[[2.0, 1.5], [-1.0, 0.6]], [[0.0, 0.7], [1.2, -0.4]]])
S = agent_audit.ONE_STEP_SETTINGS            # |B| = 8 (8 copies of the transition), n = 4, μ_Q = -0.3, "mean"


@pytest.fixture(scope="module")
def by_hand():
    """One update of the torch CVP-SAC on the hand problem (the second update is not used by hand)."""
    return agent_audit.observe(agent_audit.load_factory(f"{TORCH}:cvp_sac"), DATA, POLICY, ONLINE, TARGET, dict(S))


def test_hand_settings_are_what_the_numbers_below_assume():
    assert (S["batch_size"], S["n_samples"], S["mu_q"], S["alpha"], S["gamma"], S["tau"], S["critic_lr"],
            S["bellman_reduction"]) == (8, 4, -0.3, 0.05, 0.8, 0.05, 1e-3, "mean")


def test_one_update_by_hand(by_hand):
    """y = 0.5 + 0.8·min(0.6, -0.4) = 0.18; dL/dQ_i(0, 1) = (2/8)(Q_i(0, 1) − y): 0.005 and −0.295; the prior
    term's 2·0.05/(8·4) = 0.003125 times Q_i(s_p, a_p) + 0.3 at 32 pairs on s = 0 (a_p either action) and 32 on
    s' = 1 (a_p = 1); Adam's first step moves every entry with a gradient by −lr·sign(g); the targets are then
    0.95·old + 0.05·new online."""
    reads = by_hand.reads[0]
    bellman = [r for r in reads if r["role"] == "bellman"]
    prior = [r for r in reads if r["role"] == "prior"]
    assert len(bellman) == len(prior) == 1
    b, p = bellman[0], prior[0]
    assert b["states"].tolist() == [0] * 8 and b["actions"].tolist() == [1] * 8
    np.testing.assert_allclose(b["grad"], [[0.005] * 8, [-0.295] * 8], atol=1e-7)
    assert sorted(p["states"].tolist()) == [0] * 32 + [1] * 32
    at_next = p["states"] == 1
    assert (p["actions"][at_next] == 1).all()
    want = {(0, 0): (0.4, 1.3), (0, 1): (0.5, -0.7), (1, 1): (0.7, -0.2)}     # Q_i(s_p, a_p) − μ_Q
    hand = np.array([[0.003125 * want[s, a][i] for s, a in zip(p["states"], p["actions"])] for i in range(2)])
    np.testing.assert_allclose(p["grad"], hand, atol=1e-8)
    target_reads = [r for r in reads if r["role"] is None and r["states"].tolist() == [1] * 8]
    assert [r["actions"].tolist() for r in target_reads] == [[1] * 8]
    np.testing.assert_allclose(target_reads[0]["values"], [[0.6] * 8, [-0.4] * 8], atol=1e-7)
    drew_zero = bool(((p["states"] == 0) & (p["actions"] == 0)).any())
    step = 1e-3 * np.array([[[drew_zero, 1], [0, 1]], [[drew_zero, -1], [0, -1]]])
    online, target = by_hand.tables[1]
    np.testing.assert_allclose(online, ONLINE - step, atol=1e-6)
    np.testing.assert_allclose(target, 0.95 * TARGET + 0.05 * (ONLINE - step), atol=1e-6)
    for clause in agent_audit.ONE_STEP_CLAUSES:
        agent_audit.judge(by_hand, clause)


def _tampered(obs, k=0, role=None, **changes):
    out = copy.deepcopy(obs)
    if role is None:
        out.tables[k + 1] = changes["tables"]
        return out
    read = next(r for r in out.reads[k] if r["role"] == role)
    read.update(changes)
    return out


def test_polyak_clause_against_hand_made_targets(by_hand):
    online, target = by_hand.tables[1]
    reversed_tau = 0.05 * TARGET + 0.95 * online
    with pytest.raises(CheckFailure, match="τ the wrong way round"):
        agent_audit.check_polyak(_tampered(by_hand, tables=(online, reversed_tau)))
    before_step = 0.95 * TARGET + 0.05 * ONLINE
    with pytest.raises(CheckFailure, match="averaged before the critic step"):
        agent_audit.check_polyak(_tampered(by_hand, tables=(online, before_step)))
    one_twin = np.stack([target[0], TARGET[1]])                   # critic 2's target left behind
    with pytest.raises(CheckFailure, match=r"critic 2's target is unchanged.*move together"):
        agent_audit.check_polyak(_tampered(by_hand, tables=(online, one_twin)))
    frozen = copy.deepcopy(by_hand)
    for k in range(1, len(frozen.tables)):
        frozen.tables[k] = (frozen.tables[k][0], frozen.tables[k - 1][1])
    with pytest.raises(CheckFailure, match="neither target table moved in 2 updates"):
        agent_audit.check_polyak(frozen)


def test_min_target_clause_against_hand_made_gradients(by_hand):
    """y from the max: 0.5 + 0.8·0.6 = 0.98, gradients (2/8)(0.2 − 0.98) and (2/8)(−1 − 0.98); each critic from
    its own target: critic 1 as the max, critic 2 as the min -- one twin wrong is caught."""
    with pytest.raises(CheckFailure, match="matches y from max_j Q'_j"):
        agent_audit.check_min_target(_tampered(by_hand, role="bellman", grad=np.array([[-0.195] * 8, [-0.495] * 8])))
    with pytest.raises(CheckFailure, match=r"critic 1, batch row 0.*each critic's own target"):
        agent_audit.check_min_target(_tampered(by_hand, role="bellman", grad=np.array([[-0.195] * 8, [-0.295] * 8])))
    with pytest.raises(CheckFailure, match="no gradient reached the Bellman term"):
        agent_audit.check_min_target(_tampered(by_hand, role="bellman", grad=None))
    no_target = copy.deepcopy(by_hand)
    no_target.reads[0] = [r for r in no_target.reads[0] if r["role"] is not None]
    with pytest.raises(CheckFailure, match="no evaluation of the target critics"):
        agent_audit.check_min_target(no_target)


def test_pseudo_pair_clause_against_hand_made_pairs(by_hand):
    p = next(r for r in by_hand.reads[0] if r["role"] == "prior")
    with pytest.raises(CheckFailure, match="the batch's s twice"):
        agent_audit.check_pseudo_pairs(_tampered(by_hand, role="prior", states=np.zeros(64, int),
                                                 actions=np.ones(64, int)))
    with pytest.raises(CheckFailure, match="π\\(a_p\\|s_p\\) = 0"):
        agent_audit.check_pseudo_pairs(_tampered(by_hand, role="prior", actions=np.zeros(64, int)))
    reused = copy.deepcopy(by_hand)
    second = next(r for r in reused.reads[1] if r["role"] == "prior")
    second.update(states=p["states"].copy(), actions=p["actions"].copy())
    with pytest.raises(CheckFailure, match="the same 64 pseudo pairs"):
        agent_audit.check_pseudo_pairs(reused)
    # update 1's pairs with one s-row and one s'-row swapped: the sequences differ, and at every other row
    # (the same state in both updates; 31 on s = 0, where π draws from two actions) the action repeats update
    # 1's -- reused draws, not fresh ones
    sp, ap = p["states"].copy(), p["actions"].copy()
    i, j = int(np.flatnonzero(sp == 0)[0]), int(np.flatnonzero(sp == 1)[0])
    sp[i], ap[i], sp[j], ap[j] = 1, 1, 0, 0
    second.update(states=sp, actions=ap)
    with pytest.raises(CheckFailure, match=r"at all 31 pseudo rows whose state is the same.*repeats the previous"):
        agent_audit.check_pseudo_pairs(reused)


def test_prior_clause_against_hand_made_gradients(by_hand):
    p = next(r for r in by_hand.reads[0] if r["role"] == "prior")
    sp, ap = p["states"], p["actions"]
    online, target = ONLINE[:, sp, ap], TARGET[:, sp, ap]
    with pytest.raises(CheckFailure, match="toward the target critic"):
        agent_audit.check_prior_mu(_tampered(by_hand, role="prior", grad=0.003125 * (online - target)))
    with pytest.raises(CheckFailure, match="μ_Q ignored"):
        agent_audit.check_prior_mu(_tampered(by_hand, role="prior", grad=0.003125 * online))
    with pytest.raises(CheckFailure, match="evaluates the target critics"):
        agent_audit.check_prior_mu(_tampered(by_hand, role="prior", values=target, grad=None))
    with pytest.raises(CheckFailure, match="the prior term moves nothing"):
        agent_audit.check_prior_mu(_tampered(by_hand, role="prior", grad=None))


@pytest.mark.parametrize("path", CONFORMING)
def test_project_agents_hold_every_one_step_clause(path):
    results = agent_audit.run(path, draws=0, steps=1, seed=0)
    assert results.failing() == []
    assert [p.outcomes for p in results.one_step] == [dict.fromkeys(agent_audit.ONE_STEP_CLAUSES)] * 2


def _failing(text: str) -> list[str]:
    return sorted(set(re.findall(FAIL_ROW, text, flags=re.MULTILINE)))


def _snippets(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.DOTALL | re.MULTILINE)


@pytest.mark.parametrize("path", list(ONE_STEP_BAD))
def test_known_bad_variants_fail_their_one_step_clause(path):
    """The one-step clauses alone (no end-point draws: that these variants pass the end point is the
    closing table of issue 36, 4 draws × 4000 updates): exit 1, the clause named in the verdict and its
    table row, and the counter-example's snippet raises CheckFailure when run."""
    results = agent_audit.run(path, draws=0, steps=1, seed=0)
    text, status = agent_audit.markdown(path, results, 1, 0)
    want = ONE_STEP_BAD[path]
    assert status == 1 and results.failing() == want and _failing(text) == want
    verdict = next(line for line in text.splitlines() if line.startswith("**Verdict"))
    assert all(f"`{c}`" in verdict for c in want)
    (code,) = _snippets(text)
    assert f"check_one_step(\n    path={path!r},\n    clause={want[0]!r}," in code
    with pytest.raises(CheckFailure, match=want[0]):
        exec(compile(code, "<snippet>", "exec"), {})


def test_the_cli_names_a_one_step_failure_and_its_snippet_pastes(tmp_path):
    """cvp-audit --agent on a one-step bug, and its counter-example in a fresh interpreter."""
    path = f"{TORCH}:cvp_sac_reversed_tau"
    status = audit.main(["--agent", path, "--draws", "1", "--steps", "1", "--out-dir", str(tmp_path)])
    (report,) = tmp_path.glob("agent_*.md")
    text = report.read_text()
    assert status == 1 and "agent:polyak" in _failing(text)
    code = next(c for c in _snippets(text) if "agent:polyak" in c)
    proc = subprocess.run([sys.executable, "-"], input=code, text=True, capture_output=True, cwd=ROOT, timeout=300,
                          check=False)
    assert proc.returncode != 0 and "CheckFailure" in proc.stderr and "τ the wrong way round" in proc.stderr


def no_probe(dataset, policy, settings):
    """The project's CVP-SAC factory without the one-step hooks."""
    from examples.deep_variants.agents import cvp_sac

    agent = cvp_sac(dataset, policy, settings)
    del agent.audit_probe
    return agent


def test_an_agent_without_the_hooks_fails_every_clause_saying_why():
    path = "tests.test_audit_agent_one_step:no_probe"
    results = agent_audit.run(path, draws=1, steps=3, seed=0)
    text, status = agent_audit.markdown(path, results, 3, 0)
    assert status == 1 and _failing(text) == sorted(agent_audit.CLAUSES)
    assert "no `audit_probe`" in text
    end_point = next(c for c in _snippets(text) if "check_end_point" in c)
    with pytest.raises(CheckFailure, match="only min\\(Q1, Q2\\) could be read"):
        exec(compile(end_point, "<snippet>", "exec"), {})
