"""The one run planner and executor of every experiment (GP, deep maze, separation, D4RL).

An experiment is a list of :class:`Run`: a run id (its file name), a fingerprint (a hash of
every setting the run reads) and a worker -- a ``"module:function"`` called with the run's
arguments in a worker process, returning ``(record, arrays)``. The driver writes each result
as it arrives, atomically:

    <runs_dir>/<run_id>.json    the record, plus fingerprint, commit, versions, wall time
    <runs_dir>/<run_id>.npz     the arrays (figures), when the worker returns any

A run whose JSON holds the same fingerprint (and whose .npz exists, if it has arrays) is done
and is not repeated, so an interrupted reproduction resumes where it stopped, and changing a
setting redoes exactly the runs that read it. Workers may keep their own resumable state
under ``<runs_dir>/_work/`` (the deep trainer's checkpoints), so a run killed half-way also
resumes from its last checkpoint (on Ray, where the cluster's nodes share that directory).

Executors (``make_executor``):

* ``local`` (default): ``workers`` spawned processes on this machine, each with one thread
  per framework (:data:`WORKER_ENV`, set before the frameworks load: threads that fight over
  a busy core make steps 5-10x slower);
* ``ray``: one Ray task per run (``num_cpus=1``) on a local Ray instance or the cluster at
  ``address``; results come back to the driver, which writes them as they finish. Every
  node needs the suite installed (``pip install -e .[ray]``) and, for resume inside a run,
  the same ``_work`` directory (a shared filesystem); without one an interrupted run restarts.
* ``inline``: in this process, one run after another (tests, debugging).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import fnmatch
import importlib
import io
import json
import multiprocessing
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from impls.common import provenance

#: one thread per worker process; the workers share the machine's cores
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OMP_WAIT_POLICY": "PASSIVE", "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false", "MPLBACKEND": "Agg"}


@dataclass(frozen=True)
class Run:
    """One run of an experiment."""

    run_id: str          # file name of its results (letters, digits, . _ = , - only)
    fingerprint: str     # hash of every setting the run reads: a changed one redoes the run
    worker: str          # "package.module:function", called as function(*args, work_dir=Path)
    args: tuple = ()     # picklable arguments of the worker
    cost: float = 1.0    # relative cost (e.g. update steps): weights the ETA
    arrays: bool = True  # whether the worker returns arrays (an .npz must exist for the run to be done)
    # several runs executed as one (e.g. seeds trained together, vmapped): ((run_id, fingerprint), ...);
    # the worker then returns one (record, arrays) per member, in this order, and each member is
    # written, resumed and counted as done on its own
    members: tuple = ()


def _file_done(run_id: str, fingerprint: str, arrays: bool, runs_dir: Path) -> bool:
    path = Path(runs_dir) / f"{run_id}.json"
    if not path.exists() or (arrays and not (Path(runs_dir) / f"{run_id}.npz").exists()):
        return False
    try:
        return json.loads(path.read_text()).get("fingerprint") == fingerprint
    except (json.JSONDecodeError, OSError):
        return False


def is_done(run: Run, runs_dir: Path) -> bool:
    if run.members:
        return all(_file_done(rid, fp, run.arrays, runs_dir) for rid, fp in run.members)
    return _file_done(run.run_id, run.fingerprint, run.arrays, runs_dir)


class NothingSelected(ValueError):
    """``--only`` matched no planned run: a usage error (``reproduce`` reports it without a traceback)."""


def select(planned: list, patterns: list[str], *, label: str, profile: str, hint: str, echo=print) -> list:
    """The planned runs whose id matches one of the shell ``patterns`` (``reproduce --only``), in their
    order; :class:`NothingSelected` naming ``hint`` (where the ids are listed) when none does."""
    selected = [r for r in planned if any(fnmatch.fnmatchcase(r.run_id, pat) for pat in patterns)]
    if not selected:
        raise NothingSelected(f"--only {patterns}: no planned run of profile {profile!r} matches; planned ids "
                              f"look like {planned[0].run_id!r} ({hint})")
    echo(f"[{label}] --only: {len(selected)} of {len(planned)} planned runs")
    return selected


def _resolve(worker: str) -> Callable:
    module, _, name = worker.partition(":")
    if not name:
        raise ValueError(f"worker {worker!r} must be 'package.module:function'")
    return getattr(importlib.import_module(module), name)


def execute(run: Run, work_dir: str) -> tuple[dict, bytes | None]:
    """Worker side: run the worker and stamp the record (fingerprint, the commit at its start -- and at
    its finish where that differs --, versions, machine, wall time).
    Returns the record and the arrays as .npz bytes (so they travel back to the driver from any node)."""
    commit = provenance.git_commit()                        # the code that runs: HEAD when the run starts
    start = time.perf_counter()
    out = _resolve(run.worker)(*run.args, work_dir=Path(work_dir))
    wall = time.perf_counter() - start
    stamp = {"commit": commit, "versions": provenance.package_versions(), "machine": provenance.machine(),
             "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "worker": worker_layout()}
    if (at_finish := provenance.git_commit()) != commit:    # commits landed while it ran (its worker imported the first)
        stamp["commit_at_finish"] = at_finish
    if run.members:                              # one result per member run, in the members' order
        if len(out) != len(run.members):
            raise RuntimeError(f"{run.worker} returned {len(out)} results for {len(run.members)} member runs")
        # the members ran together: each is charged its share of the wall time
        return [(_stamped(rec, rid, fp, wall / len(run.members), stamp), _npz(arrays))
                for (rid, fp), (rec, arrays) in zip(run.members, out)]
    record, arrays = out
    return _stamped(record, run.run_id, run.fingerprint, wall, stamp), _npz(arrays)


def worker_layout() -> dict:
    """How the worker ran: the cores it was allowed (one: pinned) and how many workers its pool had
    (the local executor's; None elsewhere) -- a rate means little without them."""
    pool = os.environ.get("CVP_POOL_WORKERS")
    return {"affinity": usable_cores(), "pinned": "CVP_PINNED_CORE" in os.environ,
            "pool_workers": int(pool) if pool else None}


def _stamped(record: dict, run_id: str, fingerprint: str, wall: float, stamp: dict) -> dict:
    return {**record, "run_id": run_id, "fingerprint": fingerprint, **stamp, "wall_s": wall}


def _npz(arrays) -> bytes | None:
    if arrays is None:
        return None
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def write_result(runs_dir: Path, record: dict, blob: bytes | None) -> None:
    """Driver side: the .npz first, the JSON last (a JSON on disk means the run is complete)."""
    runs_dir = Path(runs_dir)
    run_id = record["run_id"]
    if blob is not None:
        tmp = runs_dir / f".{run_id}.tmp.npz"
        tmp.write_bytes(blob)
        os.replace(tmp, runs_dir / f"{run_id}.npz")
    tmp_json = runs_dir / f".{run_id}.tmp.json"
    tmp_json.write_text(json.dumps(record, indent=1, default=_json_default))
    os.replace(tmp_json, runs_dir / f"{run_id}.json")


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


@contextlib.contextmanager
def worker_environment():
    """Set :data:`WORKER_ENV` (unless the user set a variable) for processes spawned inside."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update({k: v for k, v in WORKER_ENV.items() if k not in os.environ or k == "MPLBACKEND"})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ----------------------------------------------------------------------------- executors

class InlineExecutor:
    """Runs in this process, one after another."""

    name = "inline"

    def map(self, runs: list[Run], work_dir: Path) -> Iterator[tuple[Run, tuple | None, BaseException | None]]:
        for run in runs:
            try:
                yield run, execute(run, str(work_dir)), None
            except Exception as err:  # noqa: BLE001 -- reported by the driver, the other runs go on
                yield run, None, err


def die_with_parent() -> None:
    """In a worker: ask Linux to send SIGTERM when the driver dies (prctl PR_SET_PDEATHSIG), so that
    killing ``reproduce`` does not leave its workers training on, orphaned; the runs they had resume
    from their checkpoints. A no-op where prctl is not available."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)          # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def pin_to_core(cores) -> None:
    """In a worker: take the next core id from the queue ``cores`` and run on that core alone
    (``sched_setaffinity``). Unpinned, the OS moves busy workers between cores and XLA spreads one
    worker over ~1.5 cores whatever its flags say; pinned, each run has one core and rates compare."""
    core = cores.get()
    os.sched_setaffinity(0, {core})
    os.environ["CVP_PINNED_CORE"] = str(core)      # recorded in the run's machine stamp


def _init_local_worker(cores, n_workers: int) -> None:
    die_with_parent()
    os.environ["CVP_POOL_WORKERS"] = str(n_workers)     # worker_layout() records it
    if cores is not None:
        pin_to_core(cores)


def usable_cores() -> list[int]:
    """The cores this process may run on, in order (where sched_getaffinity exists; else 0..n-1)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:                       # not Linux
        return list(range(os.cpu_count() or 1))


class LocalExecutor:
    """``workers`` spawned processes on this machine (one thread each), which end with the driver.
    ``pin_cores``: worker k runs on the k-th core this process may use, alone (:func:`pin_to_core`);
    Linux only."""

    name = "local"

    def __init__(self, workers: int = 2, pin_cores: bool = False):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if pin_cores and not hasattr(os, "sched_setaffinity"):
            raise ValueError("--pin-cores needs os.sched_setaffinity (Linux); run without it here")
        if pin_cores and workers > len(usable_cores()):
            raise ValueError(f"--pin-cores with {workers} workers needs {workers} cores; this process may use "
                             f"{len(usable_cores())} ({usable_cores()}): use --workers {len(usable_cores())}")
        self.workers, self.pin_cores = workers, pin_cores

    def map(self, runs, work_dir):
        ctx = multiprocessing.get_context("spawn")
        cores = None
        if self.pin_cores:
            cores = ctx.Queue()
            for core in usable_cores()[:self.workers]:
                cores.put(core)
        with worker_environment(), cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                                           initializer=_init_local_worker,
                                                           initargs=(cores, self.workers)) as pool:
            futures = {pool.submit(execute, run, str(work_dir)): run for run in runs}
            try:
                for fut in cf.as_completed(futures):
                    err = fut.exception()
                    yield futures[fut], (None if err else fut.result()), err
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise


class RayExecutor:
    """One Ray task per run, on a local Ray instance (``address=None``) or a cluster."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray  # here, not at the top: Ray is the optional `ray` extra, needed by this executor only
        except ImportError:
            raise ImportError("the ray executor needs Ray: pip install 'ray' (or pip install -e '.[ray]')") from None
        self.ray, self.address, self.num_cpus = ray, address, num_cpus

    def map(self, runs, work_dir):
        ray = self.ray
        started_here = not ray.is_initialized()
        if started_here:
            if not self.address:
                _check_ray_temp_dir()
            kwargs = {"address": self.address} if self.address else {"num_cpus": self.num_cpus,
                                                                    "include_dashboard": False}
            # thread settings reach the workers before they import a framework
            ray.init(**kwargs, runtime_env={"env_vars": ray_worker_env()}, log_to_driver=True,
                     configure_logging=False)
        remote = ray.remote(num_cpus=1, max_retries=0)(execute)
        pending: dict = {}
        try:
            self._check_ray_runs_a_task(started_here)   # before any run: its error shuts down the Ray started here
            pending.update({remote.remote(run, str(work_dir)): run for run in runs})
            while pending:
                # a bounded wait, so that Ctrl-C and signals reach the driver between polls
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=RAY_POLL_S)
                for ref in ready:
                    run = pending.pop(ref)
                    try:
                        yield run, ray.get(ref), None
                    except Exception as err:  # noqa: BLE001 -- a failed task; the others go on
                        yield run, None, err
        finally:
            for ref in pending:            # interrupted: stop what is still running
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()

    def _check_ray_runs_a_task(self, started_here: bool) -> None:
        """Run one empty task (no CPU asked, the job's runtime env) before the runs: a Ray whose
        workers cannot start (its runtime-env agent or raylet failed, a cluster with no room) takes
        tasks and never runs them, and ``ray.wait`` would wait for ever (CI stopped that way once)."""
        ray = self.ray
        timeout = float(os.environ.get("CVP_RAY_START_TIMEOUT_S", RAY_START_TIMEOUT_S))
        probe = ray.remote(num_cpus=0, max_retries=0)(_ray_probe).remote()
        try:
            ray.get(probe, timeout=timeout)
        except ray.exceptions.GetTimeoutError:
            ray.cancel(probe, force=True)
            where = f"the Ray cluster at {self.address}" if self.address else "the local Ray it started"
            raise RayUnavailableError(
                f"{where} ran no task in {timeout:.0f} s (an empty one, asking no CPU): its workers do not "
                "start. Look in /tmp/ray/session_latest/logs (raylet.err, runtime_env_agent.log), or run "
                "without Ray (--executor local); CVP_RAY_START_TIMEOUT_S sets this wait. No run was started"
                + (", and the local Ray was shut down." if started_here else ".")) from None


