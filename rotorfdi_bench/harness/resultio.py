"""Writing a run's result files: sealed rows, batches of atomic files, phase times.

The runner's main process writes one result file per (detector, episode) as results
arrive (:mod:`.runner`); this module turns a result row into its file's bytes
(:func:`seal_row`) and writes a task's files together (:func:`write_files_atomically`).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

from ..utils.jsonio import atomic_write_bytes, write_temporary
from .rundir import RunDir, sealed_result

__all__ = ["seal_row", "write_files_atomically", "PhaseClock", "FSYNC_THREADS"]


def seal_row(rd: RunDir, row: dict, rig_seeds: list[int]) -> tuple[bool, list]:
    """Seal one result row in place, with the episode's ``rig`` (``row`` is then the
    result file's content); write its example trace. Returns whether it is to be
    persisted and the ``(path, bytes)`` of its result file (none if not); the row is
    serialised once for both (:func:`~.rundir.sealed_result`)."""
    key = row.pop("detector_key")
    persist = row.pop("persist", True)
    example = row.pop("_example", None)
    row["rig"] = rig_seeds[int(row["episode"])]
    row["detector_key"] = key
    sealed, data = sealed_result(row)
    content_sha256 = sealed.pop("content_sha256")
    row.update(sealed)  # result_version and content_sha256 (last), checked on reading
    row["content_sha256"] = content_sha256
    if example is not None:  # npz bytes (tasks.npz_bytes in the scoring task)
        atomic_write_bytes(rd.example_path(key, row["episode"]), example)
    if not persist:
        return False, []
    return True, [(rd.result_path(key, row["episode"]), data)]


#: Threads that fsync one batch of files (:func:`write_files_atomically`).
FSYNC_THREADS = 8


def write_files_atomically(files: list[tuple[Path, bytes]]) -> None:
    """Write each ``(path, data)`` as :func:`~rotorfdi_bench.utils.jsonio.atomic_write_bytes`
    does (its temporary file, :func:`~rotorfdi_bench.utils.jsonio.write_temporary`,
    fsynced, then renamed over ``path``), with the fsyncs of the batch in parallel threads.

    One fsync after the other costs a journal commit each (measured on this machine's
    ext4: 3.8 ms per result file, 6.8 s of the main thread for the 1800 files of
    paper-8sensor); fsyncs in flight together share a commit (0.25 ms per file). Every
    file is still complete on disk before its rename, and a failure removes the batch's
    temporary files. The threads end before this returns (nothing is left running when
    the process pool forks new workers).
    """
    from concurrent.futures import ThreadPoolExecutor

    opened: list[tuple[int, Path, Path]] = []
    try:
        for path, data in files:
            fd, tmp = write_temporary(path, data)
            opened.append((fd, tmp, Path(path)))
        if len(opened) > 1:
            with ThreadPoolExecutor(min(FSYNC_THREADS, len(opened))) as pool:
                list(pool.map(os.fsync, [fd for fd, _, _ in opened]))
        elif opened:
            os.fsync(opened[0][0])
        for i, (fd, tmp, path) in enumerate(opened):
            os.close(fd)
            opened[i] = (-1, tmp, path)
            os.replace(tmp, path)
    except BaseException:
        for fd, tmp, _ in opened:
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
            with contextlib.suppress(OSError):  # gone already if it was renamed
                os.unlink(tmp)
        raise


class PhaseClock:
    """Wall and main-process CPU time of consecutive phases of a run."""

    def __init__(self, t_start: float, c_start: float):
        self.times: dict[str, dict[str, float]] = {}
        self._t, self._c = t_start, c_start

    def mark(self, name: str) -> None:
        t, c = time.perf_counter(), time.process_time()
        self.times[name] = {"wall_s": t - self._t, "cpu_s": c - self._c}
        self._t, self._c = t, c
