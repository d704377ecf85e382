"""Nox sessions for the CVP suite. `nox` alone runs the default: `tests`.

    nox -s tests                 spec suite (ci profile) + unit tests + reproduction smoke (what CI runs)
    nox -s spec [-- PYTEST ARGS] the spec suite; writes reports/spec/conformance.md
                                 e.g. nox -s spec -- --impl torch
    nox -s reproduce [-- WHAT]   the paper's experiments -> reports/ (WHAT: spec, gp; default: all)
    nox -s audit -- pkg.mod:IMPL conformance report for a CVP variant -> reports/audit/<name>.md
                                 (cvp-audit options after the target, pytest arguments after a second --)
    nox -s bench                 pytest-benchmark timings -> reports/gp/bench.md, reports/bench/README.md (slow)
    nox -s lint                  ruff check . (version pinned in constraints.txt, rules in pyproject.toml)
    nox -s datasets -- TASK KIND [KIND ...] [--size N] [--seed S]
                                 forge D4RL-style datasets (impls/data/forge.py); TASK: hopper,
                                 halfcheetah, walker2d or all; KIND: random, medium, medium-replay, ...
    nox -s constraints           refresh constraints.txt from a fresh, unconstrained install

Every session installs what it needs into its own virtualenv with pip (uv cannot see the
local torch==2.13.0 CPU wheel), constrained by constraints.txt: every dependency but torch
(pinned in pyproject.toml) at the version the reports were made with, so that a rerun
draws the same Hypothesis examples (the `ci` profile is derandomised, but which examples
a seed gives depends on the Hypothesis release) and computes with the same libraries.
The reports record the versions they ran with. Arguments after `--` are passed on
(session.posargs).
"""

from __future__ import annotations

import json
import os

import nox

nox.options.sessions = ["tests"]
nox.options.reuse_existing_virtualenvs = True

PYTHON = None  # the interpreter nox runs on
EXTRAS = ".[dev,torch,jax,envs,mujoco,reports,ray,logging]"
SPEC_RESULTS = "reports/spec/results.json"
CONSTRAINTS = "constraints.txt"
#: not pinned by constraints.txt: torch is pinned exactly in pyproject.toml, the project is ours
UNCONSTRAINED = ("torch", "cvp-suite")


def _install(session: nox.Session) -> None:
    session.install("-c", CONSTRAINTS, "-e", EXTRAS)
    session.env["CVP_CONSTRAINTS"] = CONSTRAINTS  # recorded in the results file's meta


def constraints_text(freeze_output: str, source: str) -> str:
    """constraints.txt from `pip freeze` output: one name==version per line, torch, the
    project and editable installs left out."""
    pins = []
    for line in freeze_output.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", "-e")) or "==" not in line:
            continue
        name = line.split("==", 1)[0]
        if name.lower().replace("_", "-") in UNCONSTRAINED:
            continue
        pins.append(line)
    header = [f"# Versions every nox session installs with (pip install -c {CONSTRAINTS}).",
              f"# Generated from `pip freeze` of {source}; refresh with `nox -s constraints`.",
              "# torch is pinned in pyproject.toml (torch==2.13.0) and is not listed here."]
    return "\n".join(header + sorted(pins, key=str.lower)) + "\n"


def _run_spec(session: nox.Session, pytest_args: list[str]) -> None:
    """Run the spec suite, write the conformance report even when a test fails, then fail."""
    profile = [] if any(a.startswith("--hypothesis-profile") for a in pytest_args) else ["--hypothesis-profile=ci"]
    ran = session.run("pytest", "spec_tests", *profile, f"--spec-results={SPEC_RESULTS}", *pytest_args,
                      success_codes=[0, 1])
    if ran is None:  # nox --install-only: nothing ran, so there is no results file to read
        return
    session.run("python", "-m", "spec_tests.report", "--results", SPEC_RESULTS)
    with open(SPEC_RESULTS) as fh:
        if json.load(fh)["meta"]["exitstatus"] != 0:
            session.error("the spec suite failed; see reports/spec/conformance.md")


@nox.session(python=PYTHON)
def spec(session: nox.Session) -> None:
    """The Hypothesis conformance suite on every built-in implementation (or --impl ...)."""
    _install(session)
    _run_spec(session, session.posargs)


@nox.session(python=PYTHON)
def tests(session: nox.Session) -> None:
    """What CI runs: the spec suite (ci profile), the unit tests, and a smoke reproduction."""
    _install(session)
    _run_spec(session, [])
    session.run("pytest", "tests", "-q", *session.posargs)
    session.run("python", "-m", "impls.experiments.reproduce", "--smoke", env={"MPLBACKEND": "Agg"})


