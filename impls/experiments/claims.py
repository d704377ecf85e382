"""The claims engine: a paper claim is data, decided by a named rule.

A **claim** is a dict: its ``id``, the paper's statement and number, the ``rule`` that decides
it and the rule's parameters (which runs, which threshold). The GP experiment's claims are in
``impls/paper/gp_claims.json`` (``checks``), the D4RL profiles' in ``configs/d4rl/*.yaml``
(``claims``). A **rule** is a function ``rule(claim, evidence) -> [row, ...]`` registered under
its name with :func:`rule`; the GP rules are in :mod:`impls.experiments.gp_report_claims`, the D4RL
rules in :mod:`impls.experiments.d4rl_report_claims`. Every rule returns rows of one shape
(:data:`ROW_KEYS`): what is claimed, the paper's number, ours, the runs it comes from (seeds x
steps) and the verdict.

To add a rule: write the function next to its experiment's report, decorate it with
``@claims.rule("name")``, and name it in a claim's ``rule``. A claim whose rule is unknown is
refused with the known names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

#: the keys of every row a rule returns: the claim's id, what is claimed, the paper's number, ours,
#: the runs it comes from (seeds x steps), the verdict ("yes", "no", "not run (...)", ...), details
ROW_KEYS = ("id", "claim", "paper", "we_get", "runs", "reproduced", "details")
#: the third verdict, beside "yes" and "no": the runs cannot decide the claim (followed by why)
NOT_DECIDED = "not decided"

RULES: dict[str, Callable] = {}


@dataclass
class Evidence:
    """What a rule reads: the run records by run id, the plan (the runs that should exist), the
    experiment's configs by name, and the bootstrap repetitions of interval estimates."""

    runs: dict
    plan: list = field(default_factory=list)
    configs: dict = field(default_factory=dict)
    reps: int | None = None


def rule(name: str):
    """Register ``function(claim, evidence) -> list of rows`` as the rule ``name``."""
    def register(function: Callable) -> Callable:
        if name in RULES and RULES[name] is not function:
            raise ValueError(f"claim rule {name!r} is defined twice ({RULES[name].__module__}, {function.__module__})")
        RULES[name] = function
        return function
    return register


def row(claim: dict, *, text: str | None = None, paper="", we_get="—", runs="—", reproduced="—",
        details=None) -> dict:
    """One row of a claims table (the keys of :data:`ROW_KEYS`)."""
    return {"id": claim.get("id", ""), "claim": text if text is not None else claim.get("claim", claim.get("id", "")),
            "paper": paper, "we_get": we_get, "runs": runs, "reproduced": reproduced, "details": list(details or [])}


def evaluate(claim: dict, evidence: Evidence) -> list[dict]:
    """The rows of ``claim``, decided by its rule; ValueError for a claim without a known rule."""
    name = claim.get("rule")
    if name not in RULES:
        raise ValueError(f"claim {claim.get('id')!r}: unknown rule {name!r} (known: {', '.join(sorted(RULES))})")
    rows = RULES[name](claim, evidence)
    for r in rows:
        missing = [k for k in ROW_KEYS if k not in r]
        if missing:
            raise TypeError(f"rule {name!r} returned a row without {missing} (use claims.row)")
    return rows


def evaluate_all(claims: list[dict], evidence: Evidence) -> list[dict]:
    """Every claim's rows, in the claims' order."""
    return [r for c in claims for r in evaluate(c, evidence)]
