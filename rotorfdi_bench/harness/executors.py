"""Executors of the runner's tasks: in-process, a local process pool, dask.distributed
(:class:`~.dask_executor.DaskExecutor`, in its own module).

All three have the same small interface:

``n_parallel``
    How many tasks run at once (used to size the tasks).
``share(blobs) -> dict``
    Handles of large inputs used by many tasks (the fitted detectors): identity
    in-process; on the pool a :class:`SharedBlob` each (the bytes written once to a
    private file, read by a worker only when it does not hold that detector yet: a
    fitted oracle pickles to 52 MB, which every scoring task sent through the pipe
    before); on dask scattered once to every worker.
``map_unordered(fn, [(tag, args), ...], timeout_s=None, affinity=None, more=None)``
    Yields ``(tag, fn(*args))`` as the tasks finish, in any order; a task that runs
    longer than ``timeout_s`` or whose worker process dies yields a
    :class:`TaskFailure` instead (the pool executor is rebuilt and goes on). On dask
    the limit is not enforced (the scheduler's own worker management applies).
    ``affinity(tag)`` (optional) names what a task would like to find in its worker
    (a rig: its design kit, its unpickled detectors); the pool executor gives a worker
    that finished a task the next one of the same affinity, a new affinity only when
    none is left. A hint for speed only: results never depend on where a task runs.
    ``more``: further tasks, see :func:`in_stages` (the pool asks for them as soon as every
    task given so far is submitted).
``close(abort=False)``
    Release the workers; ``abort=True`` stops them at once (interrupts).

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
import hashlib
import itertools
import multiprocessing as mp
import os
import shutil
import signal
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool

from ..utils.memory import retain_freed_memory
from .sharedblob import SharedBlob, SharedBlobMismatch  # noqa: F401 (re-exported)

__all__ = ["SerialExecutor", "PoolExecutor", "SharedBlob", "make_executor", "in_stages",
           "task_thread_limits", "TASK_THREADS", "TaskFailure", "TaskTimeout",
           "DEFAULT_TASK_TIMEOUT_S"]

#: BLAS / OpenMP threads of every fit and scoring task, in every executor.
TASK_THREADS = 1
#: Default time limit of one task (one fit, or the scoring of a few episodes), s.
DEFAULT_TASK_TIMEOUT_S = 1800.0

@contextlib.contextmanager
def task_thread_limits() -> Iterator[None]:
    """Run the body with :data:`TASK_THREADS` BLAS and OpenMP threads (threadpoolctl).

    In the main thread of a process (in-process runs, pool workers) the previous
    limits are restored on exit. A worker thread (dask) keeps the limit: OpenBLAS
    with pthreads has one thread pool per process, and restoring it while another
    worker thread of the process still runs a task would change the setting under that
    task; worker threads exist to run tasks anyway.

    Yields
    ------
    None
        Once, for the body of the ``with`` block.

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


class TaskTimeout(BaseException):
    """Raised inside an in-process task that exceeded its time limit.

    A ``BaseException``, so that a detector's ``except Exception`` cannot swallow it;
    the task functions turn it into an error row or a fit error.
    """


class TaskFailure:
    """Result of a task that did not return: it timed out or its worker process died.

    The runner turns it into fit errors or error rows of the task's episodes.
    """

    def __init__(self, message: str):
        self.message = message

    def __repr__(self) -> str:
        return f"TaskFailure({self.message!r})"


def in_stages(arg_list, more) -> Iterator[list]:
    """The tasks of ``map_unordered``: ``arg_list``, then what ``more`` gives.

    Parameters
    ----------
    arg_list : iterable of (tag, args)
        The first tasks.
    more : callable or None
        Returns further ``(tag, args)`` tasks (maybe none yet, e.g. until a rig's fits
        are done); its attribute ``exhausted`` is True once it will return no more.

    Yields
    ------
    list of (tag, args)
        ``arg_list``, then each list ``more()`` returns, asked for when the caller wants
        the next list (the in-process and dask executors: once every task before was
        handled), until ``more.exhausted``.
    """
    yield list(arg_list)
    while more is not None and not more.exhausted:
        tasks = more()
        if not tasks and not more.exhausted:  # nothing left to wait for: a caller's bug
            raise RuntimeError("map_unordered: more() gives no task, not exhausted")
        yield tasks


def _timeout_message(timeout_s: float) -> str:
    return (f"task exceeded the time limit of {timeout_s:g} s (--task-timeout); its "
            "worker was stopped")


