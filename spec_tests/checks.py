"""Plain check functions and the failure messages they raise.

Every spec test that exercises an implementation is split in two:

    @clause("eq:6", needs=("tabular_posterior_mean",))
    @given(problem=tabular_problems(), mu_q=MU, lam=LAMBDAS)
    def test_eq6_minimises_eq5(impl, problem, mu_q, lam):
        check_eq6_minimises_eq5(impl, problem, mu_q, lam)


    @check
    def check_eq6_minimises_eq5(impl, problem, mu_q, lam):
        ...

The test draws the inputs; the *check* is an ordinary function of the implementation and
literal inputs, so a counter-example is reproduced by calling it directly
(``spec_tests/counterexamples.py`` prints that call). ``@check`` changes nothing about a
call except that, during Hypothesis's final replay of a minimal failing example, it records
the call (its inputs as Python literals and the error) for the results file.

The assertion helpers raise :class:`CheckFailure`, whose message states the quantity
compared, the value obtained, the value expected, the tolerance and the ratio of the
difference to the tolerance -- a 1e-6 perturbation and an O(1) formula error read
differently.
"""

from __future__ import annotations

import collections
import functools
import inspect
import os

import numpy as np

from spec_tests.marks import CURRENT_NODEID

#: failing check calls recorded during Hypothesis's final replays, per pytest node id
FAILED_CALLS: dict[str, list[dict]] = collections.defaultdict(list)


class CheckFailure(AssertionError):
    """A check found a wrong value. ``ratio`` = difference / tolerance (None when not numeric)."""

    def __init__(self, message: str, ratio: float | None = None):
        super().__init__(message)
        self.ratio = ratio


def _fmt(value) -> str:
    return f"{float(value):.6g}" if np.ndim(value) == 0 else np.array2string(np.asarray(value), precision=6)


def assert_close(quantity: str, actual, expected, *, rtol: float = 0.0, atol: float = 0.0,
                 expected_from: str = "the reference") -> None:
    """|actual - expected| ≤ atol + rtol |expected| elementwise, or a CheckFailure naming
    the worst entry (largest difference relative to its tolerance)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    if expected.ndim and actual.shape != expected.shape:
        raise CheckFailure(f"{quantity}: got an array of shape {actual.shape}, expected shape "
                           f"{expected.shape} ({expected_from})")
    actual_b, expected_b = np.broadcast_arrays(actual, expected)
    diff = np.abs(actual_b - expected_b)
    tol = atol + rtol * np.abs(expected_b)
    bad = ~(diff <= tol)                      # NaN counts as outside tolerance
    if not bad.any():
        return
    with np.errstate(divide="ignore", invalid="ignore"):
        excess = np.where(np.isnan(diff) | ((tol == 0) & (diff > 0)), np.inf, diff / np.where(tol > 0, tol, 1.0))
    worst = np.unravel_index(int(np.argmax(excess)), diff.shape) if diff.ndim else ()
    ratio = float(excess[worst])
    where = f" at index {tuple(int(i) for i in worst)}" if diff.ndim else ""
    how_many = f" (the worst of {int(bad.sum())} of {bad.size} entries outside tolerance)" if diff.ndim else ""
    raise CheckFailure(
        f"{quantity}{where}: got {_fmt(actual_b[worst])}, expected {_fmt(expected_b[worst])} ({expected_from}); "
        f"difference {_fmt(diff[worst])}, tolerance {_fmt(tol[worst])} (atol {atol:g} + rtol {rtol:g}·|expected|), "
        f"difference / tolerance = {ratio:.3g}{how_many}", ratio=ratio)


def assert_holds(quantity: str, condition: bool, detail: str) -> None:
    """A property that is true or false (an ordering, a choice of action): no tolerance applies."""
    if not bool(condition):
        raise CheckFailure(f"{quantity}: {detail}")


# --------------------------------------------------------------------- recording

def _in_final_replay() -> bool:
    """True while Hypothesis replays a minimal failing example to report it."""
    try:
        from hypothesis.control import current_build_context
        return bool(current_build_context().is_final)
    except Exception:  # noqa: BLE001 -- not inside a Hypothesis test (no build context)
        return False


def _where(err: BaseException) -> str:
    """file:line (function) of the innermost frame, relative to the working directory."""
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is None:
        return ""
    code = tb.tb_frame.f_code
    path = code.co_filename
    try:
        rel = os.path.relpath(path)
        path = rel if not rel.startswith("..") else os.path.basename(path)
    except ValueError:
        path = os.path.basename(path)
    return f"{path}:{tb.tb_lineno} in {code.co_name}"


def describe_error(err: BaseException) -> dict:
    """kind ("wrong value" / "raised"), a one-paragraph message, the ratio when numeric."""
    if isinstance(err, AssertionError):
        return {"kind": "wrong value", "error": type(err).__name__, "message": str(err).strip(),
                "ratio": getattr(err, "ratio", None)}
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return {"kind": "raised", "error": type(err).__name__,
            "message": f"raised {type(err).__name__}: {text} ({_where(err)})", "ratio": None}


def check(fn):
    """Mark ``fn`` as a plain check (see the module docstring); it is called unchanged."""
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def recorded(*args, **kwargs):
        if not _in_final_replay():
            return fn(*args, **kwargs)
        from spec_tests.counterexamples import render_arguments  # literals of the inputs, taken before the call
        bound = signature.bind(*args, **kwargs)
        try:
            arguments = render_arguments({k: v for k, v in bound.arguments.items() if k != "impl"})
        except TypeError as why:
            arguments = {"error": str(why)}
        try:
            return fn(*args, **kwargs)
        except BaseException as err:
            FAILED_CALLS[CURRENT_NODEID[0]].append(
                {"check": f"{fn.__module__}:{fn.__name__}", **arguments, **describe_error(err)})
            raise

    recorded.is_check = True
    return recorded
