"""Audit a CVP variant against the paper: run the spec suite on it and write a report.

    cvp-audit TARGET [--profile ci|quick|dev|thorough] [-k EXPR] [--clause ID] [--name NAME]
              [--min-lambda LAMBDA] [--out-dir reports/audit] [-- PYTEST ARGS]
    nox -s audit -- TARGET [options] [-- PYTEST ARGS]
    cvp-audit --new tabular|critic-loss|agent FILE     (a starting file that conforms as written)

TARGET is the variant's import path, ``package.module:ATTRIBUTE`` (the current directory is
importable), or a built-in name (reference, torch, jax). Options and TARGET go in any order;
anything after ``--`` is passed to pytest unchanged.

The variant is any object with a ``name`` and some of the contract's methods
(``reference/contract.py``). Before any test runs, the audit reports attributes that look like
misspelled contract methods and contract methods whose signatures the suite cannot call.
Only the tests that exercise an implementation run (the reference's own constructions are
checked by ``nox -s spec``). The report lists every clause as pass / FAIL / not provided /
not run, and for each failure what went wrong (the quantity, the values, the tolerance and
their ratio, or the exception raised) and a counter-example that runs as pasted.

Fragile is not wrong. The contract asks for Eq. 3 and Eq. 6 to be accurate for every λ = σ_r²/σ_Q²
in [1e-300, 1e3] (the paper's σ_r → 0 limits need the small end). A variant that fails an
accuracy-over-λ clause but passes the same check on the same inputs at well-conditioned λ has the
right equation and a numerically fragile solve (the normal equations, a Cholesky factor): its
verdict says so -- the λ below which accuracy is lost, found by bisection, the λ at which it raises,
the likely cause -- and the exit status stays 1. ``--min-lambda LAMBDA`` audits the range such a
variant is meant for, λ ∈ [LAMBDA, 1e3]: tests draw λ there and tests at a fixed smaller λ (the
λ → 0 limits) are not run. The report's first lines state the range audited, so a restricted audit
cannot pass for a full one.

Float32 is not wrong either. A critic loss that computes in float32 (``cvp-audit --critic-loss``;
``deep_variants._CriticLossVariant.precision``) is judged at float32 tolerances derived from float32
rounding of each check's inputs -- the same check on the project's own loss computed in float32 says
how far rounding alone takes a correct loss there (``spec_tests/checks.py``: ``Float32Judge``) -- and
the report's first lines say so: "conforms up to float32 rounding" (exit 0) or, beyond that, wrong in
any precision (exit 1). A float64 loss is judged at the float64 tolerances.

Exit status: 0 the variant conforms on every clause that ran; 1 it breaks a clause; 2 a usage
error, an import error, or nothing to audit (no contract method, or a selection that ran no
test).
"""

from __future__ import annotations

import argparse
import difflib
import inspect
import math
import os
import re
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

from reference.clauses import CLAUSES, VALIDATION_CLAUSES
from reference.contract import BUILTIN, METHODS, CVPImplementation, load_implementation, provided_methods
from spec_tests import deep_variants, tolerances
from spec_tests.counterexamples import REFERENCE_IMPORT, snippet, variant_import
from spec_tests.marks import OUTSIDE_RANGE
from spec_tests.tools import skeletons
from spec_tests.tools.conformance_report import clause_status, load_results, render_cell, versions_line

PROFILES = ("ci", "quick", "dev", "thorough")
DEFAULT_OUT_DIR = Path("reports/audit")
USAGE = ("cvp-audit TARGET | --critic-loss PKG.MOD:FN | --agent PKG.MOD:FACTORY [options] [-- PYTEST ARGS]; "
         "cvp-audit --new tabular|critic-loss|agent FILE writes a starting file")


class UsageError(Exception):
    """Bad arguments, an unimportable variant, or nothing to audit: exit status 2."""


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "variant"


# ------------------------------------------------------------- contract check

def _protocol_call(method: str) -> tuple[int, list[str]]:
    """How the suite calls a contract method: (number of positional arguments, keyword names)."""
    params = list(inspect.signature(getattr(CVPImplementation, method)).parameters.values())[1:]  # drop self
    positional = [p for p in params if p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD]
    keywords = [p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY]
    return len(positional), keywords


def _protocol_text(method: str) -> str:
    params = list(inspect.signature(getattr(CVPImplementation, method)).parameters)[1:]
    n_pos, keywords = _protocol_call(method)
    return f"{method}({', '.join(params[:n_pos])}, *, {', '.join(keywords)})"


