"""The committed reports are what the main command regenerates from the committed run files
(issue 19): `nox -s reproduce` on a fresh clone must leave the tree unchanged. Each report is
written twice from the run files in the repository into temporary directories, and both copies
must equal each other and the committed file byte for byte (the D4RL profiles that share
reports/d4rl -- quick and sensitivity -- each with its own file; the GP report)."""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest

from impls.experiments import d4rl, d4rl_report, gp, gp_report, stats

REPORTS = Path(__file__).resolve().parents[1] / "reports"

pytestmark = pytest.mark.filterwarnings("ignore::FutureWarning")


def _d4rl_report(out: Path, name: str) -> Path:
    (out / "runs").symlink_to(REPORTS / "d4rl" / "runs", target_is_directory=True)
    prof = d4rl.load_profile(name)
    summary = d4rl.plan_summary(d4rl.plan(prof), out / "runs")
    full = d4rl.plan(d4rl.load_profile("full"), resolve_data=False)
    full_summary = [{**s, "status": "todo"} for s in d4rl.plan_summary(full, out / "runs")]
    return d4rl_report.write(out, prof, summary, full_summary, reps=int(prof.get("bootstrap_reps", stats.REPS)),
                             gpu_bench=d4rl_report.GPU_BENCH)


@pytest.mark.parametrize("name", ["quick", "sensitivity"])
def test_d4rl_profile_report_regenerates_byte_identical(name, tmp_path, monkeypatch):
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "no_datasets"))   # what a fresh clone has
    first, second = _d4rl_report(_dir(tmp_path / "a"), name), _d4rl_report(_dir(tmp_path / "b"), name)
    assert first.read_bytes() == second.read_bytes()
    committed = REPORTS / "d4rl" / first.name
    assert committed.exists(), f"{committed} is not committed: regenerate it (nox -s reproduce -- d4rl --profile {name})"
    assert first.read_text() == committed.read_text(), (
        f"{committed} differs from what its run files give: regenerate it (nox -s reproduce -- d4rl --profile {name})")
    for png in sorted(first.parent.glob(f"{name}_*.png")):
        assert filecmp.cmp(png, first.parent.parent / "b" / png.name, shallow=False), png.name


def test_gp_report_regenerates_byte_identical(tmp_path):
    mc, maze = gp.load_config("mountain_car", False), gp.load_config("maze", False)
    plans = {p: gp.plan(mc, maze, p) for p in ("default", "full")}
    outs = []
    for sub in ("a", "b"):
        out = _dir(tmp_path / sub)
        (out / "runs").symlink_to(REPORTS / "gp" / "runs", target_is_directory=True)
        (out / "bench.md").symlink_to(REPORTS / "gp" / "bench.md")       # the report links it when present
        outs.append(gp_report.write(out, mc, maze, plans))
    assert outs[0].read_bytes() == outs[1].read_bytes()
    assert outs[0].read_text() == (REPORTS / "gp" / "README.md").read_text(), (
        "reports/gp/README.md differs from what its run files give: regenerate it (nox -s reproduce -- gp)")


def _dir(path: Path) -> Path:
    path.mkdir(parents=True)
    return path
