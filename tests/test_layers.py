"""The code's layers, lowest first: the contract and its validation; ``reference/``; the
framework-free deep core (``impls/common/``); the torch and jax implementations; experiments and
reports. A lower layer imports nothing of a higher one: checked here by what importing it loads
(tests/test_structure.py checks the import graph itself: no cycle, no module over 700 lines)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def _loaded(modules: list[str]) -> set[str]:
    code = (f"import importlib, json, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out))


def test_reference_and_the_contract_import_nothing_of_impls():
    loaded = _loaded(["reference", "reference.contract", "reference.validation", "reference.impl",
                      "reference.clauses", "reference.errata"])
    assert not {m for m in loaded if m == "impls" or m.startswith("impls.")}


@pytest.mark.parametrize("framework", ["torch", "jax"])
def test_the_deep_core_imports_no_framework(framework):
    loaded = _loaded(["impls.common.training", "impls.common.deep_configs", "impls.common.preprocess",
                      "impls.common.deep_errata"])
    assert framework not in loaded
    assert not {m for m in loaded if m.startswith(("impls.torch_impl", "impls.jax_impl"))}


def test_the_old_import_paths_hand_on_the_same_objects():
    import impls.contract
    import impls.validation
    import reference.contract
    import reference.validation
    from impls.common.deep_configs import build_configs
    from impls.train import build_configs as from_the_cli

    assert impls.contract.load_implementation is reference.contract.load_implementation
    assert impls.validation.validate_inputs is reference.validation.validate_inputs
    assert impls.validation.CHECKS is reference.validation.CHECKS
    assert from_the_cli is build_configs
    for name in ("reference", "torch", "jax", "reference.impl:IMPLEMENTATION"):
        assert isinstance(impls.contract.load_implementation(name).name, str)


def test_frameworks_plug_in_through_the_registry():
    from impls.common import training

    assert set(training.FRAMEWORKS) >= {"torch", "jax"}
    for name in training.FRAMEWORKS:
        entry = training.framework(name)
        for attr in ("make_agent", "num_threads", "save_checkpoint", "load_checkpoint", "digest_leaf"):
            assert callable(getattr(entry, attr)), (name, attr)
    with pytest.raises(ValueError, match="unknown framework"):
        training.framework("nope")


def test_a_registered_framework_is_a_valid_run_setting(monkeypatch):
    from impls.common import deep_configs as dc
    from impls.common import training

    monkeypatch.setitem(training.FRAMEWORKS, "torch_again", training.FRAMEWORKS["torch"])
    monkeypatch.setitem(dc._CHOICES, "framework", dc._CHOICES["framework"])
    with pytest.raises(ValueError, match="framework must be one of"):
        dc.validate(dc.apply_overrides(dc.RunConfig(), {"framework": "torch_again"}))
    training.register_framework("torch_again", training.FRAMEWORKS["torch"])
    dc.validate(dc.apply_overrides(dc.RunConfig(), {"framework": "torch_again"}))
    assert training.framework("torch_again") is training.framework("torch")
