"""Settings for the pytest-benchmark timings here (benchmarks/test_alg1_step.py), applied before any
framework is imported: one thread per library. XLA ignores ``XLA_FLAGS``' thread settings on CPU,
so the flags alone do not make jax one core: nox runs these tests pinned to one core
(``python -m benchmarks.pinned --core C -- pytest ...``), and the CVP-SAC bench pins every path in a
process of its own (benchmarks/bench.py)."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def pytest_benchmark_update_machine_info(config, machine_info):
    """The cores the run could use (the report says whether it was pinned)."""
    if hasattr(os, "sched_getaffinity"):
        machine_info["affinity"] = sorted(os.sched_getaffinity(0))
