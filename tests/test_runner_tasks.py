"""The runner's task plumbing: per-worker design kits, fit affinity, shared detector blobs."""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace

import pytest

from rotorfdi_bench.harness import tasks
from rotorfdi_bench.harness.executors import PoolExecutor, SharedBlob, _next_task

SUITE = SimpleNamespace(n_calibration_episodes=0, calibration_seed=0)


class _Kit:
    def __init__(self):
        self._memo = {}
        self.noise_std_m = 1e-7


class _Source:
    def __init__(self, key):
        self.kit_key = key
        self.built = 0

    def design_kit(self):
        self.built += 1
        return _Kit()


class _Other(_Source):  # another source class (same kit_key: another kit)
    pass


@pytest.fixture(autouse=True)
def _no_worker_kit():
    tasks._WORKER_KIT[0] = None
    yield
    tasks._WORKER_KIT[0] = None


def test_worker_kit_is_prepared_once_per_source_and_each_fit_gets_its_own_copy():
    src = _Source("a")
    k1 = tasks.worker_kit(src, SUITE)
    k1.noise_std_m = 0.0  # a detector that alters its kit ...
    k1._memo["x"] = 1
    k2 = tasks.worker_kit(src, SUITE)
    assert src.built == 1
    assert k2 is not k1 and k2.noise_std_m == 1e-7  # ... alters no other fit's kit
    assert k2._memo is k1._memo  # the recordings memo is shared (it hands out copies)
    other = _Source("b")
    tasks.worker_kit(other, SUITE)
    assert other.built == 1
    tasks.worker_kit(src, SUITE)  # one kit kept per process: "a" was dropped for "b"
    assert src.built == 2
    tasks.worker_kit(src, SimpleNamespace(n_calibration_episodes=5, calibration_seed=0))
    assert src.built == 3  # another calibration set: another kit


def test_scoring_releases_the_worker_kit():
    src = _Source("a")
    tasks.worker_kit(src, SUITE)
    assert tasks._WORKER_KIT[0] is not None
    assert tasks.score_task(src, {}, [], 0.0, frozenset()) == []
    assert tasks._WORKER_KIT[0] is None


def test_worker_kit_of_a_source_without_kit_key_is_never_memoised():
    src = _Source(None)
    tasks.worker_kit(src, SUITE)
    tasks.worker_kit(src, SUITE)
    assert src.built == 2


def test_a_worker_kit_is_reused_exactly_when_the_fit_cache_key_is_the_same():
    """One kit identity (identity.kit_identity) decides both: the worker's memoised kit
    and the kit part of the fit cache key (source class, kit_key, calibration set)."""
    from rotorfdi_bench.detectors.observer import ObserverDetector
    from rotorfdi_bench.harness.fit_cache import fit_cache_key

    class Local(_Source):  # a class defined here cannot be named again in a later process
        pass

    base = (_Source("a"), SUITE)
    cases = [((_Source("a"), SUITE), True), ((_Source("b"), SUITE), False),
             ((_Other("a"), SUITE), False),
             ((_Source("a"), SimpleNamespace(n_calibration_episodes=5, calibration_seed=0)),
              False)]
    for (src, suite), same in cases:
        tasks.worker_kit(*base)
        tasks.worker_kit(src, suite)
        assert (src.built == 0) == same
        keys = {fit_cache_key(ObserverDetector(), s, u) for s, u in (base, (src, suite))}
        assert None not in keys and (len(keys) == 1) == same
    assert fit_cache_key(ObserverDetector(), Local("a"), SUITE) is None  # never cached


def test_next_task_follows_the_affinity_of_the_worker_that_finished():
    todo = [((k, r), ()) for r in (0, 1, 2) for k in ("a", "b")]
    rig = lambda tag: tag[1]  # noqa: E731
    running = {object(): (("a", 0), (), 0.0, False)}
    assert _next_task(todo, running, [], None) == 0
    assert todo[_next_task(todo, running, [], rig)][0][1] == 1  # a rig nobody works on
    assert todo[_next_task(todo, running, [2], rig)][0][1] == 2  # the freed worker's rig
    freed = [5]  # a rig without tasks left: the first rig nobody works on
    assert todo[_next_task(todo, running, freed, rig)][0][1] == 1 and freed == []
    busy = {object(): (("a", r), (), 0.0, False) for r in (0, 1, 2)}
    assert _next_task(todo, busy, [], rig) == 0  # all rigs busy: the first task


