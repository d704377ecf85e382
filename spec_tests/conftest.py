"""Spec-suite plumbing: implementation selection, Hypothesis profiles, results file.

    pytest spec_tests                          # every built-in implementation that imports
    pytest spec_tests --impl torch             # one (or a comma-separated list)
    pytest spec_tests --impl my_pkg.mod:IMPL   # a third-party variant
    pytest spec_tests --hypothesis-profile ci  # ci (derandomised), dev (quick), thorough
    pytest spec_tests --spec-results out.json  # per-test clause / outcome / example counts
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
from impls.contract import BUILTIN, ImplementationNotFound, load_implementation
from reference.clauses import get_clause
from spec_tests import checks, deep_variants, domain, marks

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
                impls.append((name, deep_variants.critic_loss_variant(name[len(deep_variants.PREFIX):])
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
    return lines


def pytest_generate_tests(metafunc):
    if "impl" in metafunc.fixturenames:
        impls = _selected(metafunc.config)
        metafunc.parametrize("impl", [i for _, i in impls], ids=[n for n, _ in impls])


def _impl_name(item) -> str:
    callspec = getattr(item, "callspec", None)
    if callspec is not None and "impl" in callspec.params:
        return callspec.params["impl"].name
    return "reference"  # tests of the reference's own constructions


def pytest_runtest_setup(item):
    marks.CURRENT_NODEID[0] = item.nodeid
    mark = item.get_closest_marker("clause")
    impl = getattr(item, "callspec", None) and item.callspec.params.get("impl")
    if mark is not None and impl is not None:
        missing = [m for m in mark.kwargs.get("needs", ()) if not callable(getattr(impl, m, None))]
        if missing:
            pytest.skip(f"{marks.NOT_PROVIDED}: {', '.join(missing)}")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--impl-only"):
        keep = [i for i in items if "impl" in getattr(getattr(i, "callspec", None), "params", {})]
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
        if mark is not None and "impl" in getattr(getattr(item, "callspec", None), "params", {}):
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
        "deselected": _DESELECTED,
    }
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump({"meta": meta, "tests": list(_RESULTS.values())}, fh, indent=1)
