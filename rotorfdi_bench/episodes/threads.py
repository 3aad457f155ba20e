"""BLAS thread limit of episode generation (out of assembly.py: its 500-line limit)."""

from __future__ import annotations

from ..utils.blas import blas_controller

__all__ = ["single_threaded_blas"]


def single_threaded_blas():
    """Context: BLAS on one thread while episodes are built and simulated.

    Their matrices are small (tens of states, stacks of 16): a multi-threaded BLAS only
    adds synchronisation, which on a loaded 2-core machine made episode generation 12x
    slower (51 vs 4.1 ms per ``paper-8sensor`` episode, measured). The results do not
    depend on the thread count (``tests/test_determinism.py``). About 10 us per call.
    """
    return blas_controller().limit(limits=1, user_api="blas")
