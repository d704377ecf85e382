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

Fragile or wrong. A check of accuracy over the whole range of λ = σ_r²/σ_Q² names its λ
argument, ``@check(over="lam", symbol="λ", causes=...)``. When such a check fails, the recorded
call also says what the failure is: the same inputs are re-run at well-conditioned λ
(``tolerances.WELL_CONDITIONED_LAMBDAS``); where the check passes at all of them the formula
holds and the failure is one of conditioning -- *fragile*, not wrong -- and the λ below which
accuracy is lost (and the largest λ at which the implementation raises, if it does) is found by
bisection in log10 λ (:func:`lambda_fragility`). The record's ``fragility`` entry carries this,
with the likely cause for the kind of failure seen (``causes``) and what makes the inputs
ill-conditioned (:func:`tabular_conditioning`); ``cvp-audit`` turns it into its verdict.

Float32 or wrong. A check whose implementation is a deep critic loss that computes in float32
(``spec_tests/deep_variants.py``: ``precision()``) judges it at float32 tolerances derived on the
check's own inputs (:class:`Float32Judge`, ``tolerances.FLOAT32_FACTOR``): the same check on the
project's own loss computed in float32 says, assertion by assertion, how far float32 rounding alone
takes a correct loss from the expected value, and the float32 loss must stay within an order of
magnitude of that. Every check gets this from ``@check`` and ``assert_close``; no check is written
for it.
"""

from __future__ import annotations

import collections
import copy
import functools
import inspect
import math
import os

import numpy as np

from spec_tests import tolerances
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
    the worst entry (largest difference relative to its tolerance). Inside a check of a critic loss
    that computes in float32 the tolerance is the float32 one (:class:`Float32Judge`)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    judge = _JUDGING[-1] if _JUDGING else None
    if expected.ndim and actual.shape != expected.shape:
        if isinstance(judge, _Calibrating):   # the calibration records errors; a shape is no rounding
            return
        raise CheckFailure(f"{quantity}: got an array of shape {actual.shape}, expected shape "
                           f"{expected.shape} ({expected_from})")
    actual_b, expected_b = np.broadcast_arrays(actual, expected)
    diff = np.abs(actual_b - expected_b)
    tol = atol + rtol * np.abs(expected_b)
    how = f"atol {atol:g} + rtol {rtol:g}·|expected|"
    if isinstance(judge, _Calibrating):
        judge.record(quantity, _worst(diff, tol)[1])
        return
    if isinstance(judge, Float32Judge):
        scale, note = judge.scale(quantity)
        tol = scale * tol + tolerances.FLOAT32_ULPS * tolerances.FLOAT32_EPS * np.abs(expected_b)
        how = (f"float32 tolerance: {scale:.3g} × ({how}) + {tolerances.FLOAT32_ULPS} float32 ulps·|expected|, "
               f"{note}")
    bad = ~(diff <= tol)                      # NaN counts as outside tolerance
    if not bad.any():
        return
    worst, ratio = _worst(diff, tol)
    where = f" at index {tuple(int(i) for i in worst)}" if diff.ndim else ""
    how_many = f" (the worst of {int(bad.sum())} of {bad.size} entries outside tolerance)" if diff.ndim else ""
    raise CheckFailure(
        f"{quantity}{where}: got {_fmt(actual_b[worst])}, expected {_fmt(expected_b[worst])} ({expected_from}); "
        f"difference {_fmt(diff[worst])}, tolerance {_fmt(tol[worst])} ({how}), "
        f"difference / tolerance = {ratio:.3g}{how_many}", ratio=ratio)


def _worst(diff: np.ndarray, tol: np.ndarray) -> tuple[tuple, float]:
    """The index of the largest difference relative to its tolerance, and that ratio (inf for NaN, or
    for a difference where the tolerance is 0)."""
    if diff.size == 0:
        return (), 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        excess = np.where(np.isnan(diff) | ((tol == 0) & (diff > 0)), np.inf, diff / np.where(tol > 0, tol, 1.0))
    worst = np.unravel_index(int(np.argmax(excess)), diff.shape) if diff.ndim else ()
    return worst, float(excess[worst])


def assert_holds(quantity: str, condition: bool, detail: str) -> None:
    """A property that is true or false (an ordering, a choice of action): no tolerance applies."""
    if not bool(condition):
        raise CheckFailure(f"{quantity}: {detail}")


# ------------------------------------------------------------ float32 critic losses

#: how the assert_close calls of the check running now are judged, innermost last: empty (the tolerances
#: as written), a Float32Judge (a critic loss that computes in float32) or a _Calibrating (recording only)
_JUDGING: list = []


class _Calibrating:
    """A check run on a float32 calibration: each assert_close records its error in units of its float64
    tolerance, by (quantity, how many times that quantity was asserted before), and never raises."""

    def __init__(self):
        self.ratios: dict[tuple[str, int], float] = {}
        self.seen: collections.Counter = collections.Counter()
        self.error: str | None = None

    def record(self, quantity: str, ratio: float) -> None:
        self.ratios[quantity, self.seen[quantity]] = ratio
        self.seen[quantity] += 1


class Float32Judge:
    """The float32 tolerances of one check call on a critic loss that computes in float32 (issue 36;
    ``tolerances.FLOAT32_FACTOR``). At the call's first assert_close the check runs once more, on the same
    inputs, on ``impl.float32_calibration()`` -- the project's own loss computed in float32 -- recording r,
    its error at each assertion in units of the float64 tolerance written there; the loss's assertion is
    then judged at FLOAT32_FACTOR · max(1, r) times that tolerance, plus FLOAT32_ULPS float32 ulps of the
    expected value. The calibration runs only when the check asserts a value (a check of input validation
    never does) and only once per call."""

    def __init__(self, impl, rerun):
        self.impl, self.rerun = impl, rerun           # rerun(calibration): the check on the calibration
        self.seen: collections.Counter = collections.Counter()
        self.calibration: _Calibrating | None = None

    def _calibrate(self) -> _Calibrating:
        recorder = _Calibrating()
        _JUDGING.append(recorder)
        try:
            self.rerun(self.impl.float32_calibration())
        except Exception as err:  # noqa: BLE001 -- the assertions it did not reach fall back to the floor
            recorder.error = f"{type(err).__name__}: {str(err).strip()[:200]}"
        finally:
            _JUDGING.pop()
        return recorder

    def scale(self, quantity: str) -> tuple[float, str]:
        """(the factor on this assertion's float64 tolerance, what it is derived from, for the message)."""
        if self.calibration is None:
            self.calibration = self._calibrate()
        key = (quantity, self.seen[quantity])
        self.seen[quantity] += 1
        r = self.calibration.ratios.get(key)
        factor = tolerances.FLOAT32_FACTOR
        if r is not None and math.isfinite(r):
            return factor * max(1.0, r), (f"where the project's own loss computed in float32 misses by {r:.3g}× the "
                                          f"float64 tolerance on these inputs ({factor:g} × max(1, {r:.3g}))")
        why = (f"raised {self.calibration.error}" if r is None and self.calibration.error else
               "did not reach this assertion" if r is None else "is not finite here")
        return factor, f"the project's own loss computed in float32 {why}: {factor:g} × the float64 tolerance"


def _computes_in_float32(impl) -> bool:
    """A deep critic loss (spec_tests/deep_variants.py) whose ``precision()`` is "float32"."""
    precision = getattr(impl, "precision", None)
    return (callable(precision) and callable(getattr(impl, "float32_calibration", None))
            and precision() == "float32")


def _float32_judge(fn, signature, args, kwargs) -> Float32Judge | None:
    """The judge of a check call whose implementation (its first argument) computes in float32; None for
    any other call, and inside a calibration (whose own nested checks are recorded, not judged)."""
    if _JUDGING and isinstance(_JUDGING[-1], _Calibrating):
        return None
    first = next(iter(signature.parameters))
    impl = args[0] if args else kwargs.get(first)
    if not _computes_in_float32(impl):
        return None
    bound = signature.bind(*args, **kwargs)
    inputs = copy.deepcopy({k: v for k, v in bound.arguments.items() if k != first})   # before the loss runs
    return Float32Judge(impl, lambda calibration: fn(**{first: calibration, **copy.deepcopy(inputs)}))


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


# ---------------------------------------------------------------- fragile or wrong

#: the likely cause of a loss of accuracy at small λ in Eq. 6, by the kind of failure seen
NORMAL_EQUATIONS_CAUSES = {
    "wrong value": ("solving the normal equations (forming ΦᵀΦ + λI, then a Cholesky factor, a plain solve or an "
                    "inverse) squares Φ's condition number: where Φ has a null direction (an unobserved or "
                    "unsupported state-action) the system's condition number is ‖Φ‖²/λ and float64 rounding, "
                    "~1e-16 · ‖Φ‖²/λ, outgrows the 1e-8 tolerance as λ falls below ~1e-8. Solve the stacked least "
                    "squares [Φ; √λ I] by QR or the SVD instead (the reference: reference.tabular.ridge_solution)"),
    "raised": ("ΦᵀΦ is singular wherever the data leave a state-action unobserved or unsupported, so ΦᵀΦ + λI is "
               "singular to rounding once λ ≲ 1e-16 · ‖ΦᵀΦ‖: a Cholesky factorisation or a plain solve of the normal "
               "equations fails there. Solve the stacked least squares [Φ; √λ I] by QR or the SVD instead "
               "(reference.tabular.ridge_solution)"),
}
#: the likely cause of a loss of accuracy at small σ_r² in Eq. 3 (delta kernel), by the kind of failure seen
SINGULAR_KERNEL_CAUSES = {
    "raised": ("K_R is exactly singular wherever the data repeat a transition (two equal rows) or leave a "
               "delta-kernel tree unsupported, so K_R + σ_r²I is singular to rounding once σ_r² ≲ 1e-16 · ‖K_R‖: a "
               "Cholesky factorisation fails there. K_QR annihilates K_R's exact null space: drop it instead of "
               "dividing by σ_r² (the reference: reference.gp.noisy_inverse_factors)"),
    "wrong value": ("K_R is singular wherever the data repeat a transition or leave a delta-kernel tree "
                    "unsupported, so K_R + σ_r²I has condition number ‖K_R‖/σ_r²: a solve through it (Cholesky, an "
                    "inverse) divides rounding noise by σ_r². K_QR annihilates K_R's exact null space: drop it "
                    "instead (reference.gp.noisy_inverse_factors)"),
}


def tabular_conditioning(arguments: dict) -> str:
    """What makes a tabular counter-example ill-conditioned, in a few words: the rank of its Φ against
    |S||A| and its repeated transitions ("" when the inputs hold no TabularProblem)."""
    problem = arguments.get("problem")
    d = getattr(problem, "dataset", None)
    if d is None:
        return ""
    n_x, n_a = d.n_states * d.n_actions, d.n_actions
    Phi = np.zeros((len(d.states), n_x))
    for i, (s, a, s2, done) in enumerate(zip(d.states, d.actions, d.next_states, d.terminals)):
        Phi[i, s * n_a + a] += 1.0
        if not done:
            Phi[i, s2 * n_a + problem.policy[s2]] -= problem.gamma
    rank = int(np.linalg.matrix_rank(Phi)) if len(d.states) else 0
    rows = list(zip(d.states, d.actions, d.next_states, d.terminals))
    repeats = len(rows) - len(set(rows))
    text = f"its Φ ({len(rows)} transitions × {n_x} state-actions) has rank {rank}"
    notes = []
    if rank < n_x:
        notes.append(f"{n_x - rank} direction(s) of Q the data leave free, so ΦᵀΦ is singular")
    if rank < len(rows):
        notes.append(f"{len(rows) - rank} dependent transition(s), so K_R = ΦΦᵀ (the delta kernel's) is singular"
                     + (f" ({repeats} an exact repeat of another)" if repeats == 1 else
                        f" ({repeats} exact repeats of others)" if repeats else ""))
    return text + (": " + "; ".join(notes) if notes else "")


def _failure_of(fn, arguments: dict, param: str, value: float) -> dict | None:
    """The check on the same inputs at ``param = value``: None if it passes, else its describe_error."""
    try:
        fn(**{**arguments, param: value})
    except Exception as err:  # noqa: BLE001 -- a CheckFailure or whatever the implementation raised
        return describe_error(err)
    return None


def lambda_fragility(fn, arguments: dict, param: str, error: dict, *, symbol: str = "λ", causes=None,
                     diagnose=tabular_conditioning) -> dict:
    """Fragile or wrong, for a failing accuracy-over-λ check (see the module docstring).

    ``fragile`` is True when the check passes on the same inputs at every well-conditioned λ above the
    failing one; then ``threshold`` is the smallest λ found to pass and ``lost_at`` the largest found to
    fail (bisection in log10 λ between the failing λ and the smallest well-conditioned one, to
    ``tolerances.BISECTION_DECADES``), ``lost`` the failure there, and ``raises_at`` the largest λ
    found to raise (None if no probe raised)."""
    lam0 = float(arguments[param])
    out = {"param": param, "symbol": symbol, "at": lam0, "fragile": False, "audited_min": tolerances.min_lambda()}
    well = [w for w in tolerances.WELL_CONDITIONED_LAMBDAS if w > lam0]
    if lam0 <= 0 or not math.isfinite(lam0) or len(well) < len(tolerances.WELL_CONDITIONED_LAMBDAS):
        out["why_not"] = f"it fails at {symbol} = {lam0:g}, which is not small: the problem is well conditioned there"
        return out
    for w in well:
        failure = _failure_of(fn, arguments, param, w)
        if failure is not None:
            out["why_not"] = (f"it fails on the same inputs at the well-conditioned {symbol} = {w:g} too "
                              f"({failure['message'][:300]})")
            return out
    lo, hi, lost = math.log10(lam0), math.log10(min(well)), error
    raised = {lam0: error["error"]} if error["kind"] == "raised" else {}     # λ -> the exception it raised
    while hi - lo > tolerances.BISECTION_DECADES:
        mid = 0.5 * (lo + hi)
        failure = _failure_of(fn, arguments, param, 10.0 ** mid)
        if failure is None:
            hi = mid
        else:
            lo, lost = mid, failure
            if failure["kind"] == "raised":
                raised[10.0 ** mid] = failure["error"]
    floor = tolerances.min_lambda()
    if not raised and lam0 > floor:
        failure = _failure_of(fn, arguments, param, floor)         # does it raise further down the audited range?
        if failure is not None and failure["kind"] == "raised":
            raised[floor] = failure["error"]
    if raised and lost["kind"] != "raised":
        # accuracy is lost before it raises: the largest λ that raises lies between the two
        r_lo, r_hi = math.log10(max(raised)), lo
        while r_hi - r_lo > tolerances.BISECTION_DECADES:
            mid = 0.5 * (r_lo + r_hi)
            failure = _failure_of(fn, arguments, param, 10.0 ** mid)
            if failure is not None and failure["kind"] == "raised":
                r_lo, raised[10.0 ** mid] = mid, failure["error"]
            else:
                r_hi = mid
    raises_at = max(raised) if raised else None
    out.update(fragile=True, well_conditioned=well, threshold=10.0 ** hi, lost_at=10.0 ** lo,
               lost={k: lost.get(k) for k in ("kind", "error", "message", "ratio")},
               raises_at=raises_at, raised_error=raised[raises_at] if raised else None,
               cause=(causes or {}).get(lost["kind"], ""), conditioning=diagnose(arguments) if diagnose else "")
    return out


def check(fn=None, *, over: str | None = None, symbol: str = "λ", causes: dict | None = None,
          diagnose=tabular_conditioning):
    """Mark ``fn`` as a plain check (see the module docstring); it is called unchanged.

    ``over`` names the argument of an accuracy-over-λ check (``symbol`` how the report writes it,
    ``causes`` the likely cause of a loss of accuracy by kind of failure): its recorded failures carry
    the fragile-or-wrong analysis of :func:`lambda_fragility`."""
    if fn is None:
        return functools.partial(check, over=over, symbol=symbol, causes=causes, diagnose=diagnose)
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def recorded(*args, **kwargs):
        judge = _float32_judge(fn, signature, args, kwargs)
        if judge is None:
            return _recorded(*args, **kwargs)
        _JUDGING.append(judge)
        try:
            return _recorded(*args, **kwargs)
        finally:
            _JUDGING.pop()

    def _recorded(*args, **kwargs):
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
            record = {"check": f"{fn.__module__}:{fn.__name__}", **arguments, **describe_error(err)}
            if over is not None and isinstance(err, Exception):
                try:
                    record["fragility"] = lambda_fragility(fn, dict(bound.arguments), over, describe_error(err),
                                                           symbol=symbol, causes=causes, diagnose=diagnose)
                except Exception as why:  # noqa: BLE001 -- the analysis must never hide the failure itself
                    record["fragility"] = {"fragile": False, "why_not": f"the analysis raised {why!r}"}
            FAILED_CALLS[CURRENT_NODEID[0]].append(record)
            raise

    recorded.is_check = True
    recorded.over = over
    return recorded
