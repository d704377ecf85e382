"""The audit command as a variant's author uses it.

* the shipped example variants: the known-bad ones fail a named clause, the correct one conforms;
* every counter-example snippet in the shipped reports (reports/audit) runs as pasted in a
  fresh interpreter: it fails on its variant and passes on the reference;
* the README's audit commands, each run as written;
* the exit codes (0 conforms, 1 breaks a clause, 2 usage / import error / nothing to audit),
  options in any order, partial runs, the contract check, byte-identical reruns under `ci`.

Audits here use the `quick` profile (no shrinking) or a narrow selection to stay within CI's
budget; `python -m spec_tests.tools.audit_examples` writes the shipped reports with `ci`.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from spec_tests.counterexamples import REFERENCE_IMPORT, variant_import
from spec_tests.tools import audit
from spec_tests.tools.audit_examples import example_targets

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports" / "audit"

KNOWN_BAD = {
    "examples.variants.cql_penalty:IMPL": ("cql-penalty", ["eq:4", "claim:5"]),
    "examples.variants.prior_at_dataset_actions:IMPL": ("prior-at-dataset-actions", ["eq:4", "claim:5"]),
    "examples.variants.alpha_ignores_pseudo:IMPL": ("alpha-ignores-pseudo", ["claim:5"]),
    "examples.variants.gp_drops_gamma:IMPL": ("gp-drops-gamma", ["eq:3"]),
    "examples.variants.eq8_nearest_zero:IMPL": ("eq8-nearest-zero", ["eq:8", "claim:5"]),
    "examples.variants.single_state_prior:IMPL": ("single-state-prior", ["eq:6"]),
    "examples.variants.empty_data_zeros:IMPL": ("empty-data-zeros", ["eq:8"]),
}
CORRECT = "examples.variants.reparametrised:IMPL"
#: correct but fragile at small λ: exit 1 under the contract's range, 0 under --min-lambda 1e-6
#: (tests/test_audit_fragile.py)
FRAGILE = {"examples.variants.eq6_normal_equations:IMPL", "examples.variants.eq3_cholesky:IMPL"}


def _run_audit(args, tmp_path, capsys=None) -> tuple[int, str]:
    status = audit.main([*args, "--out-dir", str(tmp_path)])
    reports = sorted(tmp_path.glob("*.md"))
    return status, reports[0].read_text() if reports else ""


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.DOTALL | re.MULTILINE)


def _run_fresh(code: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """``python -`` with the snippet on stdin: a fresh interpreter, the working directory importable."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-"], input=code, text=True, capture_output=True, cwd=cwd, env=env,
                          timeout=120, check=False)


# ------------------------------------------------------------ shipped reports

def test_every_example_variant_has_a_shipped_report():
    names = {audit._slug(audit.load_variant(t).name) for t in example_targets()}
    assert names == {p.stem for p in REPORTS.glob("*.md")}


def _shipped_snippets():
    cases = []
    for target in example_targets():
        report = REPORTS / f"{audit._slug(audit.load_variant(target).name)}.md"
        for i, code in enumerate(_python_blocks(report.read_text()), 1):
            cases.append(pytest.param(target, code, id=f"{report.stem}-{i}"))
    return cases


def test_shipped_reports_give_a_snippet_for_every_failure():
    """Each failing test in a shipped report comes with runnable snippets, never pytest's text."""
    for report in REPORTS.glob("*.md"):
        text = report.read_text()
        sections = re.split(r"^### ", text, flags=re.MULTILINE)[1:]
        for section in sections:
            assert _python_blocks(section), f"{report.name}: no runnable snippet under ### {section.splitlines()[0]}"
        assert "```text" not in text and "Falsifying example" not in text and " object at 0x" not in text


@pytest.mark.parametrize("target,code", _shipped_snippets())
def test_shipped_snippet_fails_on_variant_and_passes_on_reference(target, code):
    assert variant_import(target) in code.splitlines()
    on_variant = _run_fresh(code)
    assert on_variant.returncode == 1, on_variant.stderr
    last = on_variant.stderr.strip().splitlines()[-1]
    assert re.match(r"(spec_tests\.checks\.CheckFailure|(\w+\.)*\w+Error): ", last), on_variant.stderr  # or a crash
    on_reference = _run_fresh(code.replace(variant_import(target), REFERENCE_IMPORT))
    assert on_reference.returncode == 0, on_reference.stderr


def test_bad_snippets_exist():
    """The parametrised test above is not vacuous: the known-bad reports hold snippets."""
    assert len(_shipped_snippets()) >= len(KNOWN_BAD)


# ------------------------------------------------------------ example variants