def contract_problems(impl) -> list[str]:
    """Attributes that look like contract methods but are not, and contract methods whose
    signature does not accept the call the suite makes (checked without running them)."""
    problems = []
    for attr in sorted(a for a in dir(impl) if not a.startswith("_") and a != "name"):
        if attr in METHODS:
            continue
        close = difflib.get_close_matches(attr.lower(), METHODS, n=1, cutoff=0.8)
        if close:
            problems.append(f"`{attr}` is not a contract method -- did you mean `{close[0]}`? The clauses that "
                            f"need `{close[0]}` are reported not provided.")
    for method in METHODS:
        value = getattr(impl, method, None)
        if value is None:
            continue
        if not callable(value):
            problems.append(f"`{method}` is a {type(value).__name__}, not a method; the clauses that need it are "
                            "reported not provided.")
            continue
        try:
            sig = inspect.signature(value)
        except (TypeError, ValueError):
            continue  # a builtin or C function: nothing to compare
        n_pos, keywords = _protocol_call(method)
        try:
            sig.bind(*range(n_pos), **dict.fromkeys(keywords))
        except TypeError as why:
            params = sig.parameters
            takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
            unknown = [k for k in keywords if k not in params and not takes_any]
            extra = [n for n, p in params.items() if p.default is inspect.Parameter.empty
                     and p.kind is inspect.Parameter.KEYWORD_ONLY and n not in keywords]
            details = [f"it does not accept {', '.join(f'`{k}`' for k in unknown)}" if unknown else "",
                       f"it requires {', '.join(f'`{k}`' for k in extra)}, which the contract does not pass"
                       if extra else ""]
            detail = "; ".join(d for d in details if d) or str(why)
            problems.append(f"`{method}{sig}` does not match the contract `{_protocol_text(method)}`: {detail}. "
                            "Its clauses will fail with TypeError.")
    return problems


# ------------------------------------------------------------------- report

def _test_name(test: dict) -> str:
    return test["nodeid"].split("::", 1)[1].split("[")[0]


def _failure_summary(tests: list[dict]) -> str:
    """Why a clause failed, in a few words: the exceptions raised, the worst ratio to tolerance (for a
    critic loss, per reading: 'bellman_reduction "mean": ...')."""
    labels = list(dict.fromkeys(t.get("reading", "") for t in tests))
    if labels != [""]:
        parts = [(f"{label}: " if label else "") + _failure_summary([{**t, "reading": ""} for t in tests
                                                                     if t.get("reading", "") == label])
                 for label in labels]
        return "; ".join(p for p in parts if not p.endswith(": "))
    records = [r for t in tests for r in t.get("counterexamples", [])]
    raised = sorted({r["error"] for r in records if r["kind"] == "raised"})
    ratios = [r["ratio"] for r in records if r["kind"] == "wrong value" and r.get("ratio") is not None]
    parts = [f"raised {e}" for e in raised]
    if ratios:
        parts.append(f"wrong value, up to {max(ratios):.2g}× tolerance")
    elif any(r["kind"] == "wrong value" for r in records):
        parts.append("wrong value")
    return "; ".join(parts)


def _not_run(meta: dict, tests: list[dict], impl) -> list[str]:
    """Clauses the variant provides whose every test a selection left out (or -x stopped)."""
    ran = {c for t in tests if t["outcome"] != "not run" for c in t["clauses"]}
    left_out = meta.get("deselected", []) + [t for t in tests if t["outcome"] == "not run"]
    provided = set(provided_methods(impl))
    return sorted({c for d in left_out for c in d["clauses"]
                   if c in CLAUSES and c not in ran and set(d.get("needs", ())) <= provided}, key=list(CLAUSES).index)


def _input_validation_section(tests: list[dict], cells, name: str) -> list[str]:
    """Input validation (spec_tests/test_validation.py), apart from the paper's clauses: which
    contract methods reject malformed input with a clear ValueError, and each malformed input
    that was not rejected (one line: method, defect, what the variant did)."""
    rows = [(c, cells[c.id, name]) for c in VALIDATION_CLAUSES.values() if (c.id, name) in cells]
    if not rows:
        return []
    bad = [c.method for c, cell in rows if cell["failed"]]
    summary = ("Returns results or crashes for malformed input in: " + ", ".join(f"`{m}`" for m in bad) if bad
               else "Rejects every malformed input tried with a clear error.")
    out = ["", "## Input validation", "",
           ("Not a clause of the paper (it does not change the verdict above): malformed input -- one defect at "
            "a time -- must raise a ValueError naming the argument, never return a result."), "",
           f"**{summary}**", "", "| contract method | result |", "|---|---|"]
    out += [f"| `{c.method}` | {render_cell(cell)} |" for c, cell in rows]
    lines = []
    for t in tests:
        if t["outcome"] == "failed" and t["clauses"] and t["clauses"][0] in VALIDATION_CLAUSES:
            found = re.search(r"(\w+ \(.+?\): (returned|raised|the ValueError)[^\n]*)", t.get("failure", ""))
            lines.append(found.group(1) if found else f"`{_test_name(t)}` failed")
    if lines:
        out += ["", "Malformed inputs not rejected (one defect each; `DEFECTS` in `spec_tests/strategies.py`):", ""]
        out += [f"- {line}" for line in lines]
    return out


#: what a detached TD target means, said once in a critic-loss report
DETACHED = ("gradient equals the semi-gradient: the TD target is detached; under target-network training this is "
            "the same update")
#: the clauses a detached target makes fail under the full-gradient reading (the gradient and Eq. 8's fit)
_SEMI_GRADIENT_CLAUSES = {"alg:2", "eq:8", "claim:5"}


def _only_the_semi_gradient(failed: list[dict], tests: list[dict]) -> bool:
    """Whether these full-gradient failures are exactly those of a loss whose gradient is the semi-gradient:
    each is Alg. 2's gradient or Eq. 8's fit (never a loss value, nor the twin stack), and the target-network
    reading (alg:2-target) ran and passed."""
    target = [t for t in tests if "alg:2-target" in t["clauses"] and t["outcome"] in ("passed", "failed")]
    if not target or any(t["outcome"] == "failed" for t in target):
        return False
    for t in failed:
        if not set(t["clauses"]) <= _SEMI_GRADIENT_CLAUSES or "deep_critic_loss" in t["nodeid"]:
            return False
        if t["clauses"] == ["alg:2"] and not all(r.get("message", "").startswith("Alg. 2 gradient")
                                                 for r in t.get("counterexamples", [{}])):
            return False
    return True


