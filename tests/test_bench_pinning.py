"""The bench pins each path to one core and refuses a row that used more (issue 35): a fake path
of many threads multiplying matrices with numpy (its BLAS calls release the GIL), timed through
the bench's own worker, is refused unpinned and accepted pinned to one core. The facts the test
holds the verdicts to are its own: the child's CPU ticks read from /proc/<pid>/stat by this
process around the round, and the cores every thread of the child may run on. Where the machine
gives the unpinned fake no second core (loaded by work of a higher priority), the CPU rule's half
is skipped with the cores it got; the affinity's half still runs."""

from __future__ import annotations

import os
import time

import pytest

from benchmarks import pinned

CORES = sorted(os.sched_getaffinity(0))


def _cpu_ticks(pid: int) -> int:
    """utime + stime of process ``pid`` in clock ticks (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def _timed_round(worker):
    """One round through the bench, with this process's own reading of the child's CPU and wall."""
    t0, c0 = time.perf_counter(), _cpu_ticks(worker.proc.pid)
    rnd = pinned.run_entry([worker])[0]
    wall, cpu = time.perf_counter() - t0, (_cpu_ticks(worker.proc.pid) - c0) / os.sysconf("SC_CLK_TCK")
    return rnd, cpu / wall


@pytest.mark.skipif(len(CORES) < 2, reason=f"needs 2 cores in the affinity mask, has {CORES}")
def test_an_unpinned_multithreaded_row_is_refused_and_the_pinned_one_accepted():
    ctx = pinned.worker_context(preload=("numpy",))
    core = [CORES[0]]
    # 8 threads at nice -10 where the test may raise its priority (root): other work at a higher priority
    # than the test's would otherwise keep the unpinned fake below 1.1 cores (the campaign's runs here)
    kwargs = {"threads": 8, "seconds": 1.0, "nice": -10}
    loose = pinned.Worker("fake_unpinned", "benchmarks.pinned:busy_threads", kwargs, cores=core, pin=False, ctx=ctx)
    tight = pinned.Worker("fake_pinned", "benchmarks.pinned:busy_threads", kwargs, cores=core, ctx=ctx)
    try:
        loose.wait_ready(), tight.wait_ready()
        for _ in range(3):                  # a loaded machine may give the fake no second core for a while
            rnd_loose, seen_loose = _timed_round(loose)
            if seen_loose > 1.15:
                break
        rnd_tight, seen_tight = _timed_round(tight)
        threads_tight = pinned.thread_cores(tight.proc.pid)
    finally:
        loose.close(), tight.close()
    # the facts, seen from outside the child: pinned it took at most one core, every thread on it
    assert seen_tight <= 1.05
    assert threads_tight and all(t == set(core) for t in threads_tight)
    refused = pinned.row_status([rnd_loose], core)
    accepted = pinned.row_status([rnd_tight], core)
    assert not refused["accepted"] and any("not pinned" in r for r in refused["reasons"])
    assert accepted["accepted"], accepted["reasons"]
    assert rnd_tight["affinity"] == core and rnd_tight["thread_cores"] == core
    assert rnd_tight["n_threads"] >= 1
    if seen_loose <= 1.15:
        pytest.skip(f"the machine gave the unpinned fake only {seen_loose:.2f} cores (loaded): the CPU rule's "
                    "refusal is untested this time (the affinity's was)")
    # seen from outside, the unpinned fake took more than 1.1 cores: refused by the CPU rule too
    assert any("CPU/wall" in r and "above the limit 1.1" in r for r in refused["reasons"])


def test_the_cpu_rule_counts_the_cores_a_row_claims():
    """Hand-made rounds: 1.5 s of CPU in 1 s is refused for one core, accepted for two; 1.1 x is the edge."""
    one = {"wall": 1.0, "cpu": 1.5, "affinity": [0], "thread_cores": [0]}
    two = {"wall": 1.0, "cpu": 1.5, "affinity": [0, 1], "thread_cores": [0, 1]}
    edge = {"wall": 1.0, "cpu": 1.1, "affinity": [0], "thread_cores": [0]}
    assert not pinned.row_status([one], [0])["accepted"]
    assert pinned.row_status([two], [0, 1])["accepted"]
    assert pinned.row_status([edge], [0])["accepted"]
    stray = {"wall": 1.0, "cpu": 0.9, "affinity": [0], "thread_cores": [0, 1]}
    assert pinned.row_status([stray], [0])["reasons"] == ["threads allowed on cores [1] outside [0]"]
