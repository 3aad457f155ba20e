"""Process memory policy for episode generation: keep freed heap memory for reuse.

Every episode allocates a few MB of fresh arrays (the sampled time, speed and angle
rows, the lifted recursion's output, the measured signals; 640 kB for one signal of
a 1 s, 8-sensor episode at 10 kHz). With glibc's default policy, blocks above its
mmap threshold (128 kB, adjusted dynamically) get their own ``mmap`` and go back to
the operating system when freed, and the heap top is trimmed; so the next episode's
arrays touch new pages, and each first touch is a page fault (several microseconds on
the shared virtual machine, where the zeroed pages come from the hypervisor).
Measured: a ``paper-8sensor`` episode simulation 2.4 ms -> 1.2 ms and an environment
reset 5.0 -> 3.1 ms CPU (load 2) with ``MALLOC_MMAP_THRESHOLD_=32 MiB``, the same
numbers bit for bit (the allocator does not change any arithmetic).

:func:`retain_freed_memory` sets that policy for the running process through
glibc's ``mallopt``: blocks below :data:`MMAP_THRESHOLD_BYTES` come from the heap,
and up to :data:`TRIM_THRESHOLD_BYTES` of free memory at the heap top is kept. The
cost is memory: the process keeps its peak heap (tens of MB for the environments
and the runner's workers). The environments, the runner and its workers call it;
``ROTORFDI_BENCH_KEEP_FREED_MEMORY=0`` in the environment turns it off. On other C
libraries (macOS, Windows, musl) it does nothing.
"""

from __future__ import annotations

import os

__all__ = [
    "MMAP_THRESHOLD_BYTES",
    "TRIM_THRESHOLD_BYTES",
    "OPT_OUT_VARIABLE",
    "retain_freed_memory",
]

#: Blocks below this size (bytes) come from the heap (glibc's own dynamic maximum).
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
#: Free memory at the heap top kept instead of returned to the OS (bytes).
TRIM_THRESHOLD_BYTES = 64 * 1024 * 1024
#: Environment variable; "0" turns :func:`retain_freed_memory` off.
OPT_OUT_VARIABLE = "ROTORFDI_BENCH_KEEP_FREED_MEMORY"

# glibc <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

_state: dict = {}


def retain_freed_memory() -> bool:
    """Keep freed heap memory in this process for reuse (glibc ``mallopt``; see the module).

    Idempotent (the first call decides). Returns True if the policy is in effect, False
    where it does not apply (not glibc, or ``ROTORFDI_BENCH_KEEP_FREED_MEMORY=0``).
    Results never depend on it: only where the arrays live changes.
    """
    pid = os.getpid()
    if _state.get("pid") == pid:  # a forked child repeats the (cheap) call for itself
        return _state["on"]
    on = False
    if os.environ.get(OPT_OUT_VARIABLE, "1").strip() != "0":
        try:
            import ctypes

            libc = ctypes.CDLL(None)
            mallopt = libc.mallopt  # AttributeError where the C library has none
            gnu = libc.gnu_get_libc_version  # glibc only (musl's mallopt does nothing)
            on = bool(gnu) and bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
                mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
        except (OSError, AttributeError):
            on = False
    _state.update(pid=pid, on=on)
    return on