def precision_line(impl) -> str:
    """A critic loss's report states the precision it computes in and the tolerances it was judged at
    (its first lines), so that a float32 verdict cannot pass for a float64 one."""
    if impl.precision() == "float64":
        return ("Precision: **float64** -- the loss computes in float64 and was judged at the suite's float64 "
                "tolerances (`spec_tests/tolerances.py`).")
    factor, ulps = tolerances.FLOAT32_FACTOR, tolerances.FLOAT32_ULPS
    return (f"**Precision: float32** -- the loss computes in float32 (its results are float32, or it rounds its "
            "float64 inputs to float32 first), so it was judged at **float32 tolerances derived from float32 rounding "
            "of each check's inputs**: every check ran once more, on the same inputs, on the project's own loss "
            "computed in float32, and r, that loss's error at an assertion in units of the float64 tolerance there, "
            f"sets the tolerance: {factor:g} · max(1, r) times the float64 one, plus {ulps} float32 ulps of the expected "
            "value. A float32 loss passes where its error is within an order of magnitude of what float32 rounding "
            "alone does to a correct loss on those very inputs; at the float64 tolerances that rounding would read "
            "as wrong.")


def _float32_verdict(verdict: str, failing: list[str]) -> str:
    """The verdict of a loss that computes in float32: "conforms up to float32 rounding", or wrong in any
    precision."""
    if failing:
        return verdict + (" The loss computes in float32 and was judged at float32 tolerances (see Precision): these "
                          "failures are beyond what float32 rounding does to a correct loss on the same inputs -- it is "
                          "wrong in any precision.")
    if verdict.startswith("**Verdict: conforms** -- every clause it provides passes"):
        return verdict.replace("**Verdict: conforms** -- every clause it provides passes",
                               "**Verdict: conforms up to float32 rounding** -- every clause it provides passes at "
                               "float32 tolerances (see Precision)", 1)
    if verdict.startswith("**Verdict: conforms"):
        return verdict.replace("**Verdict: conforms", "**Verdict: conforms up to float32 rounding", 1).replace(
            "** -- ", "** -- judged at float32 tolerances (see Precision); ", 1)
    return verdict


def _readings_lines(readings: dict) -> list[str]:
    """The readings a critic loss was audited under (the report's second paragraph)."""
    mean = next((label for _, label in readings.values() if label), None)
    return [("Readings: **full gradient** -- the loss as a function of one table, its TD target r + γ_i Q(s', a') "
             "included (`eq:4`, `alg:2`, `eq:8`, `claim:5`), with `bellman_reduction` \"sum\""
             + (f" and {mean.split(' ', 1)[1]} (the \"mean\" loss at α is 1/|B| times the \"sum\" loss at |B|α, "
                "so Eq. 8 at 2|B|α -- the agent audit's α_ref; called at α/|B| and scaled by |B|)" if mean else "")
             + "; the **twin stack** -- the loss on a (2, |B|) stack of both critics against each row's 1-D call "
             "(`alg:2`); **target network** -- the TD target held fixed, as target-network training uses the loss: "
             "its gradient the semi-gradient and where it vanishes `reference.losses.semi_gradient_fixed_point` "
             "(`alg:2-target`)."), ""]


# --------------------------------------------------------- fragile or wrong

def _lam(value: float) -> str:
    """A λ in two significant digits, exponent without padding: 2.5e-8, 1e-300, 1e3."""
    return _lam_text(f"{float(value):.2g}")


def _lams(*values: float) -> list[str]:
    """Several λ, with as many digits as it takes to tell them apart (2 to 4)."""
    for digits in (2, 3, 4):
        texts = [f"{float(v):.{digits}g}" for v in values]
        if len(set(texts)) == len(set(values)):
            break
    return [_lam_text(text) for text in texts]


def _lam_text(text: str) -> str:
    if "e" not in text:
        return text
    mantissa, exponent = text.split("e")
    return f"{mantissa}e{int(exponent)}"


def _range(meta: dict) -> tuple[float, float]:
    return (float(meta.get("min_lambda", tolerances.CONTRACT_MIN_LAMBDA)),
            float(meta.get("max_lambda", tolerances.MAX_LAMBDA)))


def _restricted(meta: dict) -> bool:
    return _range(meta)[0] > tolerances.CONTRACT_MIN_LAMBDA


def range_line(meta: dict) -> str:
    """The report's statement of the range of λ audited (its first lines)."""
    low, high = _range(meta)
    if _restricted(meta):
        return (f"**Range audited: λ = σ_r²/σ_Q² ∈ [{_lam(low)}, {_lam(high)}] only** (`--min-lambda {_lam(low)}`) -- "
                f"a restricted audit, not the contract's full range [{_lam(tolerances.CONTRACT_MIN_LAMBDA)}, "
                f"{_lam(high)}]: the tests drew λ from the restricted range, and the tests at a smaller fixed λ "
                "(the λ → 0 limits) were not run.")
    return (f"Range audited: λ = σ_r²/σ_Q² ∈ [{_lam(low)}, {_lam(high)}], the contract's full range "
            "(`--min-lambda` restricts it).")