def _check_ray_temp_dir() -> None:
    """A local Ray's temporary directory may not lie inside the active virtualenv (``$VIRTUAL_ENV``):
    its workers refuse to start ("temp_dir must not be child directory of virtualenv root") and
    ``ray.init`` then waits for them for ever. nox's ``session.create_tmp()`` puts TMPDIR just there
    (``.nox/<session>/tmp``): CI hung on it once. Said before Ray starts, with the fix."""
    venv = os.environ.get("VIRTUAL_ENV")
    if not venv:
        return
    temp = os.environ.get("RAY_TMPDIR") or os.path.join(tempfile.gettempdir(), "ray")
    temp_path, venv_path = Path(temp).resolve(), Path(venv).resolve()
    if temp_path == venv_path or venv_path in temp_path.parents:
        raise RayUnavailableError(
            f"a local Ray would keep its files in {temp_path}, inside the virtual environment {venv_path}, "
            "where its workers refuse to start (Ray: 'temp_dir must not be child directory of virtualenv "
            "root') and ray.init waits for ever. Set TMPDIR (or RAY_TMPDIR) to a folder outside it, e.g. "
            "TMPDIR=/tmp, or run without Ray (--executor local). No run was started.")


class RayUnavailableError(RuntimeError):
    """Ray took a task and ran none within ``CVP_RAY_START_TIMEOUT_S``: no run was started."""


