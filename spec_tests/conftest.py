"""Spec-suite plumbing: implementation selection, Hypothesis profiles, results file.

    pytest spec_tests                          # every built-in implementation that imports
    pytest spec_tests --impl torch             # one (or a comma-separated list)
    pytest spec_tests --impl my_pkg.mod:IMPL   # a third-party variant
    pytest spec_tests --hypothesis-profile ci  # ci (derandomised), dev (quick), thorough
    pytest spec_tests --spec-results out.json  # per-test clause / outcome / example counts
    pytest spec_tests --min-lambda 1e-6        # audit λ = σ_r²/σ_Q² ∈ [1e-6, 1e3] only (default [1e-300, 1e3])
"""

from __future__ import annotations

import json
import os
import platform
import re
import time

import hypothesis
import pytest
from hypothesis import HealthCheck, Phase, settings

from impls.common.provenance import git_commit, package_versions
from reference.clauses import VALIDATION_CLAUSES, get_clause
from reference.contract import BUILTIN, ImplementationNotFound, load_implementation
from spec_tests import checks, deep_variants, domain, marks, tolerances

_COMMON = dict(deadline=None, print_blob=True,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                      HealthCheck.differing_executors])
settings.register_profile("ci", derandomize=True, database=None, max_examples=40, **_COMMON)
settings.register_profile("dev", max_examples=15, **_COMMON)
settings.register_profile("thorough", max_examples=1000, **_COMMON)
# "quick": no shrinking -- the first counter-example found is reported as it is (audit smoke tests)
settings.register_profile("quick", derandomize=True, database=None, max_examples=15,
                          phases=(Phase.explicit, Phase.generate), **_COMMON)
