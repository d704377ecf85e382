"""The audit command on the shipped example variants: the known-bad ones fail a named clause
with a counter-example in their report, the correct one conforms.

Uses the `quick` Hypothesis profile (no shrinking) to stay within CI's budget; `nox -s audit`
uses `ci`, which also shrinks each counter-example to a minimal one.
"""

from __future__ import annotations

import pytest

from spec_tests import audit

KNOWN_BAD = {
    "examples.variants.cql_penalty:IMPL": ("cql-penalty", ["eq:4", "claim:5"]),
    "examples.variants.prior_at_dataset_actions:IMPL": ("prior-at-dataset-actions", ["eq:4", "claim:5"]),
    "examples.variants.alpha_ignores_pseudo:IMPL": ("alpha-ignores-pseudo", ["claim:5"]),
    "examples.variants.gp_drops_gamma:IMPL": ("gp-drops-gamma", ["eq:3"]),
}


@pytest.mark.parametrize("target", sorted(KNOWN_BAD))
def test_known_bad_variant_fails_named_clause(target, tmp_path):
    name, clauses = KNOWN_BAD[target]
    assert audit.main([target, "--profile", "quick", "--out-dir", str(tmp_path)]) == 1
    report = (tmp_path / f"{name}.md").read_text()
    assert "does not conform" in report
    lines = report.splitlines()
    verdict = next(line for line in lines if line.startswith("**Verdict"))
    for cid in clauses:
        assert f"`{cid}`" in verdict                                           # named as failing
        assert any(line.startswith("### ") and f"`{cid}`" in line for line in lines)  # with its counter-example
    assert "Falsifying example:" in report or "Failing test case:" in report  # Hypothesis's counter-example


def test_correct_variant_conforms(tmp_path):
    assert audit.main(["examples.variants.reparametrised:IMPL", "--profile", "quick", "--out-dir", str(tmp_path)]) == 0
    report = (tmp_path / "reparametrised.md").read_text()
    assert "**Verdict: conforms**" in report and "**FAIL**" not in report
    assert "not provided" in report  # it does not provide alg1_objective


def test_unknown_target_is_a_usage_error(tmp_path, capsys):
    assert audit.main(["no_such_module:IMPL", "--out-dir", str(tmp_path)]) == 2
    assert "cannot import" in capsys.readouterr().err