@pytest.mark.parametrize("target", sorted(KNOWN_BAD))
def test_known_bad_variant_fails_named_clause(target, tmp_path):
    name, clauses = KNOWN_BAD[target]
    status, report = _run_audit([target, "--profile", "quick"], tmp_path)
    assert status == 1
    assert (tmp_path / f"{name}.md").exists() and "does not conform" in report
    lines = report.splitlines()
    verdict = next(line for line in lines if line.startswith("**Verdict"))
    for cid in clauses:
        assert f"`{cid}`" in verdict                                               # named as failing
        assert any(line.startswith("### ") and f"`{cid}`" in line for line in lines)  # with its counter-example
    assert "difference / tolerance = " in report                                   # why: the size of the error
    assert _python_blocks(report)


def test_correct_variant_conforms(tmp_path):
    status, report = _run_audit([CORRECT, "--profile", "quick"], tmp_path)
    assert status == 0
    assert "**Verdict: conforms**" in report and "**FAIL**" not in report and "Partial run" not in report
    assert "not provided" in report  # it does not provide alg1_objective


# ------------------------------------------------------------ README commands

def _readme_audit_commands() -> list[str]:
    text = (ROOT / "docs" / "auditing.md").read_text()
    section = text[text.index("## Auditing a variant"):]
    section = section[:section.index("\n## ", 3)]
    block = re.search(r"```bash\n(.*?)```", section, flags=re.DOTALL).group(1)
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


class _FakeSession:
    """Enough of nox.Session to run the noxfile's audit session in-process."""

    def __init__(self, posargs):
        self.posargs, self.env, self.status = list(posargs), {}, None

    def install(self, *args, **kwargs):
        pass

    def error(self, message):
        raise AssertionError(f"nox session error: {message}")

    def run(self, program, *args, **kwargs):
        assert program == "cvp-audit"
        self.status = audit.main(list(args))


def test_readme_lists_audit_commands():
    commands = _readme_audit_commands()
    assert any(c.startswith("cvp-audit") for c in commands) and any(c.startswith("nox -s audit") for c in commands)


@pytest.mark.parametrize("command", _readme_audit_commands())
def test_readme_audit_command_works_as_written(command, tmp_path, monkeypatch):
    """Each command of the README's audit section, run from a fresh directory (reports land there)."""
    monkeypatch.chdir(tmp_path)
    words = shlex.split(command)
    if words[:3] == ["nox", "-s", "audit"]:
        sys.path.insert(0, str(ROOT))
        try:
            import noxfile
        finally:
            sys.path.remove(str(ROOT))
        session = _FakeSession(words[4:])  # after "--"
        noxfile.audit(session)
        status = session.status
    else:
        assert words[0] == "cvp-audit"
        status = audit.main(words[1:])
    target = next(w for w in words if ":" in w)
    expected = 0 if target == CORRECT or (target in FRAGILE and "--min-lambda" in words) else 1
    assert status == expected
    out_dir = Path(words[words.index("--out-dir") + 1]) if "--out-dir" in words else Path("reports/audit")
    assert list(out_dir.glob("*.md")), f"{command}: no report in {out_dir}"


# ------------------------------------------------------------ CLI

def test_options_and_target_in_any_order_and_pytest_args_after_dashes():
    args, rest = audit.parse_args(["examples.variants.gp_drops_gamma:IMPL", "--out-dir", "D", "--", "-k", "eq6"])
    assert args.target == "examples.variants.gp_drops_gamma:IMPL" and str(args.out_dir) == "D"
    assert rest == ["-k", "eq6"]
    args2, rest2 = audit.parse_args(["--out-dir", "D", "--profile", "quick", "examples.variants.gp_drops_gamma:IMPL"])
    assert (args2.target, str(args2.out_dir), args2.profile, rest2) == (args.target, "D", "quick", [])