def _outside_range(test: dict) -> bool:
    """A test skipped because it needs a λ below a restricted audit's minimum."""
    return test["outcome"] == "skipped" and OUTSIDE_RANGE in test.get("reason", "")


def fragile_clauses(tests: list[dict]) -> dict[str, dict]:
    """clause -> what makes it fragile, for each failing clause whose failures are all a matter of
    conditioning: at least one accuracy-over-λ check whose every recorded failure passes on the same
    inputs at well-conditioned λ (``spec_tests/checks.py:lambda_fragility``), and otherwise only tests at
    a fixed λ below the λ where that check loses accuracy."""
    out = {}
    for cid in CLAUSES:
        failed = [t for t in tests if t["outcome"] == "failed" and cid in t["clauses"]]
        over = [t for t in failed if t.get("counterexamples")
                and all(r.get("fragility", {}).get("fragile") for r in t["counterexamples"])]
        if not over:
            continue
        records = [r for t in over for r in t["counterexamples"]]
        worst = max(records, key=lambda r: r["fragility"]["threshold"])
        threshold = worst["fragility"]["threshold"]
        fixed = [t for t in failed if t not in over]
        if any(t.get("smallest_lambda") is None or t["smallest_lambda"] >= threshold for t in fixed):
            continue                           # a failure that small λ does not explain: wrong, not fragile
        raising = [r["fragility"] for r in records if r["fragility"].get("raises_at") is not None]
        out[cid] = {"fragility": worst["fragility"], "threshold": threshold,
                    "raises": max(raising, key=lambda f: f["raises_at"]) if raising else None,
                    "fixed": [(_test_name(t), t["smallest_lambda"]) for t in fixed]}
    return out


def suggested_min_lambda(threshold: float) -> float:
    """A decade above the power of ten at or above the λ where accuracy was lost (other inputs may lose it
    sooner), within the contract's range."""
    return min(10.0 ** (math.ceil(math.log10(threshold) - 1e-9) + 1), tolerances.MAX_LAMBDA)


def _how(lost: dict) -> str:
    if lost["kind"] == "wrong value" and lost.get("ratio"):
        return f"misses by {lost['ratio']:.3g}× the tolerance"
    return f"raises {lost['error']}" if lost["kind"] == "raised" else "fails"


def _fragility_sentence(cid: str, info: dict) -> str:
    """One clause's "fragile, not wrong" statement for the verdict."""
    f = info["fragility"]
    symbol, r = f["symbol"], info["raises"]
    threshold, lost_at = _lams(info["threshold"], f["lost_at"])
    text = f"`{cid}` is **fragile, not wrong**: the equation holds where the problem is well-conditioned; "
    if f["lost"]["kind"] == "raised":
        text += (f"it raises {f['lost']['error']} at {symbol} = {lost_at} and below, and is accurate from {symbol} ≈ "
                 f"{threshold} up (found by bisection on the counter-example)")
    else:
        text += (f"accuracy is lost below {symbol} ≈ {threshold} (found by bisection on the counter-example: at "
                 f"{symbol} = {lost_at} it {_how(f['lost'])})")
        if r is not None:
            text += f" / it raises {r['raised_error']} at {symbol} = {_lam(r['raises_at'])} and below"
    if info["fixed"]:
        text += (f"; its other failures are checks at a fixed smaller {symbol} ("
                 + ", ".join(f"`{n}` at {_lam(lam)}" for n, lam in info["fixed"]) + ")")
    text += "."
    if f.get("cause"):
        text += f" Likely cause: {f['cause']}."
    return text


def _fragility_paragraph(f: dict) -> str:
    """Under a counter-example of an accuracy-over-λ check: fragile (and where) or wrong."""
    symbol = f.get("symbol", "λ")
    if not f.get("fragile"):
        return f"**Not a matter of conditioning:** {f.get('why_not', 'the analysis did not run')}."
    threshold, lost_at = _lams(f["threshold"], f["lost_at"])
    text = (f"**Fragile, not wrong.** On these inputs the check passes at the well-conditioned {symbol} = "
            f"{', '.join(_lam(w) for w in f['well_conditioned'])} and, by bisection, for {symbol} ≥ "
            f"{threshold}; at {symbol} = {lost_at} it {_how(f['lost'])}")
    if f.get("raises_at") is not None and f["lost"]["kind"] != "raised":
        text += f", and it raises {f['raised_error']} at {symbol} = {_lam(f['raises_at'])} and below"
    text += "."
    if f.get("conditioning"):
        text += f" The inputs: {f['conditioning']}."
    if f.get("cause"):
        text += f" Likely cause: {f['cause']}."
    return text


