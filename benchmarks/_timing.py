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

__all__ = ["best_time", "best_times"]


def best_time(fn, repeat: int) -> float:
    """Smallest wall time (s) of ``repeat`` calls of ``fn()``."""
    return best_times(fn, repeat)[0]


def best_times(fn, repeat: int) -> tuple[float, float]:
    """Smallest wall time and smallest process CPU time (s) of ``repeat`` calls of ``fn()``.

    The CPU time is what the call costs this process; on a shared machine the wall time
    also contains the time other processes held the core.
    """
    best_wall = best_cpu = float("inf")
    for _ in range(max(1, int(repeat))):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        best_wall = min(best_wall, time.perf_counter() - w0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return best_wall, best_cpu
