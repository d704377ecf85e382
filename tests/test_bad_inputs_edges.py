"""Issue 22's edge cases: every built-in implementation gives the exact answer or the clear error
(``spec_tests/tools/bad_inputs.py``'s edge table, judged against rational arithmetic)."""

from __future__ import annotations

import pytest

from reference.contract import BUILTIN, load_implementation
from spec_tests.tools import bad_inputs


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("case", range(len(bad_inputs.EDGE_CASES)),
                         ids=[c[0] for c in bad_inputs.EDGE_CASES])
def test_edge_case_gets_its_answer(name, case):
    description, method, kwargs, expectation = bad_inputs.EDGE_CASES[case]
    expected = bad_inputs.expected_value(method, kwargs) if expectation[0] == "value" else None
    verdict = bad_inputs.judge_edge(bad_inputs.raw_outcome(load_implementation(name), method, kwargs),
                                    expectation, expected)
    assert verdict.startswith(("accurate", "ValueError naming")), f"{name}, {description}: {verdict}"


def test_judge_flags_a_wrong_answer():
    """The judge is not vacuous: a value off by 0.4 and a NaN are reported as such."""
    _, method, kwargs, expectation = bad_inputs.EDGE_CASES[0]
    expected = bad_inputs.expected_value(method, kwargs)
    wrong = {"kind": "value", "value": (expected + 0.4).tolist()}
    assert bad_inputs.judge_edge(wrong, expectation, expected).startswith("wrong by 0.4")
    nan = {"kind": "value", "value": [[float("nan")], [1.0]]}
    assert "NaN" in bad_inputs.judge_edge(nan, expectation, expected)