def test_shared_blob_round_trip_tamper_check_and_cleanup(tmp_path):
    ex = PoolExecutor(1)
    try:
        blob = pickle.dumps({"threshold": 1.5})
        handle = ex.share({"det": blob})["det"]
        assert isinstance(handle, SharedBlob) and handle.read() == blob
        det = tasks._load_detector("det", handle, tasks._blob_digest(handle))
        assert det == {"threshold": 1.5}
        assert tasks._load_detector("det", handle) is det  # memoised by the digest
        Path(handle.path).write_bytes(pickle.dumps({"threshold": 0.0}))
        with pytest.raises(ValueError, match="does not hold the bytes"):
            handle.read()
        blob_dir = Path(handle.path).parent
    finally:
        ex.close()
    assert not blob_dir.exists()


def _started_at(_):
    import time

    return time.time()


def test_pool_submits_the_next_task_before_the_caller_handles_a_result():
    import time

    ex = PoolExecutor(1)
    try:
        handled = {}
        started = {}
        for tag, t_start in ex.map_unordered(_started_at, [(i, (i,)) for i in range(3)]):
            started[tag] = t_start
            time.sleep(0.5)  # the caller stores the result (fsync ...)
            handled[tag] = time.time()
    finally:
        ex.close()
    # task 1 ran while the caller was still handling task 0's result
    assert started[1] < handled[0] and started[2] < handled[1]


def test_unpickled_detectors_are_memoised_per_thread():
    """Threads of one process (dask with processes=False) never score with the same
    detector object: score() resets and advances the detector's own state and work
    memory. The clean-clone CI at ab0652c caught a shared one: the dask run of the
    thread-limit test had a false alarm that the serial and pool runs had not."""
    import threading

    blob = pickle.dumps({"state": 0})
    first = tasks._load_detector("k", blob)
    assert tasks._load_detector("k", blob) is first  # same thread: memoised
    other = []
    t = threading.Thread(target=lambda: other.append(tasks._load_detector("k", blob)))
    t.start()
    t.join()
    assert other[0] == first and other[0] is not first


def test_write_files_atomically_writes_every_file_and_leaves_nothing_on_failure(tmp_path):
    from rotorfdi_bench.harness.resultio import write_files_atomically

    files = [(tmp_path / "a" / f"{i:06d}.json", f"row {i}\n".encode() * (i + 1))
             for i in range(20)]
    files.append((tmp_path / "big.bin", bytes(range(256)) * 40000))  # several os.write calls
    write_files_atomically(files)
    for path, data in files:
        assert path.read_bytes() == data
    write_files_atomically([])
    (tmp_path / "a" / "000003.json").write_bytes(b"old")
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "x").mkdir()  # a directory where a file is to go: its rename fails
    with pytest.raises(OSError):
        write_files_atomically([(tmp_path / "a" / "000003.json", b"new"),
                                (blocked / "x", b"data"), (tmp_path / "a" / "z.json", b"z")])
    assert (tmp_path / "a" / "000003.json").read_bytes() == b"new"  # renamed before the failure
    assert not (tmp_path / "a" / "z.json").exists()
    assert not list(tmp_path.rglob("*.tmp"))  # the batch's temporary files are removed


