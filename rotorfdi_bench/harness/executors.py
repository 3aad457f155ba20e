"""Executors of the runner's tasks: in-process, a local process pool, dask.distributed.

All three have the same small interface:

``n_parallel``
    How many tasks run at once (used to size the tasks).
``share(blobs) -> dict``
    Handles of large inputs used by many tasks (the fitted detectors); identity
    except on dask, where they are scattered once to every worker.
``map_unordered(fn, [(tag, args), ...])``
    Yields ``(tag, fn(*args))`` as the tasks finish, in any order.
``close()``
    Release the workers.

Each result depends only on its task's arguments, never on the executor. For that
every task body runs under :func:`task_thread_limits` (one BLAS / OpenMP thread): the
round-off of a multi-threaded BLAS depends on its thread count, and the designs
amplify round-off, so a fit in a process with 2 BLAS threads and the same fit in a
single-threaded worker can give different thresholds. The limit is applied by the task
functions themselves (:mod:`rotorfdi_bench.harness.tasks`), not by the executors, so
no executor can run a task without it. It also avoids oversubscription: the episodes
run in parallel already, and small-matrix kernels (16-32 states) run many times slower
with several BLAS threads per worker.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
from collections.abc import Iterator

__all__ = ["SerialExecutor", "PoolExecutor", "DaskExecutor", "make_executor",
           "task_thread_limits", "TASK_THREADS"]

#: BLAS / OpenMP threads of every fit and scoring task, in every executor.
TASK_THREADS = 1

@contextlib.contextmanager
def task_thread_limits() -> Iterator[None]:
    """Run the body with :data:`TASK_THREADS` BLAS and OpenMP threads (threadpoolctl).

    In the main thread of a process (in-process runs, pool workers) the previous
    limits are restored on exit. A worker thread (dask) keeps the limit: OpenBLAS
    with pthreads has one thread pool per process, and restoring it while another
    worker thread of the process still runs a task would change the setting under that
    task; worker threads exist to run tasks anyway.

    Raises
    ------
    RuntimeError
        If a library still runs more threads inside the body. With threadpoolctl >= 3.8
        only one thread of a process may change OpenBLAS's process-wide setting, so this
        happens when another thread holds a limit of its own (for example a caller's
        ``threadpool_limits`` around a dask cluster with ``processes=False``); results
        would then depend on it.
    """
    from threadpoolctl import threadpool_info, threadpool_limits

    with contextlib.ExitStack() as stack:
        limiter = threadpool_limits(limits=TASK_THREADS)
        if threading.current_thread() is threading.main_thread():
            # as a context: restores the limits and releases threadpoolctl's control
            stack.enter_context(limiter)
        over = [(lib.get("prefix"), lib["num_threads"]) for lib in threadpool_info()
                if lib["num_threads"] > TASK_THREADS]
        if over:
            raise RuntimeError(
                f"cannot limit BLAS/OpenMP to {TASK_THREADS} thread(s) in this thread "
                f"(still {over}): another thread of the process holds a threadpoolctl "
                "limit; run dask workers as processes, or release that limit")
        yield


class SerialExecutor:
    """Run every task in the calling process, one after the other (``workers=1``)."""

    n_parallel = 1

    def share(self, blobs: dict) -> dict:
        """Handles of large task inputs (identity here; scattered once on dask)."""
        return blobs

    def map_unordered(self, fn, arg_list):
        for tag, args in arg_list:
            yield tag, fn(*args)

    def close(self) -> None:
        pass


class PoolExecutor:
    """A local process pool of ``workers`` processes (forked where the OS allows)."""

    def __init__(self, workers: int):
        from concurrent.futures import ProcessPoolExecutor

        # fork: workers inherit the imported package (fast start, no re-import per worker)
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        self.n_parallel = workers

    def share(self, blobs: dict) -> dict:
        return blobs

    def map_unordered(self, fn, arg_list):
        from concurrent.futures import FIRST_COMPLETED, wait

        futures = {self.pool.submit(fn, *args): tag for tag, args in arg_list}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield futures[f], f.result()
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


def _import_distributed():
    try:
        import distributed  # noqa: F401
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ValueError(
            "--dask needs dask.distributed, which is not installed; install the optional "
            "extra: pip install 'rotorfdi-bench[dask]' (or pip install 'dask[distributed]')"
        ) from exc
    return Client, LocalCluster, as_completed


class DaskExecutor:
    """dask.distributed: ``"local"`` (a LocalCluster), a scheduler address, or a Client.

    Parameters
    ----------
    dask : str or distributed.Client
        ``"local"`` starts a LocalCluster of ``workers`` single-threaded worker
        processes; any other string is a scheduler address (``"tcp://host:8786"``);
        a client is used as given (and not closed).
    workers : int
        LocalCluster size.
    """

    def __init__(self, dask, workers: int):
        Client, LocalCluster, as_completed = _import_distributed()
        self._as_completed = as_completed
        self._own_cluster = None
        self._own_client = False
        if isinstance(dask, str):
            if dask == "local":
                import logging

                self._own_cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                                 processes=True, dashboard_address=None,
                                                 silence_logs=logging.WARNING)
                self.client = Client(self._own_cluster)
            else:
                try:
                    self.client = Client(dask, timeout="20s")
                except OSError as exc:
                    raise ValueError(
                        f"--dask: cannot connect to scheduler {dask!r}: {exc}") from exc
            self._own_client = True
        else:
            self.client = dask  # a distributed.Client given by the caller
        try:
            n = sum(self.client.nthreads().values())
        except Exception:
            n = max(1, workers)
        self.n_parallel = max(1, n)

    def share(self, blobs: dict) -> dict:
        """Scatter the fitted detectors once to every worker (not into each task graph)."""
        keys = list(blobs)
        if not keys:
            return {}
        futures = self.client.scatter([blobs[k] for k in keys], broadcast=True)
        return dict(zip(keys, futures, strict=True))

    def map_unordered(self, fn, arg_list):
        tags = {}
        futures = []
        for tag, args in arg_list:
            f = self.client.submit(fn, *args, pure=False)
            tags[f.key] = tag
            futures.append(f)
        try:
            for f in self._as_completed(futures):
                yield tags[f.key], f.result()
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()

    def close(self) -> None:
        if self._own_client:
            self.client.close()
        if self._own_cluster is not None:
            self._own_cluster.close()


def make_executor(workers: int, dask=None):
    """The executor for ``workers`` and ``dask`` (as in :func:`.runner.run_suite`)."""
    if dask is not None and dask != "":
        return DaskExecutor(dask, workers)
    if workers <= 1:
        return SerialExecutor()
    return PoolExecutor(workers)
