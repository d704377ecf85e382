"""The lint gate is one thing in four places: constraints.txt pins ruff, pyproject.toml lists its
rules (every ignored rule with its reason), `nox -s lint` installs that pin and .ci/run runs it
before the tests, and .pre-commit-config.yaml runs the same ruff."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    tomllib = pytest.importorskip("tomli")


def _pin(name: str) -> str:
    pins = dict(line.split("==", 1) for line in (ROOT / "constraints.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    return pins[name]


def test_ruff_is_pinned_once_and_pre_commit_uses_the_pin():
    version = _pin("ruff")
    assert re.fullmatch(r"\d+\.\d+\.\d+", version)
    pre_commit = (ROOT / ".pre-commit-config.yaml").read_text()
    assert f'"ruff=={version}"' in pre_commit, "the pre-commit hook's ruff differs from constraints.txt's"


def test_rules_are_explicit_and_every_ignore_has_a_reason():
    lint = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["ruff"]["lint"]
    assert lint["select"], "select the rules explicitly: ruff's default set changes between releases"
    text = (ROOT / "pyproject.toml").read_text()
    block = text[text.index("ignore = [", text.index("[tool.ruff.lint]")):]
    block = block[:block.index("\n]")]
    for code in lint["ignore"]:
        line = next(ln for ln in block.splitlines() if f'"{code}"' in ln)
        assert "#" in line and len(line.split("#", 1)[1].strip()) > 10, f"ignored rule {code} has no reason"


def test_nox_lint_uses_the_constraints_and_ci_runs_it_before_the_tests():
    nox_text = (ROOT / "noxfile.py").read_text()
    session = nox_text[nox_text.index("def lint("):]
    session = session[:session.index("\n@nox.session")]
    assert '"-c", CONSTRAINTS, "ruff"' in session and '"ruff", "check", "."' in session
    ci = (ROOT / ".ci" / "run").read_text()
    assert "-s lint" in ci and ci.index("-s lint") < ci.rindex("nox --non-interactive\n")
