"""What the strategies drew: the domain each spec test was actually checked on.

For every Hypothesis example a clause test runs to completion (an example rejected by
``assume`` is not counted), :func:`record` notes the features that decide which case of
the paper's statement it exercises:

* γ (0, or a value in (0, 1));
* whether the data hold a terminal transition (γ_i = 0 in Eq. 1);
* whether the data repeat a state-action pair (App. B assumes they do not);
* |A|, the number of actions per state (tabular problems; continuous ones: "continuous");
* |S| and N = |D|, the number of states and of transitions (N = 0: the empty dataset);
* whether some bootstrapped transition has π(s'_i) ≠ π(s_i) (``next_action``), where an
  implementation that evaluates Q(s'_i, π(s_i)) gets other residuals than Eq. 1's.

:data:`REQUIRED` names the features a clause's strategies must reach (``test_domain.py``).

The conformance report merges these per clause into its "domain tested" column and sets
them beside the γ range the paper states the clause for (``Clause.gamma_domain``).
"""

from __future__ import annotations

import collections

from reference.mdp import TabularDataset, TabularMDP
from spec_tests.strategies import GPProblem, TabularProblem, next_action_matters

#: pytest node id -> {"gammas": set, "terminals": set, "duplicates": set, "n_actions": set}
FEATURES = ("gammas", "terminals", "duplicates", "n_actions", "n_states", "n_transitions", "next_action")
DRAWN: dict[str, dict[str, set]] = collections.defaultdict(lambda: {key: set() for key in FEATURES})

#: what every tabular clause's strategies must draw: a single state and a single action (the
#: smallest MDPs, where an implementation's special cases hide)
TABULAR_EDGES = {"n_states": 1, "n_actions": 1}
#: clauses stated for any dataset, the empty one included (the posterior is then the prior)
EMPTY_DATASET_CLAUSES = ("eq:1", "eq:5", "eq:6", "eq:8", "claim:5")
#: clause -> {feature: value its strategies must draw at least once}
REQUIRED: dict[str, dict] = {cid: {"n_transitions": 0} for cid in EMPTY_DATASET_CLAUSES}
REQUIRED["eq:1"]["next_action"] = True


def _dataset_features(cell: dict, dataset: TabularDataset) -> None:
    cell["terminals"].add(any(dataset.terminals))
    pairs = list(zip(dataset.states, dataset.actions))
    cell["duplicates"].add(len(set(pairs)) < len(pairs))
    cell["n_actions"].add(dataset.n_actions)
    cell["n_states"].add(dataset.n_states)
    cell["n_transitions"].add(len(dataset))


def record(nodeid: str, kwargs: dict) -> None:
    """Note the domain features of one example's arguments (problems, MDPs, a bare γ)."""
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
            cell["next_action"].add(next_action_matters(value))
        elif isinstance(value, GPProblem):
            cell["gammas"].add(value.gamma)
            cell["terminals"].add(any(value.terminals))
            pairs = list(zip(value.states, value.actions))
            cell["duplicates"].add(len(set(pairs)) < len(pairs))
            cell["n_actions"].add("continuous")
        elif isinstance(value, TabularMDP):
            cell["gammas"].add(value.gamma)
            cell["n_actions"].add(value.n_actions)
            cell["n_states"].add(value.n_states)
        elif name == "gamma" and isinstance(value, float):
            cell["gammas"].add(value)


def as_json(nodeid: str) -> dict | None:
    """The features drawn by one test, JSON-ready (None when it drew no problem)."""
    cell = DRAWN.get(nodeid)
    if cell is None or not any(cell.values()):
        return None
    return {key: sorted(values, key=str) for key, values in cell.items()}


def merge(cells: list[dict]) -> dict[str, set]:
    out = {key: set() for key in FEATURES}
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
    sizes = ""
    if merged.get("n_states"):
        sizes += f"; states: {_span(merged['n_states'])}"
    if merged.get("n_transitions"):
        sizes += f"; transitions N: {_span(merged['n_transitions'])}"
    # (no "|" in the text: it is a markdown table cell)
    return (f"γ: {', '.join(parts) or '—'}; terminals: {_both(merged['terminals'], 'with', 'without')}; "
            f"duplicates: {_both(merged['duplicates'], 'with', 'without')}; actions per state: {actions or '—'}"
            + sizes)


def _span(values: set) -> str:
    low, high = min(values), max(values)
    return f"{low}" if low == high else f"{low}–{high}"


def required_gaps(merged: dict[str, set], clause_id: str, tabular: bool) -> list[str]:
    """The edge cases a clause's strategies must reach (|S| = 1, |A| = 1 for a tabular clause;
    the features in :data:`REQUIRED`) that no example drew."""
    wanted = dict(TABULAR_EDGES) if tabular else {}
    wanted.update(REQUIRED.get(clause_id, {}))
    return [f"{key} = {value}" for key, value in wanted.items() if value not in merged.get(key, set())]


def gamma_gaps(merged: dict[str, set], paper_domain: str) -> list[str]:
    """Parts of the paper's γ range ('[0, 1)', '(0, 1)' or '{0}') that no example drew."""
    gammas = merged["gammas"]
    gaps = []
    if paper_domain in ("[0, 1)", "{0}") and 0.0 not in gammas:
        gaps.append("γ = 0")
    if paper_domain in ("[0, 1)", "(0, 1)") and not any(g > 0 for g in gammas):
        gaps.append("γ > 0")
    return gaps