def audit_markdown(target: str, impl, results: dict, *, problems: list[str], selection: list[str],
                   readings: dict | None = None) -> tuple[str, int]:
    """The report text and the exit status (0 conforms on what ran, 1 breaks a clause, 2 nothing ran).

    ``readings``: implementation name -> (target, label) of each object the suite ran on for this variant
    (a critic loss: the "sum" and the "mean" reduction); their tests are reported as one variant's, each
    failure labelled with its reading and its counter-example importing that object."""
    name = impl.name
    readings = readings or {name: (target, "")}
    tests = [{**t, "impl": name, "target": readings[t["impl"]][0], "reading": readings[t["impl"]][1]}
             for t in results["tests"] if t["impl"] in readings]
    critic_loss = deep_variants.is_critic_loss_target(target)
    detached = critic_loss and impl.target_is_detached()
    failed = [t for t in tests if t["outcome"] == "failed" and set(t["clauses"]) & set(CLAUSES)]
    semi_gradient = detached and bool(failed) and _only_the_semi_gradient(failed, tests)
    cells = clause_status([{**t, "outcome": "semi-gradient"} if semi_gradient and t in failed else t for t in tests])
    # the verdict is on the paper's clauses; input validation is its own section below
    failing = sorted({cid for (cid, _), cell in cells.items() if cell["failed"] and cid in CLAUSES},
                     key=list(CLAUSES).index)
    passing = sorted({cid for (cid, _), cell in cells.items() if (cell["passed"] or cell["semi-gradient"])
                      and not cell["failed"] and cid in CLAUSES}, key=list(CLAUSES).index)
    not_run = _not_run(results["meta"], tests, impl)
    partial = bool(not_run) or bool(results["meta"].get("deselected"))
    status = 1 if failing else 0 if passing else 2
    meta = results["meta"]
    restricted = _restricted(meta)
    fragile = {} if semi_gradient else fragile_clauses(tests)
    # clauses none of whose tests ran because each needs a λ below a restricted audit's minimum
    below_range = sorted({c for t in tests if _outside_range(t) for c in t["clauses"] if c in CLAUSES}
                         - {c for t in tests if t["outcome"] in ("passed", "failed") for c in t["clauses"]},
                         key=list(CLAUSES).index)

    if semi_gradient:
        differ = sorted({c for t in failed for c in t["clauses"]}, key=list(CLAUSES).index)
        verdict = (f"**Verdict: conforms under the target-network reading** -- {DETACHED}. Under the full-gradient "
                   f"reading (the loss as a function of one table, target included) {', '.join(f'`{c}`' for c in differ)} "
                   "differ: trained without target networks it would not fit Eq. 8's minimiser.")
        if partial:
            verdict += " This was a partial run."
    elif failing:
        verdict = (f"**Verdict: does not conform** -- fails {len(failing)} clause(s): "
                   f"{', '.join(f'`{c}`' for c in failing)}.")
        if fragile:
            low = _range(meta)[0]
            verdict += " " + " ".join(_fragility_sentence(c, fragile[c]) for c in failing if c in fragile)
            suggested = max(suggested_min_lambda(max(i["threshold"] for i in fragile.values())), low)
            verdict += (f" The audit covers λ down to {_lam(low)}"
                        + (" (the contract's range: the paper's σ_r → 0 limits need it)" if not restricted else "")
                        + f"; to audit the range the variant is meant for, rerun with, for example, `--min-lambda "
                        f"{_lam(suggested)}` (other inputs may lose accuracy sooner than this counter-example).")
            wrong = [c for c in failing if c not in fragile]
            if wrong:
                verdict += (f" The failures of {', '.join(f'`{c}`' for c in wrong)} are not explained by conditioning "
                            "at small λ (see their counter-examples).")
    elif passing and restricted:
        low, high = (_lam(v) for v in _range(meta))
        verdict = (f"**Verdict: conforms on the audited range λ ∈ [{low}, {high}]** -- every clause it provides "
                   f"that ran passes there ({len(passing)} clause(s)). The range was restricted by `--min-lambda {low}`: "
                   f"this is not an audit of the contract's full range (λ down to "
                   f"{_lam(tolerances.CONTRACT_MIN_LAMBDA)})"
                   + (f"; not audited, their tests need a smaller λ: {', '.join(f'`{c}`' for c in below_range)}"
                      if below_range else "") + "." + (" This was also a partial run." if partial else ""))
    elif passing:
        verdict = (f"**Verdict: conforms on the {len(passing)} clause(s) that ran** -- this was a partial run."
                   if partial else f"**Verdict: conforms** -- every clause it provides passes ({len(passing)} clauses).")
    else:
        verdict = "**Verdict: nothing was checked** -- no test of a provided contract method ran."
    float32 = critic_loss and impl.precision() == "float32"
    if float32:
        verdict = _float32_verdict(verdict, failing)
    out = [f"# Audit: `{name}`", ""]
    if critic_loss:
        out += [precision_line(impl), ""]
    if restricted or not critic_loss:
        out += [range_line(meta), ""]
    out += [(f"Variant `{target}`, checked by the CVP spec suite at commit `{meta['commit']}` "
           f"(Hypothesis {meta['hypothesis_version']}, profile `{meta['hypothesis_profile']}`)."), "",
           f"Finished {meta['finished']}.", "", f"Versions: {versions_line(meta)}.", "", verdict, ""]
    if detached and not semi_gradient:
        out += [f"Note: {DETACHED}.", ""]
    if critic_loss:
        out += _readings_lines(readings)
    if partial:
        out += [f"**Partial run** (selection: `{' '.join(selection) or 'pytest arguments'}`). "
                + (f"Clauses not run: {', '.join(f'`{c}`' for c in not_run)}." if not_run
                   else "Some tests were left out, but every provided clause ran at least one test."), ""]
    out += [f"Contract methods provided: {', '.join(f'`{m}`' for m in provided_methods(impl)) or 'none'}.", ""]
    if problems:
        out += ["## Contract check", "", "Found before any test ran:", ""] + [f"- {p}" for p in problems] + [""]
    out += ["| clause | section | result | what the clause asks of a variant |", "|---|---|---|---|"]
    for cid, c in CLAUSES.items():
        cell = cells.get((cid, name))
        if cid in not_run and not (cell and (cell["passed"] or cell["failed"])):
            out.append(f"| `{cid}` | {c.section} | not run (left out by the selection) | {c.for_designers} |")
            continue
        if cell is None:
            continue
        outside = [t for t in tests if cid in t["clauses"] and _outside_range(t)]
        if cid in below_range:
            smallest = min(t.get("smallest_lambda", 0.0) for t in outside)
            out.append(f"| `{cid}` | {c.section} | not audited: outside the audited range (its tests need λ down to "
                       f"{_lam(smallest)} < {_lam(_range(meta)[0])}) | {c.for_designers} |")
            continue
        result = render_cell(cell)
        if cell["semi-gradient"]:
            result = (f"semi-gradient ({cell['semi-gradient']}/{cell['semi-gradient'] + cell['passed']} tests differ "
                      "under the full-gradient reading: the TD target is detached)")
        if cell["failed"]:
            why = _failure_summary([t for t in tests if cid in t["clauses"] and t["outcome"] == "failed"])
            result += f": {why}" if why else ""
            if cid in fragile:
                result += (f"; **fragile, not wrong**: accurate for {fragile[cid]['fragility']['symbol']} ≥ "
                           f"{_lam(fragile[cid]['threshold'])} on the counter-example")
        if outside:
            result += f"; {len(outside)} test(s) outside the audited range not run"
        out.append(f"| `{cid}` | {c.section} | {result} | {c.for_designers} |")

    out += _input_validation_section(tests, cells, name)
    failures = [t for t in tests if t["outcome"] == "failed" and t["clauses"] and t["clauses"][0] in CLAUSES]
    if failures:
        replace = (f"replace the line `{variant_import(target)}` with `{REFERENCE_IMPORT}`" if not critic_loss else
                   f"replace the two lines that make `impl` with `{REFERENCE_IMPORT}` (the checks of "
                   "`test_deep_critic_loss.py` take a critic loss: use the trainers' "
                   "`critic_loss_variant(\"impls.torch_impl.deep.regularisers:cvp_critic_loss\")` there)")
        out += ["", "## Counter-examples", "",
                ("Each failure below says what went wrong and gives the minimal inputs Hypothesis found as a "
                "snippet that runs as pasted from the repository root (`python -` or a REPL) and raises the "
                f"failure on the variant. To run the reference on the same inputs, {replace}."), ""]
        if semi_gradient:
            out += [f"Under the full-gradient reading ({DETACHED}):", ""]
        for t in failures:
            clauses = ", ".join(f"`{c}`" for c in t["clauses"])
            records = t.get("counterexamples", [])
            reading = f" ({t['reading']})" if t.get("reading") else ""
            out += [f"### {clauses}: `{_test_name(t)}`{reading}", "", f"Clause: {CLAUSES[t['clauses'][0]].statement}",
                    ""]
            if not records:
                out += [("The failure happened outside a check function, so there is no runnable snippet; "
                        "pytest's report:"), "", "```text", t.get("failure", "")[-3000:].strip(), "```", ""]
            for i, record in enumerate(records, 1):
                label = f"Counter-example {i} of {len(records)}" if len(records) > 1 else "Counter-example"
                out += [f"**{label}: {record['kind']}.** {record['message']}", ""]
                if record.get("fragility"):
                    out += [_fragility_paragraph(record["fragility"]), ""]
                if "arguments" in record:
                    out += ["```python", snippet(t["target"], record), "```", ""]
                else:
                    out += [f"(The inputs cannot be printed as Python: {record.get('error')}.)", ""]
    return "\n".join(out).rstrip("\n") + "\n", status


