"""Benchmark settings applied before any framework is imported: one thread per path (the
machine's cores are shared; ratios are measured side by side in one process)."""

import os

# XLA's CPU client reads its thread settings once, when jax first initialises its backend
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
