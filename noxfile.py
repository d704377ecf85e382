"""Nox sessions for the CVP suite. `nox` alone runs the default: `tests`.

    nox -s tests                 spec suite (ci profile) + unit tests + reproduction smoke (what CI runs)
    nox -s spec [-- PYTEST ARGS] the spec suite; writes reports/spec/conformance.md
                                 e.g. nox -s spec -- --impl torch
    nox -s reproduce [-- WHAT]   the paper's experiments -> reports/ (WHAT: spec, gp; default: all)
    nox -s audit -- pkg.mod:IMPL conformance report for a CVP variant -> reports/audit/<name>.md
                                 (cvp-audit options after the target, pytest arguments after a second --)
    nox -s bench [-- --smoke]    timings, every path pinned to one core -> reports/gp/bench.md, reports/bench/ (slow;
                                 --smoke: the whole pipeline on tiny shapes into a temporary directory)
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
import tempfile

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


def _run_spec(session: nox.Session, pytest_args: list[str], out_dir: str | None = None) -> None:
    """Run the spec suite, write the conformance report even when a test fails, then fail.
    ``out_dir``: where the results and the report go (default: the committed reports/spec/)."""
    profile = [] if any(a.startswith("--hypothesis-profile") for a in pytest_args) else ["--hypothesis-profile=ci"]
    results = SPEC_RESULTS if out_dir is None else os.path.join(out_dir, "results.json")
    report = [] if out_dir is None else ["--out", os.path.join(out_dir, "conformance.md")]
    ran = session.run("pytest", "spec_tests", *profile, f"--spec-results={results}", *pytest_args,
                      success_codes=[0, 1])
    if ran is None:  # nox --install-only: nothing ran, so there is no results file to read
        return
    session.run("python", "-m", "spec_tests.tools.conformance_report", "--results", results, *report)
    with open(results) as fh:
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
    # The report goes to a temporary folder: the committed reports/spec/conformance.md
    # (its test times feed the README's generated timing table) is rewritten by `nox -s spec` only,
    # so that tests/test_readme.py checks the README against what is committed.
    # CI_TEST_TIMEOUT: a test that hangs ends the run after 20 min with every thread's stack printed,
    # instead of CI stopping at its wall-clock limit with nothing said (a Ray test once did); -rs
    # prints why each skip skipped
    # not session.create_tmp(): it sets TMPDIR inside the session's virtualenv, where Ray's workers
    # refuse to start (the Ray executor's test hung CI on it)
    _run_spec(session, CI_TEST_TIMEOUT, out_dir=tempfile.mkdtemp(prefix="cvp-nox-tests-"))
    # --durations: the slowest tests in CI's log, to keep the session inside CI's 30-minute budget
    session.run("pytest", "tests", "-q", "-rs", "--durations=25", *CI_TEST_TIMEOUT, *session.posargs)
    session.run("python", "-m", "impls.experiments.reproduce", "--smoke", env={"MPLBACKEND": "Agg"})


#: pytest-timeout's limit for any one test in CI (the slowest takes about 4 min on a loaded 2-core machine),
#: by its thread method: a hang inside C code (Ray's ray.init once) never returns to Python, where the
#: signal method would act; the thread method prints every stack and ends the run
CI_TEST_TIMEOUT = ["--timeout=1200", "--timeout-method=thread"]


@nox.session(python=PYTHON)
def reproduce(session: nox.Session) -> None:
    """Regenerate the paper's tables and figures under reports/ (default: everything available)."""
    _install(session)
    what = session.posargs or ["all"]
    if "spec" in what or "all" in what:
        _run_spec(session, [])
    session.run("python", "-m", "impls.experiments.reproduce", *what, env={"MPLBACKEND": "Agg"})
    session.run("python", "docs/generate.py")    # the README's timing table and docs' generated blocks, if stale


@nox.session(python=PYTHON)
def audit(session: nox.Session) -> None:
    """Check a third-party CVP variant: nox -s audit -- TARGET [cvp-audit options] [-- pytest args].
    Everything after `nox -s audit --` is passed to cvp-audit (which makes the current directory
    importable); exit status 1 if the variant breaks a clause, 2 on a usage or import error."""
    if not session.posargs:
        session.error("usage: nox -s audit -- package.module:ATTRIBUTE [--profile quick] [-k EXPR] [--clause ID] "
                      "[--min-lambda LAMBDA] [-- pytest arguments]")
    _install(session)
    session.run("cvp-audit", *session.posargs)