# ---------------------------------------------------------------------- CLI

def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cvp-audit", usage=USAGE,
        description="Audit a CVP variant against the paper's clauses; writes OUT_DIR/<name>.md.",
        epilog="Exit status: 0 conforms on every clause that ran, 1 breaks a clause, 2 usage or import error "
               "or nothing to audit. Profiles: ci (40 examples, derandomised, shrinks each counter-example: "
               "the reports in reports/audit), quick (15 examples, derandomised, no shrinking: several times "
               "faster, counter-examples not minimal), dev (15 random examples), thorough (1000 examples). "
               "Cost: a tabular audit takes seconds to a minute at the ci profile (more at thorough); --agent trains "
               "draws x steps updates (default 4 x 4000).")
    parser.add_argument("target", nargs="?", help="the variant: package.module:ATTRIBUTE, or reference / torch / jax "
                        "(default: none; give TARGET, --critic-loss or --agent)")
    parser.add_argument("--critic-loss", metavar="PKG.MOD:FN",
                        help="audit a deep critic loss instead: a torch or jax function with the signature of "
                             "regularisers.cvp_critic_loss, wrapped into alg2_critic_loss and fit_tabular_q through "
                             "a tabular critic, under bellman_reduction sum and mean, on the twin-critic stack and "
                             "with its TD target held fixed (spec_tests/deep_variants.py); default: none, audit "
                             "TARGET")
    parser.add_argument("--agent", metavar="PKG.MOD:FACTORY",
                        help="audit a deep agent's whole update rule instead: FACTORY(dataset, policy, settings) "
                             "builds it on a tabular critic with a fixed policy; it is trained on random tabular "
                             "MDPs and compared with the semi-gradient fixed point, and checked one update at a time "
                             "through its audit_probe (spec_tests/tools/agent_audit.py); default: none, audit TARGET")
    parser.add_argument("--new", nargs=2, metavar=("KIND", "FILE"),
                        help="write a starting file for a variant instead of auditing: KIND is tabular, critic-loss "
                             "or agent; the file conforms as written, marks the places to change with # CHANGE "
                             "and says how to audit it; never overwrites (spec_tests/tools/skeletons.py); default: none, audit")
    parser.add_argument("--draws", type=int, default=4, help="--agent: random MDPs to train on (default 4)")
    parser.add_argument("--steps", type=int, default=4000, help="--agent: updates per MDP (default 4000)")
    parser.add_argument("--seed", type=int, default=0, help="--agent: seed of the drawn MDPs (default 0)")
    parser.add_argument("--name", help="report file name (default: the variant's `name`)")
    parser.add_argument("--out-dir", type=Path, default=DEFAULT_OUT_DIR,
                        help="where the report is written (default: reports/audit; --agent: reports/audit/agents)")
    parser.add_argument("--profile", default="ci", choices=PROFILES, help="Hypothesis profile (default: ci)")
    parser.add_argument("-k", dest="keyword", metavar="EXPR", help="run only the tests whose names match "
                        "(pytest -k); the report says the run is partial (default: every test)")
    parser.add_argument("--min-lambda", metavar="LAMBDA", default=None,
                        help="audit λ = σ_r²/σ_Q² ∈ [LAMBDA, 1e3] only, the range a variant is meant for: tests draw "
                             "λ there and the tests at a fixed smaller λ (the λ → 0 limits) are not run; the report's "
                             "first lines state the restricted range (default: the contract's 1e-300)")
    parser.add_argument("--clause", action="append", default=[], metavar="ID",
                        help="run only the tests of these clauses (repeat or comma-separate); partial run "
                             "(default: every clause)")
    return parser


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """Options and TARGET in any order; everything after the first ``--`` goes to pytest."""
    argv = list(argv)
    ours, pytest_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    parser = _parser()
    args, unknown = parser.parse_known_args(ours)
    given = [x for x in (args.target, args.critic_loss, args.agent) if x]
    if args.new:
        if given or unknown:
            raise UsageError(f"--new writes a starting file and audits nothing: give it alone "
                             f"(cvp-audit --new {' '.join(args.new)}), then audit the file")
        return args, pytest_args
    if len(given) > 1:
        raise UsageError(f"give one of TARGET, --critic-loss, --agent (got {', '.join(map(repr, given))}): not both")
    if args.min_lambda is not None:
        if args.agent:
            raise UsageError("--min-lambda restricts the λ = σ_r²/σ_Q² of the tabular clauses; --agent has none")
        try:
            args.min_lambda = tolerances.parse_min_lambda(args.min_lambda)
        except ValueError as err:
            raise UsageError(str(err)) from None
    if args.agent:
        if args.draws < 1 or args.steps < 1:
            raise UsageError("--draws and --steps must be at least 1")
        return args, pytest_args
    if args.critic_loss:
        args.target = deep_variants.PREFIX + args.critic_loss
    if not args.target:
        raise UsageError(f"no variant to audit: {USAGE}")
    if unknown:
        raise UsageError(f"unrecognized arguments: {' '.join(unknown)}. Pass pytest arguments after `--`: "
                         f"cvp-audit {args.target} -- {' '.join(unknown)} "
                         f"(with nox: nox -s audit -- {args.target} -- {' '.join(unknown)})")
    for cid in (c.strip() for arg in args.clause for c in arg.split(",")):
        if cid and cid not in CLAUSES and cid not in VALIDATION_CLAUSES:
            close = difflib.get_close_matches(cid, CLAUSES, n=1)
            raise UsageError(f"--clause {cid}: no such clause" + (f" -- did you mean {close[0]}?" if close else "")
                             + f" Clauses: {', '.join([*CLAUSES, *VALIDATION_CLAUSES])}")
    return args, pytest_args


