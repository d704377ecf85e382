"""The wheel carries its data: build it, install it into a fresh virtual environment outside the
checkout, and run the suite from there -- forge a tiny medium dataset with the shipped behaviour
policy, train with a per-task config named by its checkout path, audit a shipped variant.

The new environment gets the dependencies of the interpreter running the tests (a ``.pth`` file
naming its site-packages, added after the wheel is installed, so pip never sees this checkout's
own install) and nothing of the checkout: the commands run in a temporary directory, and the test
asserts that ``impls`` is imported from the new environment.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NEEDED = ("torch", "gymnasium", "mujoco", "yaml", "hypothesis", "pip")
#: what the wheel must carry besides code (read through impls.resources)
SHIPPED = ("impls/paper/table1_d4rl.csv", "impls/paper/table4_cvp_hyperparameters.csv", "impls/paper/gp_claims.json",
           "impls/experiments/configs/gp_maze.yaml", "impls/experiments/configs/d4rl/quick.yaml",
           "impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml",
           "impls/data/behaviour_policies/hopper-medium.npz", "impls/data/behaviour_policies/hopper-medium.json",
           "impls/data/behaviour_policies/hopper-medium.replay.npz")
#: left out of the copy the wheel is built from (build outputs, environments, generated reports)
IGNORE = shutil.ignore_patterns(".git", ".venv", ".nox", "build", "dist", "*.egg-info", "__pycache__", ".hypothesis",
                                ".ruff_cache", ".benchmarks", "reports", "runs", ".cvp-data")

pytestmark = pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in NEEDED),
                                reason=f"the wheel test runs the suite and needs {', '.join(NEEDED)}")


def _run(cmd: list[str], cwd: Path, env: dict, timeout: int = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout,
                          check=False)
    return proc


def _ok(proc: subprocess.CompletedProcess, *codes: int) -> subprocess.CompletedProcess:
    assert proc.returncode in (codes or (0,)), (f"{proc.args} exited {proc.returncode}\n"
                                                f"stdout: {proc.stdout[-3000:]}\nstderr: {proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built with pip from a copy of the working tree (no build outputs in the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE, symlinks=True)
    isolation = [] if importlib.util.find_spec("setuptools") is None else ["--no-build-isolation"]
    _ok(_run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-w", tmp / "dist", src], tmp,
             dict(os.environ), timeout=600))
    (built,) = (tmp / "dist").glob("cvp_suite-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> tuple[Path, dict, Path]:
    """(bin directory of a fresh venv holding only the wheel, its environment, a working directory)."""
    tmp = tmp_path_factory.mktemp("installed")
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / ("python.exe" if os.name == "nt" else "python")
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env = {**base, "PATH": f"{bindir}{os.pathsep}{base.get('PATH', '')}", "OMP_NUM_THREADS": "1",
           "PIP_DISABLE_PIP_VERSION_CHECK": "1", "MPLBACKEND": "Agg", "CVP_DATASETS_DIR": str(tmp / "datasets")}
    _ok(_run([py, "-m", "pip", "install", "--no-deps", "--no-index", wheel], tmp, env))
    # the dependencies: this interpreter's site-packages, after the venv's own (so impls comes from the wheel)
    site = Path(_ok(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp, env)).stdout.strip())
    deps = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "zz_test_wheel_deps.pth").write_text("\n".join(deps) + "\n")
    work = tmp / "work"
    work.mkdir()
    return bindir, env, work


def test_wheel_carries_the_shipped_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [n for n in SHIPPED if n not in names]
    assert not missing, f"the wheel lacks {missing}"


def test_installed_wheel_finds_its_data_outside_the_checkout(installed):
    bindir, env, work = installed
    code = ("import impls, impls.resources as r, json; "
            "print(json.dumps([impls.__file__, str(r.paper_file('table1_d4rl.csv')), str(r.config_dir()), "
            "str(r.behaviour_policies_dir()), str(r.resolve_config('impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml'))]))")
    paths = json.loads(_ok(_run([bindir / "python", "-c", code], work, env)).stdout)
    venv_dir = bindir.parent.resolve()
    for p in paths:
        assert Path(p).resolve().is_relative_to(venv_dir), f"{p} is not inside the fresh environment {venv_dir}"
        assert not Path(p).resolve().is_relative_to(ROOT), f"{p} comes from the checkout"


def test_installed_wheel_forges_trains_and_audits(installed):
    bindir, env, work = installed
    # forge a tiny medium dataset with the shipped behaviour policy (no Minari copy), as an .npz
    _ok(_run([bindir / "cvp-datasets", "hopper", "medium", "--size", "2000", "--ref-episodes", "2", "--no-minari",
              "--quiet"], work, env))
    export = ("import numpy as np; from impls.data.forge import load_forged; from impls.data.offline import FIELDS; "
              "d = load_forged('forged/hopper-medium-v0', size=2000, ref_episodes=2); "
              "np.savez('tiny.npz', env_id=d.env_id, ref_min_score=d.ref_min_score, ref_max_score=d.ref_max_score, "
              "**{k: getattr(d, k) for k in FIELDS})")
    _ok(_run([bindir / "python", "-c", export], work, env))
    # train with the per-task config named by its checkout path (resolved to the shipped file); 2000
    # transitions: several episodes, which hopper-medium's CORL reward normalisation needs
    _ok(_run([bindir / "cvp-train", "cvp_sac", "--dataset", "tiny.npz",
              "--config", "impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml",
              "--set", "steps=20", "log_every=10", "eval_every=20", "eval_episodes=1", "checkpoint_every=20",
              "num_threads=1", "--out", "run"], work, env))
    result = json.loads((work / "run" / "result.json").read_text())
    config = json.loads((work / "run" / "config.json").read_text())
    assert result and (work / "run" / "metrics.jsonl").stat().st_size > 0
    flat = json.dumps(config)
    assert '"alpha": 0.0005' in flat, f"the per-task config's alpha (Table 4: 5e-4) was not read: {flat[:500]}"
    # audit a shipped variant: it breaks eq:3 (exit status 1) and the report says so
    proc = _ok(_run([bindir / "cvp-audit", "examples.variants.gp_drops_gamma:IMPL", "--profile", "quick",
                     "--clause", "eq:3", "--out-dir", "audits"], work, env), 1)
    reports = list((work / "audits").glob("*.md"))
    assert reports and "FAIL" in reports[0].read_text(), proc.stdout[-2000:]


def test_reports_paper_links_to_the_packaged_data():
    """One copy of the paper's numbers: impls/paper/ (shipped); reports/paper/ only links to it."""
    from impls import resources

    packaged = sorted(p.name for p in resources.paper_dir().iterdir() if p.suffix in (".csv", ".json"))
    linked = sorted(p.name for p in (ROOT / "reports" / "paper").iterdir() if p.suffix in (".csv", ".json"))
    assert packaged == linked and packaged
    for name in linked:
        link = ROOT / "reports" / "paper" / name
        assert link.is_symlink() and link.resolve() == (resources.paper_dir() / name).resolve(), name
