"""Audit a CVP variant against the paper: run the spec suite on it and write a report.

    cvp-audit TARGET [--profile ci|quick|dev|thorough] [-k EXPR] [--clause ID] [--name NAME]
              [--out-dir reports/audit] [-- PYTEST ARGS]
    nox -s audit -- TARGET [options] [-- PYTEST ARGS]

TARGET is the variant's import path, ``package.module:ATTRIBUTE`` (the current directory is
importable), or a built-in name (reference, torch, jax). Options and TARGET go in any order;
anything after ``--`` is passed to pytest unchanged.

The variant is any object with a ``name`` and some of the contract's methods
(``impls/contract.py``). Before any test runs, the audit reports attributes that look like
misspelled contract methods and contract methods whose signatures the suite cannot call.
Only the tests that exercise an implementation run (the reference's own constructions are
checked by ``nox -s spec``). The report lists every clause as pass / FAIL / not provided /
not run, and for each failure what went wrong (the quantity, the values, the tolerance and
their ratio, or the exception raised) and a counter-example that runs as pasted.

Exit status: 0 the variant conforms on every clause that ran; 1 it breaks a clause; 2 a usage
error, an import error, or nothing to audit (no contract method, or a selection that ran no
test).
"""

from __future__ import annotations

import argparse
import difflib
import inspect
import os
import re
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

from impls.contract import BUILTIN, METHODS, CVPImplementation, load_implementation, provided_methods
from reference.clauses import CLAUSES, VALIDATION_CLAUSES
from spec_tests import deep_variants
from spec_tests.counterexamples import REFERENCE_IMPORT, snippet, variant_import
from spec_tests.report import clause_status, load_results, render_cell, versions_line

PROFILES = ("ci", "quick", "dev", "thorough")
DEFAULT_OUT_DIR = Path("reports/audit")
USAGE = "cvp-audit TARGET | --critic-loss PKG.MOD:FN | --agent PKG.MOD:FACTORY [options] [-- PYTEST ARGS]"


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
    elif passing:
        verdict = (f"**Verdict: conforms on the {len(passing)} clause(s) that ran** -- this was a partial run."
                   if partial else f"**Verdict: conforms** -- every clause it provides passes ({len(passing)} clauses).")
    else:
        verdict = "**Verdict: nothing was checked** -- no test of a provided contract method ran."
    out = [f"# Audit: `{name}`", "",
           (f"Variant `{target}`, checked by the CVP spec suite at commit `{meta['commit']}` "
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
        result = render_cell(cell)
        if cell["semi-gradient"]:
            result = (f"semi-gradient ({cell['semi-gradient']}/{cell['semi-gradient'] + cell['passed']} tests differ "
                      "under the full-gradient reading: the TD target is detached)")
        if cell["failed"]:
            why = _failure_summary([t for t in tests if cid in t["clauses"] and t["outcome"] == "failed"])
            result += f": {why}" if why else ""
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
                             "MDPs and compared with the semi-gradient fixed point (spec_tests/agent_audit.py); "
                             "default: none, audit TARGET")
    parser.add_argument("--draws", type=int, default=4, help="--agent: random MDPs to train on (default 4)")
    parser.add_argument("--steps", type=int, default=4000, help="--agent: updates per MDP (default 4000)")
    parser.add_argument("--seed", type=int, default=0, help="--agent: seed of the drawn MDPs (default 0)")
    parser.add_argument("--name", help="report file name (default: the variant's `name`)")
    parser.add_argument("--out-dir", type=Path, default=DEFAULT_OUT_DIR,
                        help="where the report is written (default: reports/audit; --agent: reports/audit/agents)")
    parser.add_argument("--profile", default="ci", choices=PROFILES, help="Hypothesis profile (default: ci)")
    parser.add_argument("-k", dest="keyword", metavar="EXPR", help="run only the tests whose names match "
                        "(pytest -k); the report says the run is partial (default: every test)")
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
    if len(given) > 1:
        raise UsageError(f"give one of TARGET, --critic-loss, --agent (got {', '.join(map(repr, given))}): not both")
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
              pytest_args=()) -> dict:
    """The spec suite on these targets (one pytest process; its results file, loaded)."""
    with tempfile.TemporaryDirectory() as tmp:
        results_path = Path(tmp) / "results.json"
        cmd = [sys.executable, "-m", "pytest", str(Path(__file__).parent), "-q", "-p", "no:warnings",
               f"--impl={','.join(BUILTIN.get(t, t) for t in targets)}", "--impl-only",
               f"--hypothesis-profile={profile}", f"--spec-results={results_path}"]
        cmd += (["-k", keyword] if keyword else []) + [f"--clause={c}" for c in clauses] + list(pytest_args)
        env = dict(os.environ)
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
                        clauses=args.clause, pytest_args=pytest_args)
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
    from spec_tests import agent_audit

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


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        args, pytest_args = parse_args(argv)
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