@nox.session(python=PYTHON)
def reproduce(session: nox.Session) -> None:
    """Regenerate the paper's tables and figures under reports/ (default: everything available)."""
    _install(session)
    what = session.posargs or ["all"]
    if "spec" in what or "all" in what:
        _run_spec(session, [])
    session.run("python", "-m", "impls.experiments.reproduce", *what, env={"MPLBACKEND": "Agg"})


@nox.session(python=PYTHON)
def audit(session: nox.Session) -> None:
    """Check a third-party CVP variant: nox -s audit -- TARGET [cvp-audit options] [-- pytest args].
    Everything after `nox -s audit --` is passed to cvp-audit (which makes the current directory
    importable); exit status 1 if the variant breaks a clause, 2 on a usage or import error."""
    if not session.posargs:
        session.error("usage: nox -s audit -- package.module:ATTRIBUTE [--profile quick] [-k EXPR] [--clause ID] "
                      "[-- pytest arguments]")
    _install(session)
    session.run("cvp-audit", *session.posargs)


@nox.session(python=PYTHON)
def bench(session: nox.Session) -> None:
    """Benchmarks (pytest-benchmark, one thread per path, ratios measured side by side in one run):
    one Alg. 1 step for N = 100 ... 6400 -> reports/gp/bench.md; one CVP-SAC update on every path
    (CORL-style yardsticks, faithful / fused / bf16 torch, jax, jax vmap), FLOPs, GEMM roofline and
    peak memory with 2M transitions -> reports/bench/README.md (with the bf16 training check when
    reports/bench/precision_check*.json exist: python -m benchmarks.precision_check)."""
    _install(session)
    os.makedirs(".benchmarks", exist_ok=True)
    # jaxlib's CPU Cholesky calls OpenBLAS, whose threads otherwise fight XLA's thread pool
    session.env.setdefault("OPENBLAS_NUM_THREADS", "1")
    session.env.setdefault("OMP_NUM_THREADS", "1")
    session.env.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    columns = "--benchmark-columns=min,mean,stddev,rounds"
    session.run("pytest", "benchmarks/test_alg1_step.py", "--benchmark-only", columns,
                "--benchmark-json=.benchmarks/alg1_step.json", *session.posargs)
    session.run("python", "-m", "benchmarks.report", ".benchmarks/alg1_step.json", "--out", "reports/gp/bench.md")
    # the results files stay next to the report generated from them (python -m benchmarks.sac_report
    # regenerates it from the committed files)
    session.run("pytest", "benchmarks/test_sac_update.py", "--benchmark-only", columns,
                "--benchmark-json=reports/bench/sac_update.json", *session.posargs)
    session.run("python", "-m", "benchmarks.memory", "--out", "reports/bench/memory.json")
    import glob

    session.run("python", "-m", "benchmarks.sac_report", "reports/bench/sac_update.json",
                "--memory", "reports/bench/memory.json",
                "--precision", *sorted(glob.glob("reports/bench/precision_check*.json")),
                "--out", "reports/bench/README.md")


@nox.session(python=PYTHON)
def constraints(session: nox.Session) -> None:
    """Refresh constraints.txt: install the project with its extras WITHOUT the old
    constraints (the newest versions pyproject.toml allows), freeze, write. Review the diff,
    rerun `nox -s reproduce`, and commit both together."""
    session.install("-e", EXTRAS)
    freeze = session.run("python", "-m", "pip", "freeze", "--exclude-editable", silent=True)
    if freeze is None:  # --install-only
        return
    with open(CONSTRAINTS, "w") as fh:
        fh.write(constraints_text(freeze, "a fresh `nox -s constraints` virtualenv"))
    session.log(f"wrote {CONSTRAINTS}; commit it with the reports regenerated under it")


@nox.session(python=PYTHON)
def lint(session: nox.Session) -> None:
    """ruff (pinned in constraints.txt, rules in pyproject.toml) over the whole tree; .ci/run runs it
    before the tests and .pre-commit-config.yaml runs the same ruff on each commit."""
    session.install("-c", CONSTRAINTS, "ruff")
    session.run("ruff", "check", ".", *session.posargs)


@nox.session(python=PYTHON)
def datasets(session: nox.Session) -> None:
    """Forge D4RL-style datasets: nox -s datasets -- hopper random medium [--size 1000000] [--seed 0]."""
    if not session.posargs:
        session.error("usage: nox -s datasets -- TASK KIND [KIND ...] [--size N] [--seed S]  (cvp-datasets --help)")
    session.install("-c", CONSTRAINTS, "-e", ".[mujoco]")
    session.run("cvp-datasets", *session.posargs)
