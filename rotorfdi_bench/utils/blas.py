"""The process's BLAS libraries, found once (threadpoolctl).

One controller serves the thread limit of episode generation
(:func:`rotorfdi_bench.episodes.threads.single_threaded_blas`) and the thread counts that
key the bit-exactness probes of :mod:`rotorfdi_bench.utils.toeplitz`.
"""

from __future__ import annotations

import functools

__all__ = ["blas_controller", "blas_thread_counts"]


@functools.lru_cache(maxsize=1)
def blas_controller():
    """threadpoolctl's controller of the loaded BLAS and OpenMP libraries, created on
    first use (the lookup costs about 1 ms; its callers load scipy's BLAS before)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@functools.lru_cache(maxsize=1)
def _thread_count_getters() -> tuple:
    return tuple(c.get_num_threads for c in blas_controller().lib_controllers
                 if c.user_api == "blas")


def blas_thread_counts() -> tuple:
    """Present thread counts of the loaded BLAS libraries (about 1.5 us each)."""
    return tuple(get() for get in _thread_count_getters())