#: seconds Ray gets to run its first (empty) task before the executor gives up with RayUnavailableError
RAY_START_TIMEOUT_S = 300.0
#: seconds between the driver's checks on its running Ray tasks
RAY_POLL_S = 5.0


def _ray_probe() -> int:
    return os.getpid()


#: environment variables that say where data lives: passed on to Ray's workers with WORKER_ENV
DATA_ENV_PREFIXES = ("CVP_", "MINARI_", "D4RL_", "MUJOCO_GL")


def ray_worker_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k.startswith(DATA_ENV_PREFIXES)}
    env.update({k: os.environ.get(k, v) for k, v in WORKER_ENV.items()})
    return env


EXECUTORS = ("local", "ray", "inline")


def make_executor(name: str = "local", *, workers: int = 2, address: str | None = None,
                  pin_cores: bool = False):
    if pin_cores and name != "local":
        raise ValueError(f"--pin-cores pins the local executor's workers; the {name} executor has none to pin")
    if name == "local":
        return LocalExecutor(workers, pin_cores=pin_cores)
    if name == "ray":
        return RayExecutor(address, num_cpus=None if address else workers)
    if name == "inline":
        return InlineExecutor()
    raise ValueError(f"unknown executor {name!r}; choose from {', '.join(EXECUTORS)}")