def bench_plan(posargs: list[str], mask: list[int], tmp_root: str | None = None) -> dict:
    """Where `nox -s bench [-- ARGS]` writes, and what it passes on: ``--smoke`` (the whole pipeline on
    tiny shapes, into a temporary directory unless ``--out-dir DIR``), ``--out-dir DIR`` (default: the
    repository's reports/), ``--core C`` (default: the first core of ``mask``); every other argument
    goes to ``python -m benchmarks.bench``."""
    args = list(posargs)
    smoke = "--smoke" in args
    out_dir = None
    if "--out-dir" in args:
        i = args.index("--out-dir")
        out_dir = args[i + 1]
        del args[i:i + 2]
    if "--core" in args:
        core = int(args[args.index("--core") + 1])
    else:
        core = mask[0]
        args += ["--core", str(core)]
    if out_dir is None:
        out_dir = tempfile.mkdtemp(prefix="cvp-bench-smoke-", dir=tmp_root) if smoke else "reports"
    return {"smoke": smoke, "core": core, "bench_args": args, "out_dir": out_dir,
            "gp_json": os.path.join(out_dir if smoke else ".benchmarks", "alg1_step.json"),
            "gp_report": os.path.join(out_dir, "gp", "bench.md"),
            "results": os.path.join(out_dir, "bench", "results.json"),
            "memory": os.path.join(out_dir, "bench", "memory.json"),
            "report": os.path.join(out_dir, "bench", "README.md")}


@nox.session(python=PYTHON)
def bench(session: nox.Session) -> None:
    """Benchmarks, every measured path pinned to one core (benchmarks/pinned.py): one Alg. 1 step for
    N = 100 ... 6400 -> reports/gp/bench.md; one CVP-SAC and one CQL update on every path, each in its
    own pinned process, interleaved with the core's own matrix-product limit (torch's BLAS, numpy's,
    XLA) on every product the updates run, the machine and its load, CPU time beside wall time (rows
    above 1.1 x refused), parallel efficiency on two cores, train()'s loop, peak memory with 2M
    transitions -> reports/bench/results.json and README.md (with the bf16 training checks of
    reports/bench/precision_check*.json: python -m benchmarks.precision_check). Run it with nothing else
    on the machine: a loaded run says so and gives no verdict.

        nox -s bench                       the real bench (about 15 min on a quiet 2-core AVX2 machine)
        nox -s bench -- --smoke            the whole pipeline on tiny shapes, into a temporary directory
        nox -s bench -- --out-dir DIR      write DIR/gp/bench.md, DIR/bench/{results.json,memory.json,README.md}
        nox -s bench -- --core 1 --rounds 9 --paths fused cql_fused   (options of python -m benchmarks.bench)
    """
    import glob

    _install(session)
    plan = bench_plan(session.posargs, sorted(os.sched_getaffinity(0)))
    os.makedirs(os.path.dirname(plan["gp_json"]), exist_ok=True)
    session.env.setdefault("OPENBLAS_NUM_THREADS", "1")
    session.env.setdefault("OMP_NUM_THREADS", "1")
    session.log(f"bench: writing under {plan['out_dir']} ({'smoke' if plan['smoke'] else 'full'} run, core {plan['core']})")
    env = {"CVP_BENCH_ALG1_SIZES": "100,400"} if plan["smoke"] else {}
    session.run("python", "-m", "benchmarks.pinned", "--core", str(plan["core"]), "--",
                "pytest", "benchmarks/test_alg1_step.py", "--benchmark-only", "--benchmark-columns=min,mean,stddev,rounds",
                f"--benchmark-json={plan['gp_json']}", "-q", "-p", "no:cacheprovider", env=env)
    session.run("python", "-m", "benchmarks.report", plan["gp_json"], "--out", plan["gp_report"])
    session.run("python", "-m", "benchmarks.bench", "--out", plan["results"], *plan["bench_args"])
    session.run("python", "-m", "benchmarks.memory", "--out", plan["memory"],
                *(["--transitions", "20000"] if plan["smoke"] else []))
    wrote = session.run("python", "-m", "benchmarks.sac_report", plan["results"], "--memory", plan["memory"],
                        "--precision", *sorted(glob.glob("reports/bench/precision_check*.json")), "--out", plan["report"])
    if wrote is not None:        # None: nox --install-only, nothing ran
        session.log(f"bench: wrote {plan['report']} and {plan['gp_report']}")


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