def test_detectors_share_an_episodes_arrays_that_nobody_can_make_writeable():
    import numpy as np

    from rotorfdi_bench.episodes.recording import Recording
    from rotorfdi_bench.harness.isolation import detector_view, frozen_input

    n = 50
    y = np.asfortranarray(np.arange(2.0 * n).reshape(n, 2))
    y[3, 1] = np.nan
    rec = Recording(sample_rate_hz=100.0, y=y, speed_rad_s=np.ones(n), angle_rad=np.zeros(n),
                    u=np.zeros((n, 1)), sensor_names=("a", "b"), meta={"k": [1]})
    frozen, n_bad = frozen_input(rec)
    assert n_bad == 1 and frozen.y[3, 1] == frozen.y[2, 1] and np.isnan(y[3, 1])
    assert frozen.y.flags.f_contiguous  # the memory order of the episode's arrays is kept
    one, two = detector_view(frozen), detector_view(frozen)
    assert one.y is two.y  # shared, not copied per detector ...
    for arr in (one.y, one.speed_rad_s, one.angle_rad, one.u,
                one.meta["nonfinite_sample_mask"]):
        with pytest.raises(ValueError):
            arr.flags.writeable = True  # ... and immutable for good
        with pytest.raises(ValueError):
            arr[(0,) * arr.ndim] = 1.0
    base = one.y
    while getattr(base, "base", None) is not None and isinstance(base.base, np.ndarray):
        base = base.base
    with pytest.raises(ValueError):
        base.flags.writeable = True
    one.meta["k"].append(2)  # meta is each detector's own
    assert two.meta["k"] == [1] and rec.meta["k"] == [1]


def test_a_changed_design_file_gives_rows_that_are_not_stored(tmp_path):
    """A design file (a fit task wrote it in the run directory) whose bytes changed after
    its digest was taken: error rows with ``persist=False`` (the next run scores the
    pair again), never a stored error of the detector; the pool passes it on as it is."""
    import hashlib

    import numpy as np

    from rotorfdi_bench.episodes.recording import GroundTruth, Recording

    path = tmp_path / "det.pkl"
    blob = pickle.dumps({"threshold": 1.5})
    path.write_bytes(blob)
    handle = SharedBlob(str(path), hashlib.sha256(blob).hexdigest())
    ex = PoolExecutor(1)
    try:
        assert ex.share({"d": handle})["d"] is handle
    finally:
        ex.close()
    path.write_bytes(pickle.dumps({"threshold": 0.0}))

    class _Src:
        def episodes(self, seeds):
            n = 20
            truth = GroundTruth(fault_active=np.zeros(n, dtype=bool))
            return [Recording(sample_rate_hz=100.0, y=np.zeros((n, 2)), speed_rad_s=np.ones(n),
                              angle_rad=np.zeros(n), u=np.zeros((n, 1)),
                              sensor_names=("a", "b"), truth=truth) for _ in seeds]

    tasks._WORKER_DETECTORS.__dict__.clear()
    rows = tasks.score_task(_Src(), {"k": handle}, [(0, 7, ["k"])], 0.0, frozenset())
    assert len(rows) == 1 and rows[0]["status"] == "error" and rows[0]["persist"] is False
    assert "does not hold the bytes" in rows[0]["error"]


def _double(x):
    return 2 * x


class _Stages:
    """``more`` of map_unordered: task ``10 + i`` once result ``i`` has been handled."""

    def __init__(self, n):
        self.handled, self.given, self.n = [], set(), n

    @property
    def exhausted(self):
        return len(self.given) == self.n

    def __call__(self):
        new = [i for i in self.handled if i < self.n and i not in self.given]
        self.given.update(new)
        return [(10 + i, (10 + i,)) for i in new]


def test_serial_executor_takes_the_tasks_of_more_after_every_result_before():
    """In-process: the given tasks in order, then more()'s, asked for only once every
    earlier result was handled (so the run's fits all come before its scoring)."""
    from rotorfdi_bench.harness.executors import SerialExecutor, in_stages

    stages, order, asked = _Stages(3), [], []
    real_call = stages.__call__

    class Asking:  # records how many results were handled when more() is asked
        exhausted = property(lambda self: stages.exhausted)

        def __call__(self):
            asked.append(len(order))
            return real_call()

    for tag, res in SerialExecutor().map_unordered(_double, [(i, (i,)) for i in range(3)],
                                                   more=Asking()):
        order.append((tag, res))
        stages.handled.append(tag)
    assert order == [(0, 0), (1, 2), (2, 4), (10, 20), (11, 22), (12, 24)]
    assert asked == [3]
    assert [list(s) for s in in_stages([(1, ())], None)] == [[(1, ())]]

    class Done:  # exhausted by its last (empty) answer: no error
        exhausted = False

        def __call__(self):
            self.exhausted = True
            return []

    assert list(SerialExecutor().map_unordered(_double, [(0, (1,))], more=Done())) == [(0, 2)]

    class Stuck:  # never exhausted, never a task: a bug of the caller, not a hang
        exhausted = False

        def __call__(self):
            return []

    with pytest.raises(RuntimeError, match="more"):
        list(SerialExecutor().map_unordered(_double, [], more=Stuck()))


