"""`cvp-audit --new KIND FILE`: the starting file of a variant conforms as written, says how to audit
itself, and is never written over an existing file."""

from __future__ import annotations

import ast

import pytest

from spec_tests.tools import audit, skeletons


@pytest.mark.parametrize("kind", skeletons.KINDS)
def test_skeleton_is_python_that_names_its_audit_command(kind, tmp_path):
    command = skeletons.write_skeleton(kind, tmp_path / "my_variant.py")
    text = (tmp_path / "my_variant.py").read_text()
    ast.parse(text)
    assert command in text.splitlines()[4]                 # the docstring's first command line, as printed
    assert "# CHANGE" in text
    assert "my_variant" in command


def test_skeleton_refuses_to_overwrite_and_bad_names(tmp_path):
    target = tmp_path / "mine.py"
    target.write_text("precious = 1\n")
    with pytest.raises(skeletons.SkeletonError, match="exists; not overwriting"):
        skeletons.write_skeleton("tabular", target)
    assert target.read_text() == "precious = 1\n"          # nothing already written is lost
    with pytest.raises(skeletons.SkeletonError, match="cannot be imported"):
        skeletons.write_skeleton("tabular", tmp_path / "my-variant.py")
    with pytest.raises(skeletons.SkeletonError, match=r"ending in \.py"):
        skeletons.write_skeleton("tabular", tmp_path / "variant.txt")
    with pytest.raises(skeletons.SkeletonError, match="unknown skeleton 'deep'"):
        skeletons.skeleton("deep", "x")


def test_cli_writes_the_skeleton_and_exits_2_on_an_existing_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert audit.main(["--new", "critic-loss", "loss_variant.py"]) == 0
    out = capsys.readouterr().out
    assert "cvp-audit --critic-loss loss_variant:critic_loss" in out
    assert audit.main(["--new", "critic-loss", "loss_variant.py"]) == 2
    assert "not overwriting" in capsys.readouterr().err


def test_tabular_skeleton_conforms_as_written(tmp_path, monkeypatch):
    """Audited on two clauses (the delegation is the same for every method): exit 0, no clause failed."""
    monkeypatch.chdir(tmp_path)
    skeletons.write_skeleton("tabular", tmp_path / "tabular_variant.py")
    status = audit.main(["tabular_variant:IMPL", "--profile", "quick", "--clause", "eq:6,claim:5",
                         "--out-dir", str(tmp_path / "out")])
    (report,) = (tmp_path / "out").glob("*.md")
    assert status == 0, report.read_text()
    assert "**Verdict: conforms" in report.read_text()


def test_critic_loss_skeleton_conforms_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    skeletons.write_skeleton("critic-loss", tmp_path / "loss_variant.py")
    status = audit.main(["--critic-loss", "loss_variant:critic_loss", "--profile", "quick", "--clause",
                         "alg:2,eq:8", "--out-dir", str(tmp_path / "out")])
    (report,) = (tmp_path / "out").glob("*.md")
    assert status == 0, report.read_text()
