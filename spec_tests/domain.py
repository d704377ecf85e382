"""What the strategies drew: the domain each spec test was actually checked on.

For every Hypothesis example a clause test runs to completion (an example rejected by
``assume`` is not counted), :func:`record` notes the features that decide which case of
the paper's statement it exercises:

* γ (0, or a value in (0, 1));
* whether the data hold a terminal transition (γ_i = 0 in Eq. 1);
* whether the data repeat a state-action pair (App. B assumes they do not);
* |A|, the number of actions per state (tabular problems; continuous ones: "continuous").

The conformance report merges these per clause into its "domain tested" column and sets
them beside the γ range the paper states the clause for (``Clause.gamma_domain``).
"""

from __future__ import annotations

import collections

from reference.mdp import TabularDataset, TabularMDP

#: pytest node id -> {"gammas": set, "terminals": set, "duplicates": set, "n_actions": set}
DRAWN: dict[str, dict[str, set]] = collections.defaultdict(
    lambda: {"gammas": set(), "terminals": set(), "duplicates": set(), "n_actions": set()})


def _dataset_features(cell: dict, dataset: TabularDataset) -> None:
    cell["terminals"].add(any(dataset.terminals))
    pairs = list(zip(dataset.states, dataset.actions))
    cell["duplicates"].add(len(set(pairs)) < len(pairs))
    cell["n_actions"].add(dataset.n_actions)


def record(nodeid: str, kwargs: dict) -> None:
    """Note the domain features of one example's arguments (problems, MDPs, a bare γ)."""
    from spec_tests.strategies import (  # here: strategies imports marks, marks imports us
        GPProblem,
        TabularProblem,
    )

    cell = DRAWN[nodeid]
    items = list(kwargs.items())
    while items:
        name, value = items.pop(0)
        if isinstance(value, tuple) and not isinstance(value, (TabularProblem, GPProblem)):
            items.extend((name, v) for v in value if isinstance(v, (TabularMDP, TabularDataset)))  # (mdp, dataset)
        elif isinstance(value, TabularDataset):
            _dataset_features(cell, value)
        elif isinstance(value, TabularProblem):
            cell["gammas"].add(value.gamma)
            _dataset_features(cell, value.dataset)
        elif isinstance(value, GPProblem):
            cell["gammas"].add(value.gamma)
            cell["terminals"].add(any(value.terminals))
            pairs = list(zip(value.states, value.actions))
            cell["duplicates"].add(len(set(pairs)) < len(pairs))
            cell["n_actions"].add("continuous")
        elif isinstance(value, TabularMDP):
            cell["gammas"].add(value.gamma)
            cell["n_actions"].add(value.n_actions)
        elif name == "gamma" and isinstance(value, float):
            cell["gammas"].add(value)


def as_json(nodeid: str) -> dict | None:
    """The features drawn by one test, JSON-ready (None when it drew no problem)."""
    cell = DRAWN.get(nodeid)
    if cell is None or not any(cell.values()):
        return None
    return {key: sorted(values, key=str) for key, values in cell.items()}


def merge(cells: list[dict]) -> dict[str, set]:
    out = {"gammas": set(), "terminals": set(), "duplicates": set(), "n_actions": set()}
    for cell in cells:
        for key, values in out.items():
            values.update(cell.get(key, ()))
    return out


def _both(values: set, yes: str, no: str) -> str:
    if values == {True, False}:
        return f"{yes} and {no}"
    return yes if True in values else no if False in values else "—"


def describe(merged: dict[str, set]) -> str:
    """One cell of the report: 'γ: 0, 0.30–0.95; terminals: with and without; ...'."""
    if not any(merged.values()):
        return "fixed examples only"
    gammas = sorted(merged["gammas"])
    positive = [g for g in gammas if g > 0]
    parts = (["0"] if 0.0 in gammas else []) + ([f"{positive[0]:.2f}–{positive[-1]:.2f}" if len(positive) > 1
                                                  else f"{positive[0]:.2f}"] if positive else [])
    discrete = sorted(v for v in merged["n_actions"] if v != "continuous")
    actions = ", ".join(str(v) for v in discrete) + (", continuous" if "continuous" in merged["n_actions"] and discrete
                                                    else "continuous" if "continuous" in merged["n_actions"] else "")
    # (no "|" in the text: it is a markdown table cell)
    return (f"γ: {', '.join(parts) or '—'}; terminals: {_both(merged['terminals'], 'with', 'without')}; "
            f"duplicates: {_both(merged['duplicates'], 'with', 'without')}; actions per state: {actions or '—'}")


def gamma_gaps(merged: dict[str, set], paper_domain: str) -> list[str]:
    """Parts of the paper's γ range ('[0, 1)', '(0, 1)' or '{0}') that no example drew."""
    gammas = merged["gammas"]
    gaps = []
    if paper_domain in ("[0, 1)", "{0}") and 0.0 not in gammas:
        gaps.append("γ = 0")
    if paper_domain in ("[0, 1)", "(0, 1)") and not any(g > 0 for g in gammas):
        gaps.append("γ > 0")
    return gaps
