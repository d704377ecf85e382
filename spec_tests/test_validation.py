"""Input validation: malformed input gets a clear error, never a result.

Not a clause of the paper but the contract's domain (``reference/validation.py``): for every
contract method and every kind of defect in ``spec_tests.strategies.DEFECTS`` -- wrong
lengths and shapes, out-of-range indices, NaN or inf, σ² ≤ 0, γ outside [0, 1), an empty
batch, the wrong number of Alg. 2 pseudo pairs -- Hypothesis draws a valid call, breaks
that one argument, and the implementation must raise a ``ValueError`` whose message names
the argument. Returning numbers (NaN, or a padded or clamped answer) or crashing with
another exception (IndexError, LinAlgError, ZeroDivisionError) fails the test.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from reference import validation
from spec_tests.marks import clause
from spec_tests.strategies import DEFECTS, MalformedCall, malformed_calls


def names_argument(message: str, argument: str) -> bool:
    """The message mentions the argument as a word (``'terminals'``, ``terminals=``, ...)."""
    return re.search(rf"(?<![A-Za-z_]){re.escape(argument)}(?![A-Za-z_0-9])", message) is not None


def check_rejected(impl, call: MalformedCall) -> None:
    """``impl`` raises a ValueError naming one of ``call.arguments`` for the malformed call;
    the same call without its defect is valid (so the defect alone causes the error)."""
    validation.CHECKS[call.method](**call.valid)
    expected = " or ".join(repr(a) for a in call.arguments)
    try:
        result = getattr(impl, call.method)(**call.kwargs)
    except ValueError as err:
        assert any(names_argument(str(err), a) for a in call.arguments), (
            f"{call.method} ({call.defect}): the ValueError does not name {expected}: {err}")
        return
    except Exception as err:  # noqa: BLE001 -- any other exception is the failure being reported
        pytest.fail(f"{call.method} ({call.defect}): raised {type(err).__name__}: {err} -- expected a ValueError "
                    f"naming {expected}", pytrace=False)
    parts = result if isinstance(result, tuple) else (result,)
    summary = ", ".join(f"shape {np.shape(p)}" if not isinstance(p, dict) else "a dict" for p in parts)
    pytest.fail(f"{call.method} ({call.defect}): returned a result ({summary}) for malformed input -- expected a "
                f"ValueError naming {expected}", pytrace=False)


#: Each defect is its own parametrized test, so a quarter of the profile's examples per defect
#: (10 under `ci`) still tries every method with hundreds of malformed calls. No shrinking:
#: the defect, not a minimal problem, is the counter-example, and a variant without input
#: validation fails every one of these tests (shrinking each would cost minutes per audit).
EXAMPLES_PER_DEFECT = max(5, settings.default.max_examples // 4)
NO_SHRINK = settings(max_examples=EXAMPLES_PER_DEFECT, phases=[Phase.explicit, Phase.reuse, Phase.generate])


def _defects(method: str):
    def decorate(fn):
        return pytest.mark.parametrize("defect", sorted(DEFECTS[method]))(NO_SHRINK(fn))
    return decorate


@clause("input:bellman_residuals", needs=("bellman_residuals",))
@_defects("bellman_residuals")
@given(data=st.data())
def test_bellman_residuals_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("bellman_residuals", defect), label="call"))


@clause("input:tabular_posterior_mean", needs=("tabular_posterior_mean",))
@_defects("tabular_posterior_mean")
@given(data=st.data())
def test_tabular_posterior_mean_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("tabular_posterior_mean", defect), label="call"))


@clause("input:gp_posterior", needs=("gp_posterior",))
@_defects("gp_posterior")
@given(data=st.data())
def test_gp_posterior_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("gp_posterior", defect), label="call"))


@clause("input:alg1_objective", needs=("alg1_objective",))
@_defects("alg1_objective")
@given(data=st.data())
def test_alg1_objective_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("alg1_objective", defect), label="call"))


@clause("input:alg2_critic_loss", needs=("alg2_critic_loss",))
@_defects("alg2_critic_loss")
@given(data=st.data())
def test_alg2_critic_loss_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("alg2_critic_loss", defect), label="call"))


@clause("input:fit_tabular_q", needs=("fit_tabular_q",))
@_defects("fit_tabular_q")
@given(data=st.data())
def test_fit_tabular_q_rejects_malformed_input(impl, defect, data):
    check_rejected(impl, data.draw(malformed_calls("fit_tabular_q", defect), label="call"))
