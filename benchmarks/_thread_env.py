"""Imported first in the bench's fork server (benchmarks/pinned.py), before numpy and torch: one
thread per library unless the caller said otherwise (a worker sets its own row's count)."""

import os

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
