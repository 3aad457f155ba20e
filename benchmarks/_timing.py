"""Shared set-up of the benchmark scripts (imported before numpy).

Importing this module pins BLAS/OpenMP to one thread (the comparisons measure the
algorithms; multi-threaded OpenBLAS on small matrices only adds synchronisation on a
shared 2-core machine) and provides :func:`best_time`.
"""

from __future__ import annotations

import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__all__ = ["best_time"]


def best_time(fn, repeat: int) -> float:
    """Smallest wall time (s) of ``repeat`` calls of ``fn()``."""
    best = float("inf")
    for _ in range(max(1, int(repeat))):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