def test_unknown_option_is_a_usage_error_that_says_where_pytest_args_go(tmp_path, capsys):
    assert audit.main(["examples.variants.gp_drops_gamma:IMPL", "--outdir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --outdir" in err and "after `--`" in err


def test_unknown_clause_is_a_usage_error(tmp_path, capsys):
    assert audit.main([CORRECT, "--clause", "eq:66", "--out-dir", str(tmp_path)]) == 2
    assert "eq:66: no such clause" in capsys.readouterr().err


def test_unknown_target_is_a_usage_error(tmp_path, capsys):
    assert audit.main(["no_such_module:IMPL", "--out-dir", str(tmp_path)]) == 2
    assert "cannot import" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def _write_variant(directory: Path, body: str, module: str = "my_variant") -> str:
    (directory / f"{module}.py").write_text(textwrap.dedent(body))
    return f"{module}:IMPL"


def test_module_that_raises_on_import_is_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    target = _write_variant(tmp_path, "raise ValueError('broken on purpose')\n", module="raising_variant")
    assert audit.main([target, "--out-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "raised ValueError: broken on purpose" in err and "Traceback" not in err


def test_variant_without_methods_is_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    target = _write_variant(tmp_path, """
        class Empty:
            name = "empty"
        IMPL = Empty()
    """, module="empty_variant")
    assert audit.main([target, "--out-dir", str(tmp_path / "out")]) == 2
    assert "nothing to audit" in capsys.readouterr().err


def test_misspelled_method_is_reported_before_tests_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    target = _write_variant(tmp_path, """
        class Misspelled:
            name = "misspelled"
            def gp_posteriour(self, x, x_next, rewards, terminals, x_query, **kw):
                raise NotImplementedError
        IMPL = Misspelled()
    """, module="misspelled_variant")
    assert audit.main([target, "--out-dir", str(tmp_path / "out")]) == 2   # it provides nothing checkable
    captured = capsys.readouterr()
    assert "gp_posteriour is not a contract method -- did you mean gp_posterior?" in captured.out
    assert "nothing to audit" in captured.err


def test_signature_mismatch_and_typeerror_in_a_variant_in_the_current_directory(tmp_path, monkeypatch, capsys):
    """A variant importable only from the current directory, with a misspelled keyword: the
    contract check names it before any test, and each failure says "raised TypeError"."""
    monkeypatch.chdir(tmp_path)
    target = _write_variant(tmp_path, """
        import numpy as np
        class WrongKeyword:
            name = "wrong-keyword"
            def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, discount):
                return np.zeros(len(states))
            def tabular_posteriour_mean(self, *args, **kwargs):
                raise NotImplementedError
        IMPL = WrongKeyword()
    """, module="wrong_keyword_variant")
    status = audit.main([target, "--profile", "quick", "--out-dir", "out"])
    out = capsys.readouterr().out
    assert status == 1
    assert out.index("contract check: bellman_residuals") < out.index("running")      # before any test
    report = (tmp_path / "out" / "wrong-keyword.md").read_text()
    check = report[report.index("## Contract check"):report.index("| clause |")]
    assert "it does not accept `gamma`" in check and "did you mean `tabular_posterior_mean`" in check
    assert "raised TypeError" in report.split("| `eq:1` |")[1].splitlines()[0]   # the table says why
    assert "raised TypeError: " in report and "unexpected keyword argument 'gamma'" in report
    for code in _python_blocks(report):  # the snippets run from the variant's directory too
        result = _run_fresh(code, cwd=tmp_path)
        assert result.returncode == 1 and "TypeError" in result.stderr.splitlines()[-1]


def test_partial_run_says_so_and_lists_clauses_not_run(tmp_path):
    status, report = _run_audit([CORRECT, "--profile", "quick", "--clause", "eq:6"], tmp_path)
    assert status == 0
    assert "conforms on the 1 clause(s) that ran" in report and "**Partial run**" in report
    not_run = report[report.index("Clauses not run:"):].splitlines()[0]
    for cid in ("eq:1", "eq:3", "eq:4", "thm:1"):
        assert f"`{cid}`" in not_run
    assert "`eq:6`" not in not_run and "`alg:1`" not in not_run   # ran / not provided, not "not run"
    assert "| `eq:1` | Sec. 3, Eq. 1; App. B (rows φ_i) | not run" in report


def test_keyword_selection_is_partial_too(tmp_path):
    status, report = _run_audit(["examples.variants.cql_penalty:IMPL", "--profile", "quick", "-k", "alg2_loss"],
                                tmp_path)
    assert status == 1 and "**Partial run** (selection: `-k alg2_loss`)" in report
    assert "`eq:4`" in report[report.index("Clauses not run:"):].splitlines()[0]


def test_selection_that_runs_nothing_is_exit_2(tmp_path, capsys):
    assert audit.main(["examples.variants.gp_drops_gamma:IMPL", "--profile", "quick", "--clause", "eq:6",
                       "--out-dir", str(tmp_path)]) == 2
    assert "ran no test" in capsys.readouterr().err


def test_ci_rerun_writes_the_same_report(tmp_path):
    """Item 5: the same audit under `ci` twice; only the Finished line may differ."""
    args = ["examples.variants.gp_drops_gamma:IMPL", "--clause", "appF:hanging"]
    first = _run_audit([*args], tmp_path / "a")[1]
    second = _run_audit([*args], tmp_path / "b")[1]
    strip = lambda text: [line for line in text.splitlines() if not line.startswith("Finished ")]  # noqa: E731
    assert first and strip(first) == strip(second)