def load_variant(target: str):
    """The variant object, with the current directory importable; any failure is a UsageError."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        if deep_variants.is_critic_loss_target(target):
            return deep_variants.variant_for_target(target)
        return load_implementation(target)
    except Exception as err:  # noqa: BLE001 -- ImplementationNotFound, or whatever the variant's module raised on import
        if type(err).__name__ == "ImplementationNotFound":
            raise UsageError(str(err)) from None
        where = traceback.extract_tb(err.__traceback__)[-1]
        raise UsageError(f"importing {target!r} raised {type(err).__name__}: {err} "
                         f"({os.path.relpath(where.filename)}:{where.lineno}); fix the module so that it "
                         "imports") from None


def readings_of(target: str, impl) -> dict:
    """implementation name -> (target, label) of each object the suite runs on for ``target``: the variant
    itself; for a critic loss also the loss under bellman_reduction "mean" (spec_tests/deep_variants.py)."""
    readings = {impl.name: (target, "")}
    if deep_variants.is_critic_loss_target(target):
        for extra in deep_variants.audit_targets(deep_variants.parse_target(target)[0])[1:]:
            readings[load_variant(extra).name] = (extra, f"bellman_reduction \"{deep_variants.parse_target(extra)[1]}\"")
    return readings


def run_suite(targets: list[str], *, profile: str = "ci", keyword: str | None = None, clauses=(),
              pytest_args=(), min_lambda: float | None = None) -> dict:
    """The spec suite on these targets (one pytest process; its results file, loaded)."""
    with tempfile.TemporaryDirectory() as tmp:
        results_path = Path(tmp) / "results.json"
        cmd = [sys.executable, "-m", "pytest", str(Path(__file__).resolve().parents[1]), "-q", "-p", "no:warnings",
               f"--impl={','.join(BUILTIN.get(t, t) for t in targets)}", "--impl-only",
               f"--hypothesis-profile={profile}", f"--spec-results={results_path}"]
        cmd += (["-k", keyword] if keyword else []) + [f"--clause={c}" for c in clauses] + list(pytest_args)
        if min_lambda is not None:
            cmd.append(f"--min-lambda={min_lambda!r}")
        env = dict(os.environ)
        env.pop(tolerances.MIN_LAMBDA_ENV, None)   # the range audited is the command line's alone
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [os.getcwd(), env.get("PYTHONPATH")]))
        # Hypothesis's shrinker iterates hash-ordered sets: a fixed hash seed makes a `ci` rerun repeat exactly
        env["PYTHONHASHSEED"] = "0"
        print("cvp-audit: running", " ".join(cmd[2:]), flush=True)
        proc = subprocess.run(cmd, env=env, check=False)        # the exit status is read below
        if proc.returncode not in (0, 1, 5) or not results_path.exists():
            raise UsageError(f"the spec suite did not run (pytest exit status {proc.returncode}); see its output above")
        return load_results(results_path)


def run_audit(args: argparse.Namespace, pytest_args: list[str]) -> int:
    impl = load_variant(args.target)
    print(f"cvp-audit: auditing {args.target} ({impl.name!r})", flush=True)
    problems = contract_problems(impl)
    for p in problems:
        print(f"cvp-audit: contract check: {p.replace('`', '')}", flush=True)
    if not provided_methods(impl):
        raise UsageError(f"{args.target} provides no contract method ({', '.join(METHODS)}): nothing to audit")
    selection = ([f"-k {args.keyword}"] if args.keyword else []) + [f"--clause {c}" for c in args.clause] \
        + pytest_args
    readings = readings_of(args.target, impl)
    results = run_suite([t for t, _ in readings.values()], profile=args.profile, keyword=args.keyword,
                        clauses=args.clause, pytest_args=pytest_args, min_lambda=args.min_lambda)
    if not any(t["outcome"] in ("passed", "failed") for t in results["tests"]):
        raise UsageError(f"nothing to audit: the selection {' '.join(selection) or ''} ran no test of a method "
                         f"{impl.name!r} provides")
    text, status = audit_markdown(args.target, impl, results, problems=problems, selection=selection,
                                  readings=readings)
    _write_report(args.out_dir / f"{_slug(args.name or impl.name)}.md", text)
    return status


def _write_report(out: Path, text: str) -> None:
    """Write a report and print its verdict line."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    verdict = next(line for line in text.splitlines() if line.startswith("**Verdict"))
    print(f"cvp-audit: wrote {out}: {verdict.replace('*', '')}")


