"""One core per measured path, enforced and shown.

Every measured path (an update, train()'s loop, a library's matrix products) runs in a process of
its own, pinned with ``os.sched_setaffinity`` to the core(s) its row claims before any framework
starts a thread, so that every thread it (or XLA, MKL, OpenBLAS, oneDNN) starts stays there: XLA
ignores ``XLA_FLAGS``' thread settings, affinity is what makes jax one core. Each round the process
reports its wall time and its CPU time (``time.process_time``: every thread of the process), its
affinity and every thread's allowed cores (``/proc/self/task/*/status``). A row is **refused**
(:func:`row_status`) when a round's CPU time exceeds ``CPU_OVER_WALL_LIMIT`` x its cores x its wall
time (it used cores it does not claim), or when it ran off its cores.

    ctx = worker_context(preload=("numpy", "torch"))
    w = Worker("fused", "benchmarks.paths:update_path", {...}, cores={0}, ctx=ctx)
    w.wait_ready()
    rounds = interleaved_rounds({"fused": [w], ...}, rounds=5)
    row_status([r["entries"]["fused"]["workers"][0] for r in rounds], cores=[0])

The rounds interleave the paths (order rotated each round) and read the per-core busy ticks of
``/proc/stat`` around every entry, so that other work on the machine shows (:func:`load_summary`).

    python -m benchmarks.pinned --core 0 -- COMMAND ...     run COMMAND pinned to core 0 (exec)
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing as mp
import os
import statistics
import sys
import threading
import time
import traceback
from collections.abc import Callable

#: a round whose CPU time exceeds this x its cores x its wall time is refused
CPU_OVER_WALL_LIMIT = 1.1
#: CPU flags the report names (vector and matrix units)
FLAGS_SHOWN = ("avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8")
#: flags that mean bfloat16 matrix units (AMX tiles, or AVX-512 BF16 dot products)
BF16_UNIT_FLAGS = ("amx_bf16", "avx512_bf16")
#: the thread-count variables of OpenMP, MKL and OpenBLAS, set to the row's thread count in its process
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
#: the share of a core other work may take on any core, over a measurement, for the load to count as quiet
QUIET_OTHERS = 0.05


# ---------------------------------------------------------------------------------------- machine

def parse_cpu_list(text: str) -> set[int]:
    """'0-2,5' -> {0, 1, 2, 5} (the kernel's cpu-list format)."""
    cores: set[int] = set()
    for part in text.strip().split(","):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        cores.update(range(int(lo), int(hi or lo) + 1))
    return cores


def thread_cores(pid: int | str = "self") -> list[set[int]]:
    """The cores each thread of process ``pid`` may run on (``Cpus_allowed_list`` of every task)."""
    out = []
    base = f"/proc/{pid}/task"
    for tid in os.listdir(base):
        try:
            with open(f"{base}/{tid}/status") as fh:
                for line in fh:
                    if line.startswith("Cpus_allowed_list:"):
                        out.append(parse_cpu_list(line.split(":", 1)[1]))
                        break
        except OSError:                       # the thread ended meanwhile
            continue
    return out


def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def bf16_units(flags: set[str]) -> bool:
    """Whether the CPU has bfloat16 matrix units (``BF16_UNIT_FLAGS``)."""
    return any(f in flags for f in BF16_UNIT_FLAGS)


def physical_cores() -> int | None:
    """Distinct (physical id, core id) pairs of /proc/cpuinfo (None where it does not say)."""
    pairs, phys = set(), None
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = (p.strip() for p in line.partition(":"))
                if key == "physical id":
                    phys = value
                elif key == "core id":
                    pairs.add((phys, value))
    except OSError:
        return None
    return len(pairs) or None


def machine_info() -> dict:
    """CPU model, the flags of ``FLAGS_SHOWN`` it has, logical and physical cores, this process's
    affinity mask, the package versions."""
    from impls.common.provenance import machine, package_versions

    flags = cpu_flags()
    return {**machine(), "flags": [f for f in FLAGS_SHOWN if f in flags], "bf16_units": bf16_units(flags),
            "physical_cores": physical_cores(), "affinity": sorted(os.sched_getaffinity(0)),
            "versions": package_versions()}


def read_proc_stat() -> dict[int, tuple[int, int]]:
    """{core: (busy ticks, total ticks)} from /proc/stat; busy = user + nice + system + irq + softirq
    + steal (time the hypervisor gave to others counts as other work), total adds idle and iowait."""
    out = {}
    with open("/proc/stat") as fh:
        for line in fh:
            if not line.startswith("cpu") or line.startswith("cpu "):
                continue
            name, *vals = line.split()
            v = [int(x) for x in vals[:8]] + [0] * max(0, 8 - len(vals))
            user, nice, system, idle, iowait, irq, softirq, steal = v[:8]
            busy = user + nice + system + irq + softirq + steal
            out[int(name[3:])] = (busy, busy + idle + iowait)
    return out


def stat_delta(before: dict, after: dict) -> dict[str, list[int]]:
    """Per core (as a string key, for JSON): [busy ticks, total ticks] between two snapshots."""
    return {str(c): [after[c][0] - before[c][0], after[c][1] - before[c][1]] for c in after if c in before}


# ---------------------------------------------------------------------------------------- workers

class WorkerError(RuntimeError):
    pass


_CTX: dict[tuple, object] = {}


def worker_context(preload: tuple[str, ...] = ("numpy",)):
    """The multiprocessing context workers start from: a fork server that imported ``preload`` once
    (with one thread per library: ``benchmarks._thread_env`` first), so that a worker does not pay
    torch's import again. Falls back to ``spawn`` where there is no fork server."""
    key = tuple(preload)
    if key not in _CTX:
        try:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(["benchmarks._thread_env", *preload])
        except ValueError:
            ctx = mp.get_context("spawn")
        _CTX[key] = ctx
    return _CTX[key]


def _resolve(target: str) -> Callable:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def _placement() -> dict:
    threads = thread_cores()
    return {"affinity": sorted(os.sched_getaffinity(0)), "n_threads": len(threads),
            "thread_cores": sorted(set().union(*threads)) if threads else []}


def _set_threads(n: int) -> None:
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


def _child_main(conn, spec: dict) -> None:
    """A worker process: pin (before building anything), build the path, then time rounds on request."""
    if spec["pin"]:
        os.sched_setaffinity(0, spec["cores"])
    for k in THREAD_ENV:
        os.environ[k] = str(spec["threads"])
    _set_threads(spec["threads"])
    try:
        run, info = _resolve(spec["factory"])(**spec["kwargs"])
        _set_threads(spec["threads"])
        conn.send(("ready", {"info": info, "build_cpu_s": time.process_time(), **_placement()}))
    except BaseException:  # noqa: BLE001 - whatever it is, the coordinator reports it with the traceback
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        msg = conn.recv()
        if msg[0] == "quit":
            return
        try:
            w0, c0 = time.perf_counter(), time.process_time()
            extra = run()
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            conn.send(("done", {"wall": wall, "cpu": cpu, "extra": extra or {}, **_placement()}))
        except BaseException:  # noqa: BLE001 - as above
            conn.send(("error", traceback.format_exc()))
            return


class Worker:
    """One path in its own process, pinned to ``cores`` (``pin=False``: left on this process's whole
    affinity mask, what the bench never does; the pinning test's unpinned control). ``factory``:
    "module:function" returning (run, info); run() does one round's work and may return a dict."""

    def __init__(self, name: str, factory: str, kwargs: dict | None = None, *, cores, threads: int = 1,
                 pin: bool = True, ctx=None, timeout: float = 1800.0):
        self.name, self.cores, self.threads, self.pin = name, sorted(cores), int(threads), pin
        self.timeout = timeout
        ctx = ctx or worker_context()
        self.conn, child = ctx.Pipe()
        spec = {"factory": factory, "kwargs": kwargs or {}, "cores": self.cores, "threads": self.threads, "pin": pin}
        self.proc = ctx.Process(target=_child_main, args=(child, spec), daemon=True, name=f"bench-{name}")
        self.proc.start()
        child.close()
        self.ready: dict | None = None

    def _recv(self):
        if not self.conn.poll(self.timeout):
            self.kill()
            raise WorkerError(f"{self.name}: no answer in {self.timeout:.0f} s")
        try:
            kind, payload = self.conn.recv()
        except EOFError as exc:
            raise WorkerError(f"{self.name}: the worker process ended (exit code {self.proc.exitcode})") from exc
        if kind == "error":
            raise WorkerError(f"{self.name} failed in its process:\n{payload}")
        return payload

    def wait_ready(self) -> dict:
        self.ready = self._recv()
        return self.ready

    def start_round(self) -> None:
        self.conn.send(("round",))

    def finish_round(self) -> dict:
        return {"name": self.name, "cores": self.cores, "threads": self.threads, **self._recv()}

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)

    def close(self) -> None:
        with contextlib.suppress(OSError):             # the worker ended already
            self.conn.send(("quit",))
        self.proc.join(10)
        self.kill()
        self.conn.close()


