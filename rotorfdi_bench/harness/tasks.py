"""Worker side of the runner: the fit task and the scoring task.

Both are plain module-level functions of picklable arguments, so that every executor
(:mod:`rotorfdi_bench.harness.executors`) can run them; both return plain data (never
raise for a detector's failure), and their result depends only on their arguments.
Both run their whole body - and :func:`prepared_kit` its simulation of the calibration
episodes - under :func:`~rotorfdi_bench.harness.executors.task_thread_limits` (one
BLAS / OpenMP thread), whichever executor calls them.

A fit task gets its rig's episode *source*, not a kit: it prepares the design kit in
the worker (:func:`worker_kit`) and keeps the last one per worker process, so the
following fits of the same rig in that process reuse its recordings. A prepared kit of
the paper's 8-sensor rig holds 460 recordings (about 272 MB); sending it pickled to
each of the 30 fits of ``paper-8sensor`` cost more CPU than most fits (measured: 0.45 s
to pickle, 0.2 s to unpickle, per fit, besides the pipe). The pool executor sends a
rig's fits to the worker that last fitted on that rig (``affinity``,
:mod:`.executors`); whichever process runs a fit, it sees the same kit: a kit's
recordings depend only on (source, seeds), a memoised kit hands out copies like a new
one, and each fit gets its own shallow copy of the kit object.
"""

from __future__ import annotations

import copy
import hashlib
import io
import math
import pickle
import threading
import time
import traceback
from collections.abc import Callable

import numpy as np

from ..detectors.evaluation import ResidualEvaluator
from ..sim.faults import isolation_class
from ..utils.integrity import sign
from ..utils.jsonio import atomic_write_bytes, json_safe
from .executors import TaskTimeout, task_thread_limits
from .fit_cache import fit_cache_key, load_fit, store_fit
from .identity import kit_identity
from .isolation import checked_output, detector_view, frozen_input
from .scoring import score_episode
from .scoring.isolation import score_isolation
from .sharedblob import SharedBlob, SharedBlobMismatch
from .specs import DetectorSpec
from .suites import Suite

__all__ = ["run_task", "fit_task", "score_task", "prepared_kit", "worker_kit", "release_worker_kit",
           "error_text", "npz_bytes", "EXAMPLE_POINTS"]

#: What a detector may raise and get an error row for (not KeyboardInterrupt: the user).
DETECTOR_FAILURES = (Exception, SystemExit, TaskTimeout)
#: Maximum number of points of a stored example trace.
EXAMPLE_POINTS = 2000


def error_text(exc: BaseException) -> str:
    """``"Type: message"`` of an exception, cut to 500 characters."""
    msg = f"{type(exc).__name__}: {exc}"
    return msg if len(msg) <= 500 else msg[:497] + "..."