# ----------------------------------------------------------------------------- the driver

def _fmt_s(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    return f"{seconds / 3600:.1f} h" if seconds >= 5400 else (f"{seconds / 60:.1f} min" if seconds >= 90
                                                               else f"{seconds:.0f} s")


def execute_plan(runs: list[Run], runs_dir: Path, executor=None, *, label: str = "runs",
                 max_runs: int | None = None, echo=print, on_written=None) -> list[tuple[str, str]]:
    """Run every run of ``runs`` that is not done, write each result as it arrives, and print
    progress (runs done / total, ETA weighted by each run's cost). ``max_runs`` stops after that
    many new runs (the rest stay to do). Returns the failures [(run_id, error)]: a failed run
    does not stop the others, and a rerun retries it. ``on_written(record)`` is called after each run
    file is written (the d4rl driver deletes the run's parked checkpoint there)."""
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    ids = [m[0] for r in runs for m in (r.members or [(r.run_id, r.fingerprint)])]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"two runs share an id: {dup[:5]}")
    todo = [r for r in runs if not is_done(r, runs_dir)]
    if max_runs is not None:
        todo = todo[:max_runs]
    executor = executor or LocalExecutor()
    total = len(runs)
    echo(f"[{label}] {total - len([r for r in runs if not is_done(r, runs_dir)])}/{total} runs already done in "
         f"{runs_dir}; running {len(todo)} ({executor.name} executor)")
    if not todo:
        return []
    failures: list[tuple[str, str]] = []
    start = time.perf_counter()
    cost_todo, cost_done = sum(r.cost for r in todo), 0.0
    for k, (run, result, err) in enumerate(executor.map(todo, runs_dir / "_work"), start=1):
        elapsed = time.perf_counter() - start
        cost_done += run.cost
        # the first result says little about the rest (start-up, data made on first use)
        eta = elapsed / cost_done * (cost_todo - cost_done) if cost_done and k >= 2 else float("nan")
        if err is not None:
            failures.append((run.run_id, f"{type(err).__name__}: {err}"))
            echo(f"[{label}] {k}/{len(todo)} {run.run_id} FAILED: {type(err).__name__}: {err}")
            continue
        for record, blob in (result if run.members else [result]):
            write_result(runs_dir, record, blob)
            if on_written is not None:
                try:
                    on_written(record)
                except Exception as exc:  # noqa: BLE001 -- housekeeping must not stop the plan
                    # an error here used to leave the loop: the pool then cancelled every queued run,
                    # waited for the running ones, and wrote none of their results
                    echo(f"[{label}] after writing {record['run_id']}: {type(exc).__name__}: {exc} "
                         "(the run file is written; the other runs go on)")
        echo(f"[{label}] {k}/{len(todo)} {run.run_id} done ({_fmt_s(elapsed)} elapsed, ETA {_fmt_s(eta)})")
    return failures

