"""The strategies cover the paper's domain: every clause stated for γ ∈ [0, 1) is drawn at
γ = 0 and at γ > 0 (and one stated for γ = 0 alone at γ = 0); every tabular clause at |S| = 1
and |A| = 1; the clauses stated for any dataset at N = 0; Eq. 1 where π(s'_i) ≠ π(s_i) matters.

The conformance report's "domain tested" column shows what the examples that ran drew;
this test makes a gap fail the suite instead of only showing in the report. It replays
each clause test's strategies under the `ci` profile's settings with the test body
replaced by a recorder, so it sees exactly what the strategies offer (before any
``assume`` in the body).
"""

from __future__ import annotations

import contextlib
import inspect

import pytest
from hypothesis import Phase, settings

from reference.clauses import CLAUSES
from reference.impl import IMPLEMENTATION
from spec_tests import deep_variants, domain
from spec_tests.test_registry import _cited, _spec_test_functions

#: the deep critic loss the critic-loss tests draw their domain with (spec_tests/test_deep_critic_loss.py)
TORCH_CRITIC_LOSS = "impls.torch_impl.deep.regularisers:cvp_critic_loss"


@contextlib.contextmanager
def _recording(fn, key: str):
    """Run ``fn``'s strategies only: its body just records the drawn arguments."""
    handle = fn.hypothesis
    inner, baked = handle.inner_test, fn._hypothesis_internal_use_settings

    def record(*args, **kwargs):
        domain.record(key, kwargs)

    handle.inner_test = record
    fn._hypothesis_internal_use_settings = settings(settings.get_profile("ci"), phases=[Phase.generate])
    try:
        yield
    finally:
        handle.inner_test, fn._hypothesis_internal_use_settings = inner, baked


@pytest.mark.suite
def test_every_clause_is_drawn_on_the_gamma_range_the_paper_states():
    drawn: dict[str, list[dict]] = {cid: [] for cid in CLAUSES}
    for module, name, fn in _spec_test_functions():
        clauses = _cited(fn) & set(CLAUSES)
        if not clauses or getattr(fn, "hypothesis", None) is None or module.endswith("test_domain"):
            continue
        key = f"static::{module}.{name}"
        parameters = inspect.signature(fn).parameters
        with _recording(fn, key):
            if "critic_loss" in parameters:          # a deep critic loss's own tests: the trainers' torch loss
                fn(critic_loss=deep_variants.critic_loss_variant(TORCH_CRITIC_LOSS))
            elif "impl" in parameters:
                fn(impl=IMPLEMENTATION)
            else:
                fn()
        for cid in clauses:
            drawn[cid].append({k: set(v) for k, v in domain.DRAWN.pop(key, {}).items()})
    gaps = {cid: domain.gamma_gaps(domain.merge(cells), CLAUSES[cid].gamma_domain)
            for cid, cells in drawn.items() if cells}
    gaps = {cid: g for cid, g in gaps.items() if g}
    assert not gaps, f"clauses whose strategies never draw part of the paper's γ range: {gaps}"
    edges = {cid: domain.required_gaps(merged, cid, tabular=bool(merged["n_states"]))
             for cid, merged in ((cid, domain.merge(cells)) for cid, cells in drawn.items() if cells)}
    edges = {cid: g for cid, g in edges.items() if g}
    assert not edges, ("clauses whose strategies never draw an edge case they are stated for "
                       f"(|S| = 1 and |A| = 1 for every tabular clause; domain.REQUIRED): {edges}")
    assert set(domain.REQUIRED) <= set(drawn), "domain.REQUIRED names a clause no test draws for"
