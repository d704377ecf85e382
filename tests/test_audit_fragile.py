"""Fragile is named, not confused with wrong (issue 36, item 6), and the semi-gradient bias report on
two generators of random problems (item 7).

* the correct but fragile example variants (Eq. 6 by the normal equations and a Cholesky factor, Eq. 3
  by a Cholesky factor of K_R + σ_r²I) exit 1 under the contract's range, with a verdict that names the
  fragility and the λ found by bisection -- checked here against exact rational arithmetic
  (``spec_tests/exact.py``) on the printed counter-example -- and exit 0 under ``--min-lambda 1e-6``,
  whose report says in its first lines that the range was restricted;
* the project's reference still conforms on the full range;
* the bisection itself, on checks whose thresholds are known in closed form;
* the deterministic-MDP generator of ``spec_tests/tools/semi_gradient_bias.py`` gives one next state and one
  reward per (s, a), and the report shows both generators.

Audits use the `quick` profile (no shrinking), as tests/test_audit.py does.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import find
from hypothesis.errors import NoSuchExample

from spec_tests import checks, exact, tolerances
from spec_tests.strategies import lambdas_any_scale
from spec_tests.tools import audit, semi_gradient_bias

#: target -> (report name, the accuracy-over-λ clause, how its λ is written, its check function)
FRAGILE = {
    "examples.variants.eq6_normal_equations:IMPL": ("eq6-normal-equations", "eq:6", "λ",
                                                    "check_eq6_is_accurate_at_every_lambda"),
    "examples.variants.eq3_cholesky:IMPL": ("eq3-cholesky", "eq:3", "σ_r²",
                                            "check_delta_kernel_mean_is_accurate_at_every_noise_level"),
}
NUMBER = r"([0-9.]+(?:e[+-]?[0-9]+)?)"


def _audit(args, tmp_path) -> tuple[int, str]:
    status = audit.main([*args, "--out-dir", str(tmp_path)])
    (report,) = tmp_path.glob("*.md")
    return status, report.read_text()


def _verdict(report: str) -> str:
    return next(line for line in report.splitlines() if line.startswith("**Verdict"))


def _counterexample_inputs(report: str, check_name: str) -> dict:
    """The inputs of the first counter-example snippet that calls ``check_name``, by running the snippet's
    imports and turning the call into a dict (so the variant is not called through the suite's check)."""
    for code in re.findall(r"^```python\n(.*?)^```$", report, flags=re.DOTALL | re.MULTILINE):
        if f"{check_name}(" in code:
            head, call = code.split(f"{check_name}(\n    impl,", 1)
            namespace: dict = {}
            exec(head + "inputs = dict(" + call, namespace)  # the report's own snippet
            return namespace["inputs"]
    raise AssertionError(f"no snippet calls {check_name}")


def _error(target: str, inputs: dict, lam: float) -> float:
    """max |variant - exact| / the check's tolerance at λ (inf if the variant raises), computed here from
    Eq. 6 in exact rational arithmetic (for Eq. 3 with the delta kernel, σ_Q² = 1: the same answer)."""
    impl = audit.load_variant(target)
    problem, mu_q = inputs["problem"], inputs["mu_q"]
    d = problem.dataset
    try:
        if "eq3" in target:
            x, x_next, x_query = problem.gp_inputs()
            got, _ = impl.gp_posterior(x, x_next, d.r, d.done, x_query, kernel="delta", lengthscales=(),
                                       kernel_variance=1.0, gamma=problem.gamma, mu_q=mu_q, sigma_r2=lam)
        else:
            got = impl.tabular_posterior_mean(*problem.data_args(), problem.pi, n_states=d.n_states,
                                              n_actions=d.n_actions, gamma=problem.gamma, mu_q=mu_q,
                                              sigma_q2=1.0, sigma_r2=lam)
    except np.linalg.LinAlgError:
        return math.inf
    want = exact.eq6_posterior_mean(d.s, d.a, d.r, d.s_next, d.done, problem.pi, n_states=d.n_states,
                                    n_actions=d.n_actions, gamma=problem.gamma, mu_q=mu_q, lam=lam)
    return float(np.max(np.abs(np.ravel(got) - np.ravel(want)))) / (tolerances.EXACT_ATOL * (1 + abs(mu_q)))


@pytest.mark.parametrize("target", sorted(FRAGILE))
def test_fragile_variant_fails_the_full_range_with_the_fragility_named(target, tmp_path):
    _, cid, symbol, check_name = FRAGILE[target]
    status, report = _audit([target, "--profile", "quick"], tmp_path / "full")
    assert status == 1
    lines = report.splitlines()
    assert lines[2].startswith("Range audited: λ = σ_r²/σ_Q² ∈ [1e-300, 1e3], the contract's full range")
    verdict = _verdict(report)
    assert verdict.startswith(f"**Verdict: does not conform** -- fails 1 clause(s): `{cid}`.")
    assert f"`{cid}` is **fragile, not wrong**: the equation holds where the problem is well-conditioned" in verdict
    assert "found by bisection" in verdict and "Likely cause: " in verdict and "--min-lambda" in verdict
    if "eq6" in target:
        assert "normal equations" in verdict and "squares Φ's condition number" in verdict
    else:
        assert "raises LinAlgError" in verdict and "Cholesky" in verdict
    threshold = float(re.search(rf"(?:accuracy is lost below|accurate from) {re.escape(symbol)} ≈ {NUMBER}",
                                verdict).group(1))
    lost = float(re.search(rf"at {re.escape(symbol)} = {NUMBER} (?:it|and below)", verdict).group(1))
    assert lost < threshold < 1e-6
    # the threshold, checked independently on the counter-example the report prints: within a factor 2,
    # the variant is accurate above it and not below it (exact rational arithmetic, not the suite's check)
    inputs = _counterexample_inputs(report, check_name)
    assert _error(target, inputs, 2 * threshold) <= 1.0
    assert _error(target, inputs, lost / 2) > 1.0
    assert _error(target, inputs, 1.0) <= 1.0 and _error(target, inputs, 1e-2) <= 1.0   # well-conditioned
    # the table and the counter-example say it too
    row = next(line for line in lines if line.startswith(f"| `{cid}` |"))
    assert "**FAIL**" in row and "**fragile, not wrong**" in row
    assert "**Fragile, not wrong.** On these inputs the check passes at the well-conditioned" in report


@pytest.mark.parametrize("target", sorted(FRAGILE))
def test_fragile_variant_conforms_on_the_range_it_is_meant_for(target, tmp_path):
    name, cid, _, _ = FRAGILE[target]
    status, report = _audit([target, "--profile", "quick", "--min-lambda", "1e-6"], tmp_path / "restricted")
    assert status == 0
    lines = report.splitlines()
    assert lines[0] == f"# Audit: `{name}`"
    assert lines[2].startswith("**Range audited: λ = σ_r²/σ_Q² ∈ [1e-6, 1e3] only** (`--min-lambda 1e-6`) -- "
                               "a restricted audit, not the contract's full range [1e-300, 1e3]")
    verdict = _verdict(report)
    assert verdict.startswith("**Verdict: conforms on the audited range λ ∈ [1e-6, 1e3]**")
    assert "not an audit of the contract's full range" in verdict
    assert "**Verdict: conforms** --" not in report and "does not conform" not in report   # never a full pass
    row = next(line for line in lines if line.startswith(f"| `{cid}` |"))
    assert row.split(" | ")[2].startswith("pass (")
    # every clause whose tests all need a smaller λ is named as not audited, in the table and the verdict
    not_audited = [line.split("`")[1] for line in lines if "not audited: outside the audited range" in line]
    assert not_audited and all(f"`{c}`" in verdict for c in not_audited)


def test_reference_conforms_on_the_full_range(tmp_path):
    status, report = _audit(["reference", "--profile", "quick", "--clause", "eq:6", "--clause", "eq:3"], tmp_path)
    assert status == 0
    assert report.splitlines()[2].startswith("Range audited: λ = σ_r²/σ_Q² ∈ [1e-300, 1e3], the contract's full")
    assert "**FAIL**" not in report and "fragile" not in report


@pytest.mark.parametrize("args", [["--min-lambda", "0"], ["--min-lambda", "1e4"], ["--min-lambda", "small"]])
def test_min_lambda_outside_the_contract_is_a_usage_error(args, tmp_path, capsys):
    assert audit.main(["examples.variants.eq6_normal_equations:IMPL", *args, "--out-dir", str(tmp_path)]) == 2
    assert "--min-lambda" in capsys.readouterr().err and not list(tmp_path.iterdir())


def test_min_lambda_with_agent_is_a_usage_error(tmp_path, capsys):
    assert audit.main(["--agent", "examples.deep_variants.agents:cvp_sac", "--min-lambda", "1e-6",
                       "--out-dir", str(tmp_path)]) == 2
    assert "--agent has none" in capsys.readouterr().err


# ------------------------------------------------------------------ the range and the bisection

def test_lambda_strategy_covers_the_audited_range_only(monkeypatch):
    monkeypatch.delenv(tolerances.MIN_LAMBDA_ENV, raising=False)
    assert find(lambdas_any_scale(), lambda lam: lam <= 1e-300) == 1e-300
    assert find(lambdas_any_scale(), lambda lam: lam >= 1e3) == 1e3
    monkeypatch.setenv(tolerances.MIN_LAMBDA_ENV, "1e-6")
    assert find(lambdas_any_scale(), lambda lam: lam <= 1e-6) == 1e-6
    with pytest.raises(NoSuchExample):
        find(lambdas_any_scale(), lambda lam: lam < 1e-6)


def _synthetic(inaccurate_below: float, raises_below: float = 0.0, wrong_at_one: bool = False):
    """A check whose failures are known in closed form: CheckFailure below ``inaccurate_below`` (or at λ = 1),
    LinAlgError below ``raises_below``."""
    def fn(impl, lam):
        if lam < raises_below:
            raise np.linalg.LinAlgError("not positive definite")
        if lam < inaccurate_below or (wrong_at_one and lam == 1.0):
            raise checks.CheckFailure("off", ratio=2.0)
    return fn


def _analyse(fn, lam0):
    try:
        fn(None, lam0)
    except Exception as err:  # noqa: BLE001
        error = checks.describe_error(err)
    return checks.lambda_fragility(fn, {"impl": None, "lam": lam0}, "lam", error)


def test_bisection_finds_the_lambda_where_accuracy_is_lost(monkeypatch):
    monkeypatch.delenv(tolerances.MIN_LAMBDA_ENV, raising=False)
    step = 10 ** tolerances.BISECTION_DECADES
    f = _analyse(_synthetic(3e-9), 1e-200)
    assert f["fragile"] and f["well_conditioned"] == list(tolerances.WELL_CONDITIONED_LAMBDAS)
    assert 3e-9 <= f["threshold"] <= 3e-9 * step and 3e-9 / step <= f["lost_at"] < 3e-9
    assert f["lost"]["kind"] == "wrong value" and f["raises_at"] is None
    f = _analyse(_synthetic(1e-9, raises_below=1e-16), 1e-250)
    assert f["fragile"] and 1e-9 <= f["threshold"] <= 1e-9 * step
    assert f["raised_error"] == "LinAlgError" and 1e-16 / step <= f["raises_at"] < 1e-16
    f = _analyse(_synthetic(0.0, raises_below=1e-16), 1e-300)       # accurate wherever it does not raise
    assert f["fragile"] and 1e-16 <= f["threshold"] <= 1e-16 * step and f["lost"]["kind"] == "raised"


def test_a_failure_at_well_conditioned_lambda_is_wrong_not_fragile(monkeypatch):
    monkeypatch.delenv(tolerances.MIN_LAMBDA_ENV, raising=False)
    f = _analyse(_synthetic(1e-9, wrong_at_one=True), 1e-12)
    assert not f["fragile"] and "well-conditioned λ = 1" in f["why_not"]
    f = _analyse(_synthetic(0.5), 0.1)                                   # fails only where λ is not small
    assert not f["fragile"] and "not small" in f["why_not"]


def test_a_restricted_range_bounds_the_search(monkeypatch):
    monkeypatch.setenv(tolerances.MIN_LAMBDA_ENV, "1e-6")
    f = _analyse(_synthetic(1e-3, raises_below=1e-16), 1e-5)
    assert f["fragile"] and f["raises_at"] is None and f["audited_min"] == 1e-6   # never probed below 1e-6


def test_suggested_min_lambda_is_a_decade_above_the_threshold():
    assert audit.suggested_min_lambda(2.5e-8) == pytest.approx(1e-6)
    assert audit.suggested_min_lambda(1e-8) == pytest.approx(1e-7)
    assert audit.suggested_min_lambda(500.0) == tolerances.MAX_LAMBDA


# ------------------------------------------------------------ semi-gradient bias: two generators

def _transitions_by_pair(data):
    by: dict = {}
    for s, a, r, s2, done in zip(data.states, data.actions, data.rewards, data.next_states, data.terminals):
        by.setdefault((s, a), set()).add((r, s2, done))
    return by


def test_deterministic_generator_gives_one_next_state_and_reward_per_pair():
    rng = np.random.default_rng(7)
    repeated = 0
    for _ in range(300):
        data, policy, p = semi_gradient_bias.deterministic_mdp_problem(rng)
        by = _transitions_by_pair(data)
        assert all(len(outcomes) == 1 for outcomes in by.values()), by
        repeated += len(data.states) - len(by)
        terminal_next = {s2 for s2, done in zip(data.next_states, data.terminals) if done}
        assert not terminal_next & set(data.states)                 # a terminal state has no transition out
        assert not any(s2 in terminal_next and not done for s2, done in zip(data.next_states, data.terminals))
        assert len(policy) == data.n_states and p.shape == (data.n_states, data.n_actions)
        assert np.isclose(p.sum(), 1.0)
    assert repeated > 100                                            # repeats occur, and repeat exactly


def test_independent_generator_gives_repeated_pairs_different_transitions():
    rng = np.random.default_rng(7)
    differing = sum(any(len(o) > 1 for o in _transitions_by_pair(
        semi_gradient_bias.independent_transitions_problem(rng)[0]).values()) for _ in range(300))
    assert differing > 100


def test_bias_report_shows_both_generators_and_alpha_001():
    assert 0.01 in semi_gradient_bias.ALPHAS and set(semi_gradient_bias.GENERATORS) == {
        "independent transitions", "deterministic MDP"}
    rows = [r for name in semi_gradient_bias.GENERATORS
            for r in semi_gradient_bias.measure(100, seed=0, gammas=(0.5, 0.99), alphas=(0.01,), generator=name)]
    median = {(r["generator"], r["gamma"]): r["abs"][0] for r in rows}
    # the direction of the independent check (0.014 vs 0.33 at γ 0.5; 11.8 vs 1.5 at γ 0.99)
    assert median["deterministic MDP", 0.5] < 0.25 * median["independent transitions", 0.5]
    assert median["deterministic MDP", 0.99] > 4 * median["independent transitions", 0.99]
    text = semi_gradient_bias.markdown(rows, seed=0)
    assert "## Generator: independent transitions" in text and "## Generator: deterministic MDP" in text
    assert "depends on the generator" in text and "agent_audit.random_problem" in text
    assert "| 0.5 | 0.01 | " in text and "## Median max|a − b| by generator" in text


def test_committed_bias_report_has_both_generators():
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "reports" / "spec" / "semi_gradient_bias.md").read_text()
    assert text.count("\n| 0.5 | 0.01 | 300 |") == 2 and text.count("\n| 0.99 | 0.01 | 300 |") == 2
    assert "## Generator: deterministic MDP" in text and "depends on the generator" in text
