"""The registry is complete: every clause has a test, every test cites a known clause,
every erratum has its test, and every function a clause names exists."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import spec_tests
from reference.clauses import CLAUSES, VALIDATION_CLAUSES
from reference.errata import ERRATA


def _spec_test_functions():
    for info in pkgutil.iter_modules(spec_tests.__path__):
        if info.name.startswith("test_"):
            module = importlib.import_module(f"spec_tests.{info.name}")
            for name, fn in inspect.getmembers(module, inspect.isfunction):
                if name.startswith("test_") and fn.__module__ == module.__name__:
                    yield module.__name__, name, fn


def _cited(fn) -> set[str]:
    return {cid for mark in getattr(fn, "pytestmark", []) if mark.name == "clause" for cid in mark.args}


@pytest.mark.suite
def test_registry_every_clause_has_a_test():
    cited = set().union(*(_cited(fn) for _, _, fn in _spec_test_functions()))
    missing = sorted((set(CLAUSES) | set(VALIDATION_CLAUSES)) - cited)
    assert not missing, f"registered clauses without a spec test: {missing}"


@pytest.mark.suite
def test_registry_every_test_cites_a_known_clause():
    for module, name, fn in _spec_test_functions():
        if any(m.name == "suite" for m in getattr(fn, "pytestmark", [])):
            continue
        cited = _cited(fn)
        assert cited, f"{module}.{name} cites no clause"
        known = set(CLAUSES) | set(VALIDATION_CLAUSES)
        assert cited <= known, f"{module}.{name} cites unknown clauses {sorted(cited - known)}"


@pytest.mark.suite
def test_registry_every_erratum_has_its_test():
    tests = {f"{module.replace('.', '/')}.py::{name}" for module, name, _ in _spec_test_functions()}
    for erratum in ERRATA:
        assert erratum.clause in CLAUSES, erratum.id
        assert erratum.test in tests, f"erratum {erratum.id} names a missing test {erratum.test}"


@pytest.mark.suite
def test_registry_clause_functions_exist():
    for clause in [*CLAUSES.values(), *VALIDATION_CLAUSES.values()]:
        for path in clause.functions:
            module, _, attr = path.rpartition(".")
            assert callable(getattr(importlib.import_module(module), attr)), (clause.id, path)
