"""Audit a CVP variant against the paper: run the spec suite on it and write a report.

    cvp-audit my_package.my_module:IMPL [--name NAME] [--out-dir reports/audit] [-- PYTEST ARGS]
    nox -s audit -- my_package.my_module:IMPL

The variant is any object with a ``name`` and some of the contract's methods
(``impls/contract.py``). Only the tests that exercise an implementation run (the
reference's own constructions are checked by ``nox -s spec``). The report lists every
clause as passed / FAILED / not provided, the minimal counter-example Hypothesis found for
each failure, and what the clause means for a variant's design. Exit status 0 means the
variant conforms on every clause it provides; 1 means some clause fails; 2 a usage error.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from impls.contract import ImplementationNotFound, load_implementation, provided_methods
from reference.clauses import CLAUSES
from spec_tests.report import clause_status, load_results, render_cell


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "variant"


def audit_markdown(target: str, impl, results: dict) -> tuple[str, bool]:
    name = results["tests"][0]["impl"] if results["tests"] else impl.name
    cells = clause_status([t for t in results["tests"] if t["impl"] == name])
    failing = {cid for (cid, _), cell in cells.items() if cell["failed"]}
    conforms = not failing and any(cell["passed"] for cell in cells.values())
    meta = results["meta"]
    out = [f"# Audit: `{name}`", "",
           f"Variant `{target}`, checked by the CVP spec suite at commit `{meta['commit']}` "
           f"(Hypothesis profile `{meta['hypothesis_profile']}`, finished {meta['finished']}).", "",
           f"**Verdict: {'conforms' if conforms else 'does not conform'}** -- "
           + (f"fails {len(failing)} clause(s): {', '.join(f'`{c}`' for c in sorted(failing))}." if failing
              else "every clause it provides passes." if conforms else "it provides no checkable method."),
           "", f"Contract methods provided: {', '.join(f'`{m}`' for m in provided_methods(impl)) or 'none'}.", "",
           "| clause | section | result | what it means for a variant |", "|---|---|---|---|"]
    for cid, c in CLAUSES.items():
        cell = cells.get((cid, name))
        if cell is None:
            continue
        out.append(f"| `{cid}` | {c.section} | {render_cell(cell)} | {c.for_designers} |")
    failures = [t for t in results["tests"] if t["outcome"] == "failed"]
    if failures:
        out += ["", "## Counter-examples", "",
                "The minimal inputs Hypothesis found (paste them into a test to reproduce).", ""]
        for t in failures:
            clauses = ", ".join(f"`{c}`" for c in t["clauses"])
            out += [f"### {clauses}: `{t['nodeid'].split('::', 1)[1]}`", "",
                    f"{CLAUSES[t['clauses'][0]].statement}", "", "```",
                    t.get("counterexample") or t.get("failure", "")[-3000:], "```", ""]
    return "\n".join(out) + "\n", conforms


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Audit a CVP variant against the paper's clauses.")
    parser.add_argument("target", help="import path of the variant, package.module:ATTRIBUTE (or a built-in name)")
    parser.add_argument("--name", help="report name (default: the variant's `name`)")
    parser.add_argument("--out-dir", type=Path, default=Path("reports/audit"))
    parser.add_argument("--profile", default="ci", help="Hypothesis profile (ci, dev, thorough)")
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args(argv)
    try:
        impl = load_implementation(args.target)
    except ImplementationNotFound as err:
        print(f"cvp-audit: {err}", file=sys.stderr)
        return 2
    name = _slug(args.name or impl.name)
    with tempfile.TemporaryDirectory() as tmp:
        results_path = Path(tmp) / "results.json"
        cmd = [sys.executable, "-m", "pytest", str(Path(__file__).parent), "-q",
               f"--impl={args.target}", "--impl-only", f"--hypothesis-profile={args.profile}",
               f"--spec-results={results_path}", *args.pytest_args]
        print("running:", " ".join(cmd), flush=True)
        proc = subprocess.run(cmd)
        if proc.returncode not in (0, 1) or not results_path.exists():
            print(f"cvp-audit: the spec suite did not run (pytest exit {proc.returncode})", file=sys.stderr)
            return 2
        text, conforms = audit_markdown(args.target, impl, load_results(results_path))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    out = args.out_dir / f"{name}.md"
    out.write_text(text)
    print(f"wrote {out}: {'conforms' if conforms else 'DOES NOT CONFORM'}")
    return 0 if conforms else 1


if __name__ == "__main__":
    sys.exit(main())