def test_pool_takes_further_tasks_from_more_as_results_are_handled():
    ex = PoolExecutor(2)
    try:
        stages = _Stages(3)
        got = {}
        for tag, res in ex.map_unordered(_double, [(i, (i,)) for i in range(3)], more=stages):
            got[tag] = res
            stages.handled.append(tag)
        assert got == {0: 0, 1: 2, 2: 4, 10: 20, 11: 22, 12: 24}

        class Stuck:  # never exhausted, never a task: a bug of the caller, not a hang
            exhausted = False

            def __call__(self):
                return []

        with pytest.raises(RuntimeError, match="more"):
            list(ex.map_unordered(_double, [], more=Stuck()))
    finally:
        ex.close()


def _sleep_s(seconds):
    import time

    time.sleep(seconds)
    return seconds


def test_abort_leaves_no_pool_manager_thread_to_race_with_the_interpreter_exit():
    # An aborted pool's manager thread closes its wake-up pipe while the interpreter's exit
    # hook may write to it (CPython gh-125451: an OSError traceback after "interrupted" in
    # the SIGTERM test of the clean-clone CI at 4b84d2d): close(abort=True) joins it.
    ex = PoolExecutor(2)
    ex.pool.submit(_sleep_s, 60)
    ex.pool.submit(_sleep_s, 60)
    manager = ex.pool._executor_manager_thread
    assert manager is not None and manager.is_alive()
    procs = list(ex.pool._processes.values())
    ex.close(abort=True)
    assert not manager.is_alive()
    assert all(not p.is_alive() for p in procs)


def test_seal_row_serialises_once_into_the_bytes_write_json_writes(tmp_path):
    """The result file of a sealed row is the text write_json writes of the row as it
    reads back (numpy scalars as numbers, NaN, nested dicts, keys on both sides of
    content_sha256); the row in memory is that row, and the reader accepts the file."""
    import json

    import numpy as np

    from rotorfdi_bench.harness.resultio import seal_row
    from rotorfdi_bench.harness.rundir import RunDir, result_content_hash, sealed_result
    from rotorfdi_bench.utils.jsonio import json_text

    rd = RunDir(tmp_path)
    rows = [
        {"episode": 1, "seed": np.int64(7), "detector_key": "det-1", "status": "ok",
         "error": "x\": \"y", "max_score_fault": np.float32(0.1), "onset_s": float("nan"),
         "detected": np.bool_(True), "fault_params": {"sensor": np.int64(3), "b": [1, 2],
                                                     "a": {"z": 1, "y": None}},
         "score_records": [(0.5, 1.0)], "_example": None, "persist": True},
        {"episode": 0, "seed": 3, "detector_key": "det-1", "status": "error",
         "error": "episode simulation failed", "persist": False},
    ]
    for row in rows:
        persist, files = seal_row(rd, row, [4, 5])
        assert persist == bool(files)
        back = json.loads(json.dumps(row))  # the row as a reader sees it
        assert row == back and row["result_version"] == 1
        assert list(row)[-2:] == ["result_version", "content_sha256"]
        assert row["content_sha256"] == result_content_hash(row)
        for path, data in files:
            assert data == (json_text(row) + "\n").encode()
            path.parent.mkdir(parents=True)
            path.write_bytes(data)
    assert rd.valid_results("det-1") == {1: json.loads(data)}
    # keys of several types in one dict (they cannot be sorted as they are)
    sealed, data = sealed_result({"episode": 0, "p": {1: "a", "b": 2}})
    assert sealed["p"] == {"1": "a", "b": 2} and data == (json_text(sealed) + "\n").encode()
    # only result_version after content_sha256; a stale version or hash is replaced
    sealed, data = sealed_result({"a": 1, "result_version": 0, "content_sha256": "old"})
    assert list(json.loads(data)) == ["a", "content_sha256", "result_version"]
    assert sealed["result_version"] == 1 and data == (json_text(sealed) + "\n").encode()