# used inside test_mutants.py only: stop at the first failing example, no shrinking
settings.register_profile("mutant", derandomize=True, database=None, max_examples=100,
                          phases=(Phase.explicit, Phase.generate), report_multiple_bugs=False, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


def _profile_name() -> str:
    return getattr(settings, "_current_profile", None) or "unknown"


def pytest_addoption(parser):
    group = parser.getgroup("cvp spec suite")
    group.addoption("--impl", default="all",
                    help="implementations to check: 'all' (every built-in that imports), or a comma-separated "
                         f"list of names {sorted(BUILTIN)} and import paths 'pkg.module:ATTR'")
    group.addoption("--impl-only", action="store_true",
                    help="run only the tests that exercise an implementation (skip the reference's own "
                         "constructions and the suite's self-tests); used by cvp-audit")
    group.addoption("--clause", action="append", default=[], metavar="ID",
                    help="run only the tests of these clauses (repeat, or comma-separate: --clause eq:3,eq:6)")
    group.addoption("--spec-results", default=None,
                    help="write per-test results (clause, implementation, outcome, examples) to this JSON file")
    group.addoption("--min-lambda", default=None, metavar="LAMBDA",
                    help="audit λ = σ_r²/σ_Q² from LAMBDA to 1e3 only, for a variant meant for that range: the tests "
                         "that draw λ draw it there, the tests at a fixed smaller λ are skipped as outside the "
                         f"audited range (default: ${tolerances.MIN_LAMBDA_ENV}, else the contract's "
                         f"{tolerances.CONTRACT_MIN_LAMBDA:g})")


def pytest_configure(config):
    # the strategies and the skips read the minimum from the environment (tolerances.min_lambda)
    value = config.getoption("--min-lambda")
    if value is not None:
        try:
            tolerances.parse_min_lambda(value)
        except ValueError as err:
            raise pytest.UsageError(str(err)) from None
        os.environ[tolerances.MIN_LAMBDA_ENV] = str(value)
    else:
        try:
            tolerances.min_lambda()
        except ValueError as err:
            raise pytest.UsageError(f"${tolerances.MIN_LAMBDA_ENV}: {err}") from None


def _selected(config):
    cached = getattr(config, "_cvp_impls", None)
    if cached is not None:
        return cached
    spec = config.getoption("--impl")
    impls, unavailable = [], {}
    if spec == "all":
        for name in BUILTIN:
            try:
                impls.append((name, load_implementation(name)))
            except ImplementationNotFound as err:
                unavailable[name] = str(err)
    else:
        for name in (s.strip() for s in spec.split(",") if s.strip()):
            try:
                impls.append((name, deep_variants.variant_for_target(name)
                              if deep_variants.is_critic_loss_target(name) else load_implementation(name)))
            except ImplementationNotFound as err:
                raise pytest.UsageError(str(err)) from None
    config._cvp_impls = impls
    config._cvp_unavailable = unavailable
    return impls


def pytest_report_header(config):
    lines = ["cvp implementations under test: " + ", ".join(f"{n} ({type(i).__module__})" for n, i in _selected(config))]
    for name, why in config._cvp_unavailable.items():
        lines.append(f"cvp implementation {name} skipped: {why}")
    lines.append(f"hypothesis profile: {_profile_name()}")
    lines.append(f"audited range: λ = σ_r²/σ_Q² ∈ [{tolerances.min_lambda():g}, {tolerances.MAX_LAMBDA:g}]"
                 + (" (restricted by --min-lambda)" if tolerances.range_is_restricted() else " (the contract's)"))
    return lines


def _second_reading(name: str) -> bool:
    """A critic loss under its "mean" Bellman reduction (``critic-loss=PATH#mean``)."""
    return deep_variants.is_critic_loss_target(name) and deep_variants.parse_target(name)[1] != "sum"


def pytest_generate_tests(metafunc):
    if "impl" in metafunc.fixturenames:
        impls = _selected(metafunc.config)
        mark = metafunc.definition.get_closest_marker("clause")
        if mark is not None and set(mark.args) & set(VALIDATION_CLAUSES):
            # input validation is the wrapping's, the same under either reduction: checked once
            impls = [(n, i) for n, i in impls if not _second_reading(n)]
        metafunc.parametrize("impl", [i for _, i in impls], ids=[n for n, _ in impls])
    if "critic_loss" in metafunc.fixturenames:
        # tests of a deep critic loss itself (spec_tests/test_deep_critic_loss.py): the loss once, each
        # check runs both reductions; none for the tabular implementations (one skipped test, of no variant)
        losses = [(n, i) for n, i in _selected(metafunc.config)
                  if deep_variants.is_critic_loss_target(n) and not _second_reading(n)]
        params = [pytest.param(i, id=n) for n, i in losses] or [
            pytest.param(None, id="no-critic-loss", marks=pytest.mark.skip(reason="no critic loss under audit"))]
        metafunc.parametrize("critic_loss", params)


def _variant_of(item):
    """The implementation a test exercises (``impl``, or a deep critic loss's ``critic_loss``), or None."""
    callspec = getattr(item, "callspec", None)
    for key in ("impl", "critic_loss"):
        value = callspec.params.get(key) if callspec is not None else None
        if value is not None:
            return value
    return None


def _impl_name(item) -> str:
    impl = _variant_of(item)
    return impl.name if impl is not None else "reference"  # tests of the reference's own constructions


def pytest_runtest_setup(item):
    marks.CURRENT_NODEID[0] = item.nodeid
    mark = item.get_closest_marker("clause")
    impl = _variant_of(item)
    if mark is not None and impl is not None:
        missing = [m for m in mark.kwargs.get("needs", ()) if not callable(getattr(impl, m, None))]
        if missing:
            pytest.skip(f"{marks.NOT_PROVIDED}: {', '.join(missing)}")
    smallest = mark.kwargs.get("smallest_lambda") if mark is not None else None
    if smallest is not None and smallest < tolerances.min_lambda():
        pytest.skip(f"{marks.OUTSIDE_RANGE}: the test calls the implementation at λ = {smallest:g}, below "
                    f"--min-lambda {tolerances.min_lambda():g}")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--impl-only"):
        keep = [i for i in items if _variant_of(i) is not None]
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep
    wanted = {c.strip() for arg in config.getoption("--clause") for c in arg.split(",") if c.strip()}
    if wanted:
        for cid in wanted:
            try:
                get_clause(cid)
            except KeyError as err:
                raise pytest.UsageError(f"--clause: {err.args[0]}") from None
        keep = [i for i in items if wanted & set(getattr(i.get_closest_marker("clause"), "args", ()))]
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep
    for item in items:
        if item.path.parent.name == "spec_tests" and item.get_closest_marker("clause") is None \
                and item.get_closest_marker("suite") is None:
            raise pytest.UsageError(f"spec test {item.nodeid} names no clause: decorate it with @clause(...) "
                                    "(or @pytest.mark.suite for a test of the suite itself)")


_RESULTS: dict[str, dict] = {}
#: tests of an implementation that a selection (-k, -m, --clause) left out: a partial run
_DESELECTED: list[dict] = []


def pytest_deselected(items):
    for item in items:
        mark = item.get_closest_marker("clause")
        if mark is not None and _variant_of(item) is not None:
            _DESELECTED.append({"nodeid": item.nodeid, "clauses": list(mark.args), "impl": _impl_name(item),
                                "needs": list(mark.kwargs.get("needs", ()))})
COUNTEREXAMPLE_MARKERS = ("Falsifying example:", "Failing test case:")


def pytest_runtest_logreport(report):
    item_info = _RESULTS.get(report.nodeid)
    if item_info is None:
        return
    if report.when == "call" or (report.when == "setup" and report.outcome != "passed"):
        item_info["outcome"] = report.outcome
        item_info["duration_s"] = round(item_info.get("duration_s", 0.0) + report.duration, 4)
        if report.user_properties:
            item_info["properties"] = dict(report.user_properties)
        if report.skipped:
            item_info["reason"] = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        elif report.failed:
            text = report.longreprtext
            item_info["failure"] = text[-6000:]
            if checks.FAILED_CALLS.get(report.nodeid):
                # the minimal failing calls of plain check functions (spec_tests/checks.py)
                item_info["counterexamples"] = checks.FAILED_CALLS[report.nodeid]
            # Hypothesis prints "Falsifying example:" (older releases) or "Failing test case:"
            for marker in COUNTEREXAMPLE_MARKERS:
                if marker in text:
                    block = text[text.index(marker):].split("\n\n")[0][:4000]
                    # drop pytest's "E   " margin so that the example pastes as Python
                    item_info["counterexample"] = "\n".join(re.sub(r"^E {0,7}", "", line) for line in block.splitlines())
                    break


def pytest_collection_finish(session):
    for item in session.items:
        mark = item.get_closest_marker("clause")
        _RESULTS[item.nodeid] = {
            "nodeid": item.nodeid,
            "clauses": list(mark.args) if mark else [],
            "needs": list(mark.kwargs.get("needs", ())) if mark else [],
            **({"smallest_lambda": mark.kwargs["smallest_lambda"]} if mark and "smallest_lambda" in mark.kwargs else {}),
            "impl": _impl_name(item),
            "outcome": "not run",
        }


def pytest_sessionfinish(session, exitstatus):
    path = session.config.getoption("--spec-results")
    if not path:
        return
    for nodeid, info in _RESULTS.items():
        info["examples"] = marks.EXAMPLE_COUNTS.get(nodeid, 1 if info["outcome"] in ("passed", "failed") else 0)
        info["domain"] = domain.as_json(nodeid)
    meta = {
        "commit": git_commit(),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "hypothesis_profile": _profile_name(),
        "hypothesis_version": hypothesis.__version__,
        "python": platform.python_version(),
        "versions": package_versions(),
        # set by the nox sessions that install with the constraints file (noxfile.py)
        "constraints": os.environ.get("CVP_CONSTRAINTS"),
        "implementations": {n: type(i).__module__ for n, i in _selected(session.config)},
        "unavailable": getattr(session.config, "_cvp_unavailable", {}),
        "exitstatus": int(exitstatus),
        # the range of λ = σ_r²/σ_Q² audited (a restricted audit: --min-lambda)
        "min_lambda": tolerances.min_lambda(),
        "max_lambda": tolerances.MAX_LAMBDA,
        "deselected": _DESELECTED,
    }
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump({"meta": meta, "tests": list(_RESULTS.values())}, fh, indent=1)