def run_agent_audit(args: argparse.Namespace) -> int:
    from spec_tests.tools import agent_audit

    try:
        agent_audit.load_factory(args.agent)
    except Exception as err:  # noqa: BLE001 -- a bad path, or whatever the factory's module raised on import
        raise UsageError(f"--agent {args.agent!r}: {type(err).__name__}: {err}") from None
    print(f"cvp-audit: training {args.agent} on {args.draws} tabular MDPs x {args.steps} updates", flush=True)
    results = agent_audit.run(args.agent, args.draws, args.steps, args.seed)
    text, status = agent_audit.markdown(args.agent, results, args.steps, args.seed, agent_audit.SETTINGS)
    out_dir = args.out_dir / "agents" if args.out_dir == DEFAULT_OUT_DIR else args.out_dir   # beside the variants'
    _write_report(out_dir / f"agent_{_slug(args.name or args.agent)}.md", text)
    return status


def write_new(kind: str, path: str) -> int:
    """``cvp-audit --new KIND FILE``: the skeleton written, and the command that audits it."""
    try:
        command = skeletons.write_skeleton(kind, Path(path))
    except skeletons.SkeletonError as err:
        raise UsageError(str(err)) from None
    folder = Path(path).parent
    where = "" if folder == Path(".") else f"cd {folder} && "
    print(f"cvp-audit: wrote {path} ({kind} variant; conforms as written, change the lines marked # CHANGE)\n"
          f"audit it with: {where}{command}")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        args, pytest_args = parse_args(argv)
        if args.new:
            return write_new(*args.new)
        if args.agent:
            return run_agent_audit(args)
        return run_audit(args, pytest_args)
    except UsageError as err:
        print(f"cvp-audit: {err}", file=sys.stderr)
        return 2
    except SystemExit as exit_:  # argparse: --help (0) or a usage error (2)
        return int(exit_.code or 0)


if __name__ == "__main__":
    sys.exit(main())
