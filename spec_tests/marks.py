"""The ``@clause`` marker: every spec test names the paper clause(s) it checks.

    @clause("thm:1", needs=("tabular_posterior_mean",))
    @given(problem=tabular_problems())
    def test_...(impl, problem): ...

* an unknown clause id fails at import (so the whole run fails at collection);
* ``needs`` lists the contract methods the test calls: an implementation without one of
  them gets the test skipped as "not provided", never a crash;
* each Hypothesis example the test runs is counted for the conformance report, and the
  domain it was drawn from (γ, terminals, duplicates, |A|) noted (``spec_tests/domain.py``);
* ``smallest_lambda`` is the smallest λ = σ_r²/σ_Q² a test calls the implementation at when that is a
  fixed value (a λ → 0 limit probed at ``LIMIT_LAMBDA``, σ_r² = 1e-300): a restricted audit
  (``--min-lambda``) skips the test as "outside the audited range" when it is below the minimum.
  Tests that draw λ over the whole range use ``strategies.lambdas_any_scale()`` instead.
"""

from __future__ import annotations

import collections
import functools

import pytest
from hypothesis.errors import UnsatisfiedAssumption

from reference.clauses import get_clause
from spec_tests import domain

#: examples executed per pytest node id (filled while tests run)
EXAMPLE_COUNTS: collections.Counter = collections.Counter()
#: the node id of the test now running (set by the conftest hook)
CURRENT_NODEID: list[str] = [""]

NOT_PROVIDED = "not provided"
#: the skip reason of a test that needs a λ below a restricted audit's minimum (``--min-lambda``)
OUTSIDE_RANGE = "outside the audited range"


def clause(*clause_ids: str, needs: tuple[str, ...] = (), smallest_lambda: float | None = None):
    for cid in clause_ids:
        get_clause(cid)  # KeyError naming the registered clauses if unknown

    def decorate(fn):
        handle = getattr(fn, "hypothesis", None)
        if handle is not None:
            inner = handle.inner_test

            @functools.wraps(inner)
            def counted(*args, **kwargs):
                EXAMPLE_COUNTS[CURRENT_NODEID[0]] += 1
                try:
                    result = inner(*args, **kwargs)
                except UnsatisfiedAssumption:
                    raise                              # rejected by assume(): not part of the domain tested
                except BaseException:
                    domain.record(CURRENT_NODEID[0], kwargs)
                    raise
                domain.record(CURRENT_NODEID[0], kwargs)
                return result

            handle.inner_test = counted
        extra = {} if smallest_lambda is None else {"smallest_lambda": float(smallest_lambda)}
        fn = pytest.mark.clause(*clause_ids, needs=tuple(needs), **extra)(fn)
        return fn

    return decorate


def require(impl, method: str):
    """The bound contract method, or a "not provided" skip."""
    fn = getattr(impl, method, None)
    if not callable(fn):
        pytest.skip(f"{NOT_PROVIDED}: {method}")
    return fn
