"""The dask.distributed executor of the runner's tasks (the interface of
:mod:`.executors`; optional extra ``dask``)."""

from __future__ import annotations

from .executors import in_stages

__all__ = ["DaskExecutor"]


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

    def map_unordered(self, fn, arg_list, timeout_s: float | None = None, affinity=None,
                      more=None):
        for tasks in in_stages(arg_list, more):
            tags, futures = {}, []
            for tag, args in tasks:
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

    def close(self, abort: bool = False) -> None:
        if self._own_client:
            self.client.close()
        if self._own_cluster is not None:
            self._own_cluster.close()
