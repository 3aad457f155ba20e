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

Each result depends only on its task's arguments, never on the executor.
"""

from __future__ import annotations

import multiprocessing as mp

__all__ = ["SerialExecutor", "PoolExecutor", "DaskExecutor", "make_executor"]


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


def _single_threaded_blas() -> None:
    """Pool worker start: one BLAS thread per process.

    The episodes are parallel already; a multi-threaded BLAS inside each of N workers
    oversubscribes the cores, and small-matrix kernels (16-32 states) then run many
    times slower than single-threaded.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it the workers keep the BLAS default
        return
    threadpool_limits(1)


class PoolExecutor:
    """A local process pool of ``workers`` processes (forked where the OS allows)."""

    def __init__(self, workers: int):
        from concurrent.futures import ProcessPoolExecutor

        # fork: workers inherit the imported package (fast start, no re-import per worker)
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                        initializer=_single_threaded_blas)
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