def run_entry(workers: list[Worker]) -> list[dict]:
    """One round of an entry: every worker of it at once (two pinned copies on two cores, say)."""
    for w in workers:
        w.start_round()
    return [w.finish_round() for w in workers]


def interleaved_rounds(entries: dict[str, list[Worker]], rounds: int, warmup_rounds: int = 1, *,
                       stat: Callable[[], dict] = read_proc_stat, clock: Callable[[], float] = time.perf_counter,
                       progress: Callable[[str], None] | None = None) -> list[dict]:
    """Every entry once per round (the order rotated each round, so that no entry always follows the
    same one), after ``warmup_rounds`` untimed ones. Per round: {"order", "loadavg" (after it),
    "entries": {name: {"workers": [each worker's round], "elapsed": the coordinator's seconds,
    "ticks": /proc/stat's per-core [busy, total] ticks over the entry}}}."""
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    names = list(entries)
    for r in range(warmup_rounds):
        for name in names:
            run_entry(entries[name])
        if progress:
            progress(f"warm-up round {r + 1}/{warmup_rounds} done")
    out = []
    for r in range(rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        rec = {}
        for name in order:
            s0, t0 = stat(), clock()
            workers = run_entry(entries[name])
            t1, s1 = clock(), stat()
            rec[name] = {"workers": workers, "elapsed": t1 - t0, "ticks": stat_delta(s0, s1)}
        out.append({"order": order, "entries": rec, "loadavg": list(os.getloadavg())})
        if progress:
            progress(f"round {r + 1}/{rounds} done")
    return out


# ---------------------------------------------------------------------------------------- verdicts

def round_check(rnd: dict, cores: list[int], limit: float = CPU_OVER_WALL_LIMIT) -> list[str]:
    """Why one worker's round is not a measurement of its claimed ``cores`` (empty: it is)."""
    reasons = []
    if rnd["cpu"] > limit * len(cores) * rnd["wall"]:
        reasons.append(f"CPU time {rnd['cpu']:.3g} s > {limit:g} x {len(cores)} core(s) x wall {rnd['wall']:.3g} s "
                       f"(CPU/wall {rnd['cpu'] / rnd['wall']:.2f}): it used cores its row does not claim")
    if sorted(rnd.get("affinity", cores)) != sorted(cores):
        reasons.append(f"affinity {rnd.get('affinity')} is not the claimed cores {sorted(cores)}: not pinned")
    stray = set(rnd.get("thread_cores", cores)) - set(cores)
    if stray:
        reasons.append(f"threads allowed on cores {sorted(stray)} outside {sorted(cores)}")
    return reasons


def row_status(rounds: list[dict], cores: list[int], limit: float = CPU_OVER_WALL_LIMIT) -> dict:
    """A row (one worker's timed rounds): accepted, or refused with the reasons (each said once)."""
    ratios = [r["cpu"] / r["wall"] for r in rounds if r["wall"] > 0]
    over = [x for x in ratios if x > limit * len(cores)]
    reasons = []
    if over:                                   # one line for the CPU rule, with the worst round
        reasons.append(f"CPU/wall up to {max(ratios):.2f} in {len(over)} of {len(ratios)} rounds, above the "
                       f"limit {limit:g} x {len(cores)} core(s): it used cores its row does not claim")
    others = (why for rnd in rounds for why in round_check(rnd, cores, limit) if not why.startswith("CPU time"))
    reasons += list(dict.fromkeys(others))
    return {"accepted": not reasons, "reasons": reasons, "cores": sorted(cores),
            "cpu_over_wall_max": max(ratios) if ratios else None,
            "cpu_over_wall_median": statistics.median(ratios) if ratios else None}


def load_summary(rounds: list[dict], hz: float | None = None) -> dict:
    """Per core over a set of rounds: the busy share of the core (/proc/stat), the share our workers
    account for (a worker's CPU seconds on its core; a worker on k cores counts 1/k on each), and
    the rest: other work. Quiet when no core has more than ``QUIET_OTHERS`` of other work."""
    hz = hz or os.sysconf("SC_CLK_TCK")
    busy: dict[str, float] = {}
    total: dict[str, float] = {}
    ours: dict[str, float] = {}
    for rnd in rounds:
        for entry in rnd["entries"].values():
            for core, (b, t) in entry["ticks"].items():
                busy[core] = busy.get(core, 0) + b
                total[core] = total.get(core, 0) + t
            for w in entry["workers"]:
                for core in w["cores"]:
                    ours[str(core)] = ours.get(str(core), 0.0) + w["cpu"] / len(w["cores"])
    per_core = {}
    for core in sorted(total, key=int):
        if not total[core]:
            continue
        b, o = busy[core] / total[core], ours.get(core, 0.0) * hz / total[core]
        per_core[core] = {"busy": b, "ours": min(o, 1.0), "others": max(0.0, b - o)}
    worst = max((v["others"] for v in per_core.values()), default=0.0)
    return {"per_core": per_core, "others_max": worst, "quiet": worst <= QUIET_OTHERS}


# ---------------------------------------------------------------------------------------- a fake path

def busy_threads(threads: int = 8, seconds: float = 1.0, size: int = 256, stack: int = 32, nice: int = 0):
    """A fake path (the pinning test's): each round, ``threads`` Python threads multiply a stack of
    ``stack`` ``size`` x ``size`` float32 matrices by one matrix with numpy until ``seconds`` have
    passed (one call is one C loop over the stack with the GIL released throughout). Unpinned on two
    cores it takes both; pinned it takes one, however many threads it has.

    ``nice`` < 0: the process's priority is raised to it first where it may be (root), else left:
    busy processes at a higher priority than the test's would otherwise hold the fake to less than
    one core's worth of their share (8 threads at nice 0 got 0.46 of a core beside two nice -10
    processes; at nice -10, 1.5 cores)."""
    import numpy as np

    raised = 0
    if nice < 0:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)       # the threads started below inherit it
            raised = nice
        except PermissionError:
            pass
    rng = np.random.default_rng(0)
    a = rng.standard_normal((stack, size, size), dtype=np.float32)
    b = rng.standard_normal((size, size), dtype=np.float32)
    c = np.empty_like(a)                   # shared by every thread: the fake's results are never read

    def spin(deadline):
        while time.perf_counter() < deadline:
            np.matmul(a, b, out=c)

    def run():
        deadline = time.perf_counter() + seconds
        pool = [threading.Thread(target=spin, args=(deadline,)) for _ in range(threads)]
        for t in pool:
            t.start()
        for t in pool:
            t.join()
        return {"steps": 1}

    return run, {"kind": "fake", "threads_started": threads, "steps_per_round": 1, "nice": raised}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 3 or argv[0] != "--core" or "--" not in argv:
        print("usage: python -m benchmarks.pinned --core C -- COMMAND [ARGS ...]", file=sys.stderr)
        return 2
    os.sched_setaffinity(0, {int(argv[1])})
    cmd = argv[argv.index("--") + 1:]
    os.execvp(cmd[0], cmd)
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