class SerialExecutor:
    """Run every task in the calling process, one after the other (``workers=1``).

    The time limit uses ``SIGALRM`` (POSIX, main thread only): the task gets a
    :class:`TaskTimeout` raised at the next Python bytecode; code stuck inside one
    C call cannot be interrupted in-process (use ``workers >= 2`` for a hard limit).
    """

    n_parallel = 1

    def share(self, blobs: dict) -> dict:
        """Handles of large task inputs (identity here; scattered once on dask)."""
        return blobs

    def map_unordered(self, fn, arg_list, timeout_s: float | None = None, affinity=None,
                      more=None):
        use_alarm = (timeout_s is not None and hasattr(signal, "setitimer")
                     and threading.current_thread() is threading.main_thread())
        for tag, args in itertools.chain.from_iterable(in_stages(arg_list, more)):
            if not use_alarm:
                yield tag, fn(*args)
                continue

            def on_alarm(signum, frame):
                raise TaskTimeout(_timeout_message(timeout_s))

            previous = signal.signal(signal.SIGALRM, on_alarm)
            signal.setitimer(signal.ITIMER_REAL, timeout_s)
            try:
                result = fn(*args)
            except TaskTimeout as exc:  # raised outside the task's own handlers
                result = TaskFailure(str(exc))
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, previous)
            yield tag, result

    def close(self, abort: bool = False) -> None:
        pass