def _dumps(det) -> bytes:
    """Pickle a fitted detector; cloudpickle (installed with dask) for lambdas and closures."""
    try:
        return pickle.dumps(det, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        try:
            import cloudpickle
        except ImportError:
            raise ValueError(
                f"fitted detector {type(det).__name__} cannot be pickled ({exc}); the runner "
                "sends fitted detectors to worker processes and stores them for resuming: "
                "make it picklable, or install cloudpickle") from exc
        return cloudpickle.dumps(det, protocol=pickle.HIGHEST_PROTOCOL)


def prepared_kit(source, suite: Suite):
    """The design kit with the suite's calibration episodes already simulated.

    The kit memoises its episodes, so the detectors fitted from (a pickled copy of)
    this kit share one simulation of the calibration set instead of one each; likewise
    the fault-free recordings of the default evaluator's speed table (suites whose speed
    varies, :meth:`ResidualEvaluator.speed_recordings`).
    """
    with task_thread_limits():
        kit = source.design_kit()
        if suite.n_calibration_episodes > 0 and hasattr(kit, "calibration_episodes"):
            kit.calibration_episodes(suite.n_calibration_episodes, seed=suite.calibration_seed)
        if hasattr(kit, "fault_free_recording") and hasattr(kit, "speed_range_rad_s"):
            ResidualEvaluator().speed_recordings(kit)
    return kit


#: the prepared kit of this worker process: ``(memo key, kit)`` or None
_WORKER_KIT: list = [None]


def release_worker_kit() -> None:
    """Drop this process's memoised design kit (:func:`worker_kit`)."""
    _WORKER_KIT[0] = None


def worker_kit(source, suite: Suite):
    """:func:`prepared_kit` of ``(source, suite)``, memoised per process (the last one).

    Returns a shallow copy of the memoised kit: a detector that sets an attribute of its
    kit changes no other fit's kit; the recordings memo is shared (the kit hands out
    new recordings over read-only arrays, so no fit can alter another's data).
    """
    key = kit_identity(source, suite)  # None: never memoised
    held = _WORKER_KIT[0]
    if key is not None and held is not None and held[0] == key:
        kit = held[1]
    else:
        _WORKER_KIT[0] = None  # free the previous kit before building the next one
        kit = prepared_kit(source, suite)
        if key is not None:
            _WORKER_KIT[0] = (key, kit)
    return copy.copy(kit)


def run_task(kind: str, *args):
    """:func:`fit_task` (``kind="fit"``) or :func:`score_task` (``"score"``) of ``args``:
    one task function for a stream of both (:mod:`.pipeline`)."""
    if kind == "fit":
        return fit_task(*args)
    if kind == "score":
        return score_task(*args)
    raise ValueError(f"task kind must be 'fit' or 'score', got {kind!r}")


def fit_task(factory: Callable, spec: DetectorSpec, kit_or_source, suite: Suite | None = None,
             fit_cache: str | None = None, design_file: tuple[str, str] | None = None
             ) -> dict:
    """Build ``factory(spec)`` and fit it on the kit (or on ``source.design_kit()``).

    With ``suite`` (the rig's one-rig suite) ``kit_or_source`` is a source and the fit
    uses :func:`worker_kit` of it; a failure to prepare the kit is a fit error.
    With ``suite`` and ``fit_cache`` (a directory, :mod:`.fit_cache`) a fitted detector
    cached there under the fit's key is loaded instead (and the kit not prepared);
    otherwise the fitted detector is stored there when it has a plain-data form.
    With ``design_file = (path, purpose)`` the task writes the pickled detector to
    ``path`` itself (atomically) and returns, instead of the bytes, ``blob_file`` (the
    path), ``blob_sha256`` and ``pickle_hmac`` (its tag for ``purpose`` under the
    machine key, :func:`~rotorfdi_bench.utils.integrity.sign`): only for workers on the
    machine of the run directory (:attr:`~.executors.PoolExecutor.local_files`); a
    52 MB design then never goes through the pipe, nor is it written twice.

    Returns
    -------
    dict
        ``ok=True`` with the pickled detector ``blob``, ``design_time_s`` (wall time of
        the fit, s, without ``kit_time_s``: the wall time of preparing the kit when this
        task had to, else about 0), ``design_info_time_s``, ``threshold`` and
        ``design_info`` (JSON-safe), ``fit_cache`` (``"hit"``: loaded from the cache,
        ``design_time_s`` then that of the fit that stored it and ``load_time_s`` the
        load's; ``"stored"``, ``"not cached"``, or ``"off"``); or ``ok=False`` with
        ``error`` and ``traceback``.
    """
    with task_thread_limits():
        res = _fit(factory, spec, kit_or_source, suite, fit_cache)
        if design_file is not None and res["ok"]:
            res = _write_design(res, *design_file)
        return res


def _write_design(res: dict, path: str, purpose: str) -> dict:
    """``res`` with its ``blob`` written to ``path`` (see :func:`fit_task`)."""
    blob = res.pop("blob")
    try:
        atomic_write_bytes(path, blob)
    except OSError as exc:
        return {"ok": False, "error": "writing the design file failed: " + error_text(exc),
                "design_time_s": res.get("design_time_s")}
    return {**res, "blob_file": path, "blob_sha256": hashlib.sha256(blob).hexdigest(),
            "pickle_hmac": sign(blob, purpose)}


def _fit_result(det, wall: float, kit_time: float, **extra) -> dict:
    info = getattr(det, "design_info_", None) or {}
    info = dict(info) if isinstance(info, dict) else {"info": repr(info)}
    thr = getattr(det, "threshold_", None)
    return {
        "ok": True,
        "blob": _dumps(det),
        "design_time_s": wall,
        "kit_time_s": kit_time,
        "design_info_time_s": float(info["design_time_s"])
        if isinstance(info.get("design_time_s"), (int, float)) else None,
        "threshold": json_safe(thr),
        "design_info": json_safe(info),
        **extra,
    }


def _cached_fit(det, source, suite: Suite, fit_cache: str) -> tuple[str | None, dict | None]:
    """The fit's cache key (None: not cacheable) and, on a hit, the fit task's result."""
    t0 = time.perf_counter()
    try:
        key = fit_cache_key(det, source, suite)
        hit = None if key is None else load_fit(fit_cache, key, type(det))
    except Exception:  # a cache that cannot be read is a miss, never a fit error
        return None, None
    if hit is None:
        return key, None
    fitted, meta = hit
    wall = meta.get("design_time_s")
    wall = float(wall) if isinstance(wall, (int, float)) else math.nan
    return key, _fit_result(fitted, wall, 0.0, fit_cache="hit",
                            load_time_s=time.perf_counter() - t0)


def _fit(factory: Callable, spec: DetectorSpec, kit_or_source, suite: Suite | None,
         fit_cache: str | None = None) -> dict:
    t0 = time.perf_counter()
    kit_time = 0.0
    try:
        det = factory(spec)
        cache_key = None
        if suite is not None and fit_cache is not None:
            cache_key, hit = _cached_fit(det, kit_or_source, suite, fit_cache)
            if hit is not None:
                return hit
            t0 = time.perf_counter()  # the lookup is not part of the design time
        if suite is not None:
            try:
                kit = worker_kit(kit_or_source, suite)
            except Exception as exc:
                raise RuntimeError("design kit preparation failed: " + error_text(exc)
                                   ) from exc
        elif hasattr(kit_or_source, "design_kit"):
            kit = kit_or_source.design_kit()
        else:
            kit = kit_or_source
        kit_time = time.perf_counter() - t0  # a kit prepared here (0 when memoised)
        t0 += kit_time
        fitted = det.fit(kit)
        if fitted is not None:
            det = fitted
        wall = time.perf_counter() - t0
        if fit_cache is None or suite is None:
            cached = "off"
        elif cache_key is not None and store_fit(fit_cache, cache_key, det,
                                                 {"design_time_s": wall}):
            cached = "stored"
        else:
            cached = "not cached"
        return _fit_result(det, wall, kit_time, fit_cache=cached)
    except DETECTOR_FAILURES as exc:  # SystemExit in a fit, the time limit: fit errors
        return {"ok": False, "error": error_text(exc),
                "traceback": traceback.format_exc(limit=8),
                "design_time_s": time.perf_counter() - t0}


#: Unpickled detectors of this thread (a detector is not thread-safe: ``score`` resets
#: and advances its own state and work memory, so the tasks of a threaded executor,
#: e.g. dask with ``processes=False``, must not share one object).
_WORKER_DETECTORS = threading.local()


def _blob_digest(blob) -> str:
    """Digest of a pickled detector: a :class:`SharedBlob`'s own, else SHA-1 of the bytes."""
    if isinstance(blob, SharedBlob):
        return blob.digest
    return hashlib.sha1(blob).hexdigest()


def _load_detector(key: str, blob, digest: str | None = None):
    """The unpickled detector of ``blob`` (bytes or a :class:`SharedBlob`, whose file is
    read only when this process does not hold it yet), memoised per worker
    process and thread.
    ``digest``: :func:`_blob_digest` of ``blob`` if known (hashing a 52 MB blob costs
    about 50 ms). Memoised per thread, so threads of one process never score with the
    same detector object at once."""
    digest = key + ":" + (digest or _blob_digest(blob))
    memo = _WORKER_DETECTORS.__dict__.setdefault("memo", {})
    det = memo.get(digest)
    if det is None:
        det = pickle.loads(blob.read() if isinstance(blob, SharedBlob) else blob)
        if len(memo) > 64:
            memo.clear()
        memo[digest] = det
    return det


def _truth_fields(rec) -> dict:
    """Label and speed columns of an episode row from its ground truth (Hz, s)."""
    truth = rec.truth
    speed_hz = np.asarray(rec.speed_rad_s, dtype=float) / (2 * math.pi)
    n = rec.n_samples
    fs = float(rec.sample_rate_hz)
    if truth is None:
        raise ValueError("episode has no ground truth (truth is None)")
    faulty = truth.fault_type != "none"
    onset = float(truth.onset_s) if faulty else math.nan
    if faulty and math.isnan(onset):
        raise ValueError(f"faulty episode ({truth.fault_type}) without onset_s")
    if faulty:
        i = min(max(int(math.ceil(onset * fs - 1e-9)), 0), n - 1)
        speed_ref = float(speed_hz[i])
    else:
        speed_ref = float(np.mean(speed_hz)) if n else math.nan
    return {
        "fault_type": str(truth.fault_type),
        "onset_s": onset,
        "magnitude": float(truth.magnitude) if truth.magnitude is not None else math.nan,
        "fault_params": json_safe(truth.params),
        "speed_hz": speed_ref,
        "speed_mean_hz": float(np.mean(speed_hz)) if n else math.nan,
        "speed_min_hz": float(np.min(speed_hz)) if n else math.nan,
        "speed_max_hz": float(np.max(speed_hz)) if n else math.nan,
        "n_samples": int(n),
        "sample_rate_hz": fs,
        "duration_s": n / fs,
    }


def _example_trace(rec, res, scores: np.ndarray, alarms: np.ndarray) -> dict:
    """At most :data:`EXAMPLE_POINTS` points of time, score, alarms, speed and residuals."""
    n = rec.n_samples
    step = max(1, int(math.ceil(n / EXAMPLE_POINTS)))
    ex = {"t_s": np.asarray(rec.t_s)[::step], "scores": scores[::step],
          "alarms": alarms.astype(bool)[::step],
          "speed_hz": np.asarray(rec.speed_rad_s / (2 * math.pi))[::step]}
    resid = getattr(res, "residuals", None)
    if resid is not None:
        r = np.asarray(resid, dtype=float)
        if r.ndim == 1:
            r = r[:, None]
        if r.shape[0] == n:
            ex["residuals"] = r[:, :8][::step]
    return ex


def _score_one(det, rec, frozen, n_nonfinite: int, base: dict, warmup_s: float,
               keep_example: bool) -> dict:
    """Score one episode with one detector: the episode row (and its example trace).

    The detector gets its own recording over the episode's read-only, finite arrays
    ``frozen`` (:func:`~.isolation.frozen_input`, :func:`~.isolation.detector_view`);
    its output is checked (:func:`~.isolation.checked_output`).
    """
    det_in = detector_view(frozen)
    t0 = time.perf_counter()
    res = det.score(det_in)
    dt = time.perf_counter() - t0
    alarms, scores = checked_output(res, rec.n_samples)
    ep = score_episode(alarms, rec.sample_rate_hz, onset_s=base["onset_s"],
                       fault_type=base["fault_type"], scores=scores, warmup_s=warmup_s)
    row = dict(base)
    row.update(ep.to_dict())
    row["score_time_s"] = dt
    row["status"] = "ok"
    row["error"] = ""
    row["n_nonfinite_samples"] = n_nonfinite
    row["reported_first_alarm_s"] = json_safe(getattr(res, "first_alarm_s", None))
    classes = getattr(res, "classes", None)
    if classes is not None:  # an isolating detector (detection-only rows stay without)
        row.update(_isolation_fields(classes, alarms, rec, base, warmup_s))
    if keep_example:
        # compressed here, in parallel, not in the main process that writes it
        row["_example"] = npz_bytes(_example_trace(rec, res, scores, alarms))
    return row


def _isolation_fields(classes, alarms: np.ndarray, rec, base: dict, warmup_s: float) -> dict:
    """Isolation columns of an episode row (:func:`~.scoring.isolation.score_isolation`)."""
    classes = np.asarray(classes, dtype=object)
    if classes.shape != alarms.shape:
        raise ValueError(f"IsolationResult classes must have shape {alarms.shape}, got "
                         f"{classes.shape}")
    true = isolation_class(base["fault_type"], base.get("fault_params") or {})
    return score_isolation(alarms, classes, rec.sample_rate_hz, base["onset_s"], true,
                           warmup_s)


def _simulate(source, seeds: list[int]) -> tuple[dict, dict]:
    """Recordings of ``seeds`` (batched) and, per failed seed, the simulation error."""
    recs: dict[int, object] = {}
    sim_errors: dict[int, str] = {}
    try:
        for s, r in zip(seeds, source.episodes(seeds), strict=False):
            recs[s] = r
    except Exception:  # isolate the failing episode(s)
        for s in seeds:
            try:
                recs[s] = source.episodes([s])[0]
            except Exception as exc:
                sim_errors[s] = "episode simulation failed: " + error_text(exc)
    return recs, sim_errors


def score_task(source, detectors: dict, items: list, warmup_s: float,
               example_episodes: frozenset) -> list[dict]:
    """Simulate the episodes of ``items`` and score them; never raises for a detector.

    ``items`` is a list of ``(episode_index, seed, [detector keys])``; ``detectors``
    maps a key to its pickled fitted detector. Rows of episodes that could not be
    simulated (or have no usable truth) have ``persist=False``: they are reported but
    computed again by the next run.
    """
    release_worker_kit()  # scoring never needs the design kit (272 MB for paper-8sensor)
    with task_thread_limits():
        return _score_items(source, detectors, items, warmup_s, example_episodes)


def _score_items(source, detectors: dict, items: list, warmup_s: float,
                 example_episodes: frozenset) -> list[dict]:
    seeds = [int(s) for _, s, _ in items]
    recs, sim_errors = _simulate(source, seeds)
    digests: dict[str, str] = {}
    rows = []
    for index, seed, keys in items:
        rec = recs.get(int(seed))
        base_err = {"episode": int(index), "seed": int(seed)}
        if rec is None:
            for key in keys:
                rows.append({**base_err, "detector_key": key, "status": "error",
                             "error": sim_errors.get(int(seed), "episode missing"),
                             "persist": False})
            continue
        try:
            base = {"episode": int(index), "seed": int(seed), **_truth_fields(rec)}
            # the detectors' input, once for all of them (each gets its own view)
            frozen, n_nonfinite = frozen_input(rec.without_truth())
        except Exception as exc:
            for key in keys:
                rows.append({**base_err, "detector_key": key, "status": "error",
                             "error": error_text(exc), "persist": False})
            continue
        for key in keys:
            try:
                digest = digests.get(key)
                if digest is None:  # once per task, not per episode
                    digest = digests[key] = _blob_digest(detectors[key])
                det = _load_detector(key, detectors[key], digest)
                row = _score_one(det, rec, frozen, n_nonfinite, base, warmup_s,
                                 index in example_episodes)
            except SharedBlobMismatch as exc:  # the design file changed: not the detector's
                row = {**base, "status": "error", "error": error_text(exc), "persist": False}
            except DETECTOR_FAILURES as exc:  # SystemExit too: never a silent end of the run
                row = {**base, "status": "error", "error": error_text(exc),
                       "traceback": traceback.format_exc(limit=6)}
            row["detector_key"] = key
            row.setdefault("persist", True)
            rows.append(row)
    return rows


def npz_bytes(arrays: dict) -> bytes:
    """Compressed ``.npz`` bytes of ``arrays``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()