def _pool_worker_start() -> None:
    """Pool worker start: leave Ctrl-C to the main process, die with it (Linux).

    SIGTERM gets its default action again (a forked worker inherits the handler of the
    main process, which turns SIGTERM into KeyboardInterrupt): the pool is stopped with
    SIGTERM, and a worker then simply ends.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    retain_freed_memory()  # for spawned workers (forked ones inherit the main process's)
    try:  # PR_SET_PDEATHSIG: SIGTERM when the parent dies, even by kill -9
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


#: longest time (s) the main process waits for tasks before it looks for a signal again
SIGNAL_POLL_S = 0.5


def _next_task(todo, running: dict, freed: list, affinity) -> int:
    """Index in ``todo`` of the task to submit next (see ``affinity`` in the module
    docstring): the first one of the affinity of a worker that just finished a task (the
    next submission goes to that idle worker), else the first one whose affinity no
    running task has, else the first one."""
    if affinity is None:
        return 0
    busy = {affinity(tag) for tag, _, _, _ in running.values()}
    if freed:
        want = freed.pop(0)
        for i, (tag, _) in enumerate(todo):
            if affinity(tag) == want:
                return i
    for i, (tag, _) in enumerate(todo):
        if affinity(tag) not in busy:
            return i
    return 0


class PoolExecutor:
    """A local process pool of ``workers`` processes (forked where the OS allows).

    Supervised: at most ``workers`` tasks are in flight, so each task's time limit
    counts from its start. A task over its limit gets a :class:`TaskFailure`; the pool
    is then stopped (its workers killed) and rebuilt, and the other tasks that were
    running are submitted again. When a worker dies (a crash, ``os._exit``, the OOM
    killer) every running task fails with ``BrokenProcessPool``; the pool is rebuilt
    and those tasks run again one at a time, so the one that kills its worker again is
    identified and gets a :class:`TaskFailure`; the others complete.
    """

    #: workers on this machine (its files, its machine key): fit tasks write design files
    local_files = True

    def __init__(self, workers: int):
        self.n_parallel = workers
        self.pool = self._new_pool()
        self._blob_dir: str | None = None
        self._n_blobs = 0

    def _new_pool(self):
        from concurrent.futures import ProcessPoolExecutor

        # fork: workers inherit the imported package (fast start, no re-import per worker)
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        return ProcessPoolExecutor(max_workers=self.n_parallel, mp_context=ctx,
                                   initializer=_pool_worker_start)

    def _kill_pool(self) -> None:
        """Stop every worker process now (running tasks are lost) and drop the pool."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        manager = getattr(self.pool, "_executor_manager_thread", None)
        self.pool.shutdown(wait=False, cancel_futures=True)
        # The pool's manager thread notices the dead workers, fails their futures and
        # closes its wake-up pipe. Left running, it races with the interpreter's exit
        # hook, which writes to that pipe (CPython 3.11 and others without the fix of
        # gh-125451: an "OSError" traceback after the run's "interrupted"); joined, it is
        # done first.
        if manager is not None and manager is not threading.current_thread():
            manager.join(timeout=5)

    def _restart(self) -> None:
        self._kill_pool()
        self.pool = self._new_pool()

    def _fill(self, fn, todo, suspects, running: dict, freed: list, affinity, more=None
              ) -> None:
        """Submit tasks up to ``n_parallel`` running (raises BrokenProcessPool); a worker
        death's suspects run alone, one at a time; ``more``: see :meth:`map_unordered`."""
        if more is not None and not todo and not more.exhausted:
            todo.extend(more())
        if suspects:
            if not running:
                tag, args = suspects[0]
                running[self.pool.submit(fn, *args)] = (tag, args, time.monotonic(), True)
                suspects.popleft()
            return
        while todo and len(running) < self.n_parallel:
            i = _next_task(todo, running, freed, affinity)
            tag, args = todo[i]
            running[self.pool.submit(fn, *args)] = (
                tag, args, time.monotonic(), self.n_parallel == 1)
            del todo[i]

    def share(self, blobs: dict) -> dict:
        """A :class:`SharedBlob` per value, written once to this executor's private
        directory (``mkdtemp``: readable by this user only; removed by :meth:`close`);
        a :class:`SharedBlob` value (a design file a worker wrote) is passed on."""
        if self._blob_dir is None:
            self._blob_dir = tempfile.mkdtemp(prefix="rotorfdi-bench-blobs-")
        out = {}
        for k, data in blobs.items():
            if isinstance(data, SharedBlob):
                out[k] = data
                continue
            self._n_blobs += 1
            path = os.path.join(self._blob_dir, f"{self._n_blobs}.bin")
            with open(path, "wb") as f:
                f.write(data)
            out[k] = SharedBlob(path, hashlib.sha256(data).hexdigest())
        return out

    def map_unordered(self, fn, arg_list, timeout_s: float | None = None, affinity=None,
                      more=None):
        """As the module docstring says; ``more()`` (:func:`in_stages`) is asked whenever
        every task given so far is submitted.

        Yields
        ------
        tuple
            ``(tag, result)`` per task as the tasks finish, in any order; ``result`` is
            a :class:`TaskFailure` where the task raised, ran past ``timeout_s`` or lost
            its worker.
        """
        todo = deque(arg_list)
        freed: list = []  # affinities of the tasks that finished since the last submission
        suspects: deque = deque()  # tasks that were running when a worker died
        running: dict = {}  # future -> (tag, args, start time, alone)

        def fill() -> None:
            self._fill(fn, todo, suspects, running, freed, affinity, more)

        try:
            while todo or suspects or running or not getattr(more, "exhausted", True):
                try:
                    fill()
                except BrokenProcessPool:  # broke since the last wait: its futures tell
                    if not running:
                        self._restart()
                        continue
                if not running:  # every result was handled: more() had the last word
                    if getattr(more, "exhausted", True):
                        continue
                    raise RuntimeError("map_unordered: more() gives no task, not exhausted")
                wait_s = None if timeout_s is None else max(0.0, min(
                    t0 for _, _, t0, _ in running.values()) + timeout_s - time.monotonic())
                # wake up at least every SIGNAL_POLL_S: a Ctrl-C or SIGTERM delivered to one
                # of the pool's threads only sets Python's flag; the main thread, blocked in
                # a lock, would run the handler when a task ends (a run did not stop in 30 s)
                poll_s = SIGNAL_POLL_S if wait_s is None else min(wait_s, SIGNAL_POLL_S)
                done, _ = wait(list(running), timeout=poll_s, return_when=FIRST_COMPLETED)
                if not done and (wait_s is None or poll_s < wait_s):
                    continue
                broken, ready = [], []
                for f in done:
                    tag, args, _, alone = running.pop(f)
                    if affinity is not None:
                        freed.append(affinity(tag))
                    try:
                        result = f.result()
                    except BrokenProcessPool:
                        broken.append((tag, args, alone))
                        continue
                    except BaseException as exc:  # e.g. SystemExit out of a task
                        result = TaskFailure(f"task raised {type(exc).__name__}: {exc}")
                    ready.append((tag, result))
                if not broken:
                    # the next tasks first: workers would wait while the caller stores
                    # these results (files of 96 rows a scoring task)
                    try:
                        fill()
                    except BrokenProcessPool:  # the next round's fill handles it
                        pass
                yield from ready
                if broken:
                    broken += [(tag, args, alone) for tag, args, _, alone in running.values()]
                    running.clear()
                    self._restart()
                    if len(broken) == 1 and broken[0][2]:
                        yield broken[0][0], TaskFailure(
                            "the worker process running this task died (crash, os._exit "
                            "or killed); the pool was rebuilt")
                    else:
                        suspects.extend((tag, args) for tag, args, _ in broken)
                    continue
                if timeout_s is None:
                    continue
                now = time.monotonic()
                overdue = [f for f, (_, _, t0, _) in running.items() if now - t0 >= timeout_s]
                if overdue:
                    for f in overdue:
                        yield running.pop(f)[0], TaskFailure(_timeout_message(timeout_s))
                    for tag, args, _, _ in running.values():  # innocent: run them again
                        todo.appendleft((tag, args))
                    running.clear()
                    self._restart()
        finally:
            for f in running:
                f.cancel()

    def close(self, abort: bool = False) -> None:
        """Release the workers; ``abort``: kill them now (interrupt, SIGTERM, error)."""
        if abort:
            self._kill_pool()
        else:
            self.pool.shutdown(wait=True, cancel_futures=True)
        if self._blob_dir is not None:
            shutil.rmtree(self._blob_dir, ignore_errors=True)
            self._blob_dir = None


def make_executor(workers: int, dask=None):
    """The executor for ``workers`` and ``dask`` (as in :func:`.runner.run_suite`)."""
    if dask is not None and dask != "":
        from .dask_executor import DaskExecutor

        return DaskExecutor(dask, workers)
    if workers <= 1:
        return SerialExecutor()
    return PoolExecutor(workers)
