"""Benchmark runner: fit each detector once per suite, score the test episodes in parallel.

Work flow of :func:`run_suite`:

1. Every detector is built from its :class:`DetectorSpec` and fitted **once** on the
   suite's design kit ``DesignKit(scenario)``; detectors with the parameters
   ``n_calibration`` / ``calibration_seed`` get the suite's calibration count and seed.
   Thresholds therefore come from fault-free calibration episodes only; the
   runner never shows a detector a test label (it scores ``recording.without_truth()``).
   The calibration episodes are simulated once and shared by all fits (the kit
   memoises them); fits run in parallel on the executor; a fitted detector is pickled to
   ``OUT/designs/<key>.pkl`` (with ``<key>.json``), so a resumed run reuses the very
   same design.
2. The test episodes ``make_episode(scenario, test_start + k)`` are split into tasks of
   a few episodes; a task simulates its episodes (batched) and scores them with every
   detector still missing a result. A detector that raises on an episode gives an
   error row (``status = "error"`` and the message) and the run goes on.
3. The main process writes one small JSON file per (detector, episode),
   ``OUT/results/<key>/<episode>.json``, atomically as results arrive. After a crash
   or ``kill -9`` a re-run with the same arguments finds them and computes only the
   rest. Finally ``episodes.csv``, ``leaderboard.csv`` and the breakdown tables are
   (re)built from these files (:mod:`rotorfdi_bench.harness.leaderboard`).

Executors: in-process (``workers=1``), a local process pool (``workers=N``, the
default) or dask.distributed (``dask="local"`` for a LocalCluster of ``workers``
processes, an address ``"tcp://host:8786"``, or a ``distributed.Client``). Each result
depends only on (fitted detector, episode seed), never on the task split or the
executor, so every executor gives identical results except the timing columns
(:data:`rotorfdi_bench.harness.leaderboard.TIMING_COLUMNS`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import multiprocessing as mp
import os
import pickle
import re
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..episodes.recording import atomic_write_bytes
from .scoring import score_episode
from .suites import Suite, canonical_json

__all__ = [
    "DetectorSpec",
    "ScenarioSource",
    "RunResult",
    "run_suite",
    "parse_detector_list",
    "default_detector_factory",
    "RESULT_VERSION",
    "EXAMPLE_POINTS",
]

#: Format version of the per-episode result files (bump on incompatible change).
RESULT_VERSION = 1
#: Maximum number of points of a stored example trace.
EXAMPLE_POINTS = 2000


# ----------------------------------------------------------------------------------------
# detectors and episodes
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DetectorSpec:
    """What to build: ``get_detector(name, **params)``, shown as ``label``."""

    label: str
    name: str
    params: dict = field(default_factory=dict)

    def __hash__(self) -> int:  # params is a dict
        return hash((self.label, self.name, canonical_json(self.params)))


def default_detector_factory(spec: DetectorSpec):
    """Build a detector with :func:`rotorfdi_bench.detectors.get_detector`."""
    try:
        from ..detectors import get_detector
    except ImportError:  # package namespace not populated: the registry module itself
        from ..detectors.registry import get_detector

    return get_detector(spec.name, **spec.params)


def parse_detector_list(names: str | Iterable[str] | None, extra: Iterable[str] = (),
                        suite: Suite | None = None) -> list[DetectorSpec]:
    """Specs from ``"uio,mmp"`` plus ``module:Class`` strings, with the suite's parameters.

    Without ``names`` the suite's default list is used, unless ``extra`` detectors are
    given (then only those). Duplicates are dropped (first occurrence kept); an empty
    list is an error.
    """
    extra = list(extra)
    if names is None:
        items: list[str] = list(suite.detectors) if suite is not None and not extra else []
    elif isinstance(names, str):
        items = [n.strip() for n in names.split(",")]
    else:
        items = [str(n).strip() for n in names]
    items += [str(e).strip() for e in extra]
    seen, specs = set(), []
    for item in items:
        if not item or item in seen:
            continue
        seen.add(item)
        params = suite.params_for(item) if suite is not None else {}
        specs.append(DetectorSpec(label=item, name=item, params=params))
    if not specs:
        raise ValueError("detectors: give at least one detector (e.g. --detectors uio,mmp)")
    return specs


class ScenarioSource:
    """Episodes and design kit of a suite scenario (picklable; built lazily in workers).

    Parameters
    ----------
    scenario : dict
        The suite's ``[scenario]`` table.
    calibration_seed, n_calibration_episodes : int
        Handed to the design kit (see :meth:`design_kit`).
    cache_dir : path, optional
        If given, simulated episodes are cached as ``cache_dir/<cache_key>/<seed>.npz``
        and reused. :attr:`cache_key` hashes the resolved scenario (defaults included)
        and the package sources, so a changed scenario or simulator never reads stale
        episodes.
    """

    def __init__(self, scenario: dict, calibration_seed: int = 0,
                 n_calibration_episodes: int = 0, cache_dir: str | os.PathLike | None = None):
        self.scenario_dict = dict(scenario)
        self.calibration_seed = int(calibration_seed)
        self.n_calibration_episodes = int(n_calibration_episodes)
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        self.scenario_hash = hashlib.sha256(
            canonical_json(self.scenario_dict).encode()).hexdigest()[:16]
        self._scenario = None

    @classmethod
    def from_suite(cls, suite: Suite, cache_dir=None) -> "ScenarioSource":
        return cls(suite.scenario, suite.calibration_seed, suite.n_calibration_episodes,
                   cache_dir)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_scenario"] = None
        return state

    @property
    def scenario(self):
        if self._scenario is None:
            from ..episodes.scenario import Scenario

            self._scenario = Scenario.from_dict(dict(self.scenario_dict))
        return self._scenario

    def validate(self) -> None:
        """Build the scenario now so that a bad table fails before any work."""
        _ = self.scenario

    @property
    def cache_key(self) -> str:
        """Hash of the resolved scenario and of the package sources (episode cache key)."""
        if getattr(self, "_cache_key", None) is None:
            text = canonical_json({"scenario": self.scenario.to_dict(), "code": source_hash()})
            self._cache_key = hashlib.sha256(text.encode()).hexdigest()[:16]
        return self._cache_key

    def _cache_path(self, seed: int) -> Path | None:
        if self.cache_dir is None:
            return None
        return Path(self.cache_dir) / self.cache_key / f"{int(seed)}.npz"

    def episodes(self, seeds: Sequence[int]):
        """Recordings (with truth) of ``seeds``, batched; cached ones are loaded."""
        from ..episodes.recording import Recording
        from ..episodes.scenario import make_episodes

        out: dict[int, object] = {}
        missing = []
        for s in seeds:
            p = self._cache_path(s)
            if p is not None and p.is_file():
                try:
                    out[s] = Recording.load_npz(p)
                    continue
                except Exception:  # corrupt cache entry: simulate again
                    pass
            missing.append(int(s))
        if missing:
            for s, rec in zip(missing, make_episodes(self.scenario, missing), strict=False):
                out[s] = rec
                p = self._cache_path(s)
                if p is not None:
                    rec.save_npz(p)
        return [out[int(s)] for s in seeds]

    def design_kit(self):
        """``DesignKit(scenario)`` configured with the suite's calibration seed and count."""
        from ..episodes.designkit import DesignKit

        return _make_kit(DesignKit, self.scenario, self.calibration_seed,
                         self.n_calibration_episodes)


def _make_kit(kit_cls, scenario, calibration_seed: int, n_calibration: int):
    import inspect

    try:
        sig = inspect.signature(kit_cls)
        names = set(sig.parameters)
    except (TypeError, ValueError):
        names = set()
    kwargs = {}
    for key in ("calibration_seed",):
        if key in names:
            kwargs[key] = calibration_seed
    for key in ("n_calibration_episodes", "n_calibration"):
        if key in names and n_calibration > 0:
            kwargs[key] = n_calibration
    return kit_cls(scenario, **kwargs)


# ----------------------------------------------------------------------------------------
# worker side
# ----------------------------------------------------------------------------------------
def _json_safe(obj, depth: int = 0):
    """Best-effort conversion of design info to JSON-compatible data."""
    if depth > 6:
        return repr(obj)
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else repr(v)
    if isinstance(obj, (complex, np.complexfloating)):
        return [float(np.real(obj)), float(np.imag(obj))]
    if isinstance(obj, np.ndarray):
        if obj.size > 4096:
            return f"<array shape {obj.shape}>"
        return _json_safe(obj.tolist(), depth + 1)
    if isinstance(obj, dict):
        return {str(k): _json_safe(v, depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set)):
        return [_json_safe(v, depth + 1) for v in obj]
    return repr(obj)


def _params_hash(det, spec: DetectorSpec) -> tuple[str, str]:
    cls = type(det)
    qual = f"{cls.__module__}.{cls.__qualname__}"
    try:
        params = det.get_params()
    except Exception:  # a detector without get_params: its spec params identify it
        params = spec.params
    text = canonical_json({"class": qual, "params": _json_safe(params)})
    return hashlib.sha256(text.encode()).hexdigest()[:12], qual


def _with_suite_calibration(spec: DetectorSpec, det, suite: Suite, factory):
    """Give the suite's calibration count and seed to detectors that take them.

    A detector whose ``get_params()`` has ``n_calibration`` / ``calibration_seed``
    (every built-in) gets ``suite.n_calibration_episodes`` / ``suite.calibration_seed``
    unless the suite's ``[detectors.<name>]`` table or the caller set them.
    """
    try:
        params = det.get_params()
    except Exception:
        return spec, det
    inject = {}
    if ("n_calibration" in params and "n_calibration" not in spec.params
            and suite.n_calibration_episodes > 0):
        inject["n_calibration"] = suite.n_calibration_episodes
    if "calibration_seed" in params and "calibration_seed" not in spec.params:
        inject["calibration_seed"] = suite.calibration_seed
    if not inject:
        return spec, det
    spec = DetectorSpec(spec.label, spec.name, {**spec.params, **inject})
    return spec, factory(spec)


def _error_text(exc: BaseException) -> str:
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


def _prepared_kit(source, suite: Suite):
    """The design kit with the suite's calibration episodes already simulated.

    The kit memoises its episodes, so the detectors fitted from (a pickled copy of)
    this kit share one simulation of the calibration set instead of one each.
    """
    kit = source.design_kit()
    if suite.n_calibration_episodes > 0 and hasattr(kit, "calibration_episodes"):
        kit.calibration_episodes(suite.n_calibration_episodes, seed=suite.calibration_seed)
    return kit


def _fit_task(factory: Callable, spec: DetectorSpec, kit_or_source) -> dict:
    t0 = time.perf_counter()
    try:
        det = factory(spec)
        kit = (kit_or_source.design_kit() if hasattr(kit_or_source, "design_kit")
               else kit_or_source)
        fitted = det.fit(kit)
        if fitted is not None:
            det = fitted
        wall = time.perf_counter() - t0
        info = getattr(det, "design_info_", None) or {}
        info = dict(info) if isinstance(info, dict) else {"info": repr(info)}
        thr = getattr(det, "threshold_", None)
        return {
            "ok": True,
            "blob": _dumps(det),
            "design_time_s": wall,
            "design_info_time_s": float(info["design_time_s"])
            if isinstance(info.get("design_time_s"), (int, float)) else None,
            "threshold": _json_safe(thr),
            "design_info": _json_safe(info),
        }
    except Exception as exc:
        return {"ok": False, "error": _error_text(exc),
                "traceback": traceback.format_exc(limit=8),
                "design_time_s": time.perf_counter() - t0}


_WORKER_DETECTORS: dict[str, object] = {}


def _load_detector(key: str, blob: bytes):
    digest = key + ":" + hashlib.sha1(blob).hexdigest()
    det = _WORKER_DETECTORS.get(digest)
    if det is None:
        det = pickle.loads(blob)
        if len(_WORKER_DETECTORS) > 64:
            _WORKER_DETECTORS.clear()
        _WORKER_DETECTORS[digest] = det
    return det


def _truth_fields(rec) -> dict:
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
        "fault_params": _json_safe(truth.params),
        "speed_hz": speed_ref,
        "speed_mean_hz": float(np.mean(speed_hz)) if n else math.nan,
        "speed_min_hz": float(np.min(speed_hz)) if n else math.nan,
        "speed_max_hz": float(np.max(speed_hz)) if n else math.nan,
        "n_samples": int(n),
        "sample_rate_hz": fs,
        "duration_s": n / fs,
    }


def _decimate(x: np.ndarray, step: int) -> np.ndarray:
    return np.asarray(x)[::step]


def _score_one(det, rec, rec_in, base: dict, warmup_s: float, keep_example: bool) -> dict:
    t0 = time.perf_counter()
    res = det.score(rec_in)
    dt = time.perf_counter() - t0
    n = rec.n_samples
    alarms = np.asarray(res.alarms)
    scores = np.asarray(res.scores, dtype=float)
    if alarms.shape != (n,) or scores.shape != (n,):
        raise ValueError(f"DetectionResult alarms/scores must have shape ({n},), got "
                         f"{alarms.shape} / {scores.shape}")
    ep = score_episode(alarms.astype(bool), rec.sample_rate_hz, onset_s=base["onset_s"],
                       fault_type=base["fault_type"], scores=scores, warmup_s=warmup_s)
    row = dict(base)
    row.update(ep.to_dict())
    row["score_time_s"] = dt
    row["status"] = "ok"
    row["error"] = ""
    row["reported_first_alarm_s"] = _json_safe(getattr(res, "first_alarm_s", None))
    if keep_example:
        step = max(1, int(math.ceil(n / EXAMPLE_POINTS)))
        ex = {"t_s": _decimate(rec.t_s, step), "scores": _decimate(scores, step),
              "alarms": _decimate(alarms.astype(bool), step),
              "speed_hz": _decimate(rec.speed_rad_s / (2 * math.pi), step)}
        resid = getattr(res, "residuals", None)
        if resid is not None:
            r = np.asarray(resid, dtype=float)
            if r.ndim == 1:
                r = r[:, None]
            if r.shape[0] == n:
                ex["residuals"] = _decimate(r[:, :8], step)
        row["_example"] = ex
    return row


def _score_task(source, detectors: dict, items: list, warmup_s: float,
                example_episodes: frozenset) -> list[dict]:
    """Simulate the episodes of ``items`` and score them; never raises for a detector.

    ``items`` is a list of ``(episode_index, seed, [detector keys])``.
    """
    seeds = [int(s) for _, s, _ in items]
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
                sim_errors[s] = "episode simulation failed: " + _error_text(exc)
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
        except Exception as exc:
            for key in keys:
                rows.append({**base_err, "detector_key": key, "status": "error",
                             "error": _error_text(exc), "persist": False})
            continue
        rec_in = rec.without_truth()
        for key in keys:
            try:
                det = _load_detector(key, detectors[key])
                row = _score_one(det, rec, rec_in, base, warmup_s, index in example_episodes)
            except Exception as exc:
                row = {**base, "status": "error", "error": _error_text(exc),
                       "traceback": traceback.format_exc(limit=6)}
            row["detector_key"] = key
            row["persist"] = True
            rows.append(row)
    return rows


# ----------------------------------------------------------------------------------------
# executors
# ----------------------------------------------------------------------------------------
class _SerialExecutor:
    n_parallel = 1

    def share(self, blobs: dict) -> dict:
        """Handles of large task inputs (identity here; scattered once on dask)."""
        return blobs

    def map_unordered(self, fn, arg_list):
        for tag, args in arg_list:
            yield tag, fn(*args)

    def close(self):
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


class _PoolExecutor:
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

    def close(self):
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


class _DaskExecutor:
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

    def close(self):
        if self._own_client:
            self.client.close()
        if self._own_cluster is not None:
            self._own_cluster.close()


def _make_executor(workers: int, dask):
    if dask is not None and dask != "":
        return _DaskExecutor(dask, workers)
    if workers <= 1:
        return _SerialExecutor()
    return _PoolExecutor(workers)


# ----------------------------------------------------------------------------------------
# main process
# ----------------------------------------------------------------------------------------
@dataclass
class RunResult:
    """What :func:`run_suite` did and produced."""

    out_dir: Path
    leaderboard: object  # pandas.DataFrame
    episodes: object  # pandas.DataFrame
    n_computed: int
    n_reused: int
    n_fits: int
    wall_time_s: float


def _safe_label(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_.") or "detector"


def _write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=True, default=_json_safe)
                              + "\n").encode())


def _code_hash(cls) -> str:
    """Hash of the code a detector class runs: the package sources, plus the file
    defining the class when it lives outside the package (a user's plugin), so an
    edited plugin is never scored with results of its previous version."""
    import inspect

    h = hashlib.sha256(source_hash().encode())
    if not cls.__module__.startswith("rotorfdi_bench"):
        try:
            h.update(Path(inspect.getsourcefile(cls)).read_bytes())
        except (TypeError, OSError):  # built in C, or no file: the class name must do
            h.update(f"{cls.__module__}.{cls.__qualname__}".encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """Hash of the package's Python sources (detects code changes between resumed runs).

    Computed once per process: the imported code cannot change while it runs.
    """
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        try:
            h.update(p.read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:16]


def _update_manifest(out: Path, suite: Suite, det_entries: list[dict], log=None) -> dict:
    from .. import __version__

    path = out / "run.json"
    code = source_hash()
    if path.is_file():
        old = json.loads(path.read_text())
        if old.get("source_hash") not in (None, code) and log is not None:
            log(f"warning: the rotorfdi_bench sources changed since {out} was started "
                f"(source hash {old.get('source_hash')} -> {code}); stored designs and "
                "results are kept, delete the directory for a clean run")
        if old.get("suite_hash") != suite.suite_hash:
            raise ValueError(
                f"--out {out} holds a run of suite {old.get('suite')!r} version "
                f"{old.get('suite_version')!r} (hash {old.get('suite_hash')}), not of "
                f"{suite.name!r} {suite.version!r} (hash {suite.suite_hash}); use another --out")
        detectors = list(old.get("detectors", []))
    else:
        old = {}
        detectors = []
    # one entry per label: a label run again with other parameters or other code
    # supersedes its earlier entry (whose files stay on disk but leave the tables)
    new_labels = {d["label"] for d in det_entries}
    new_keys = {d["key"] for d in det_entries}
    detectors = [d for d in detectors if d["label"] not in new_labels or d["key"] in new_keys]
    known = {d["key"] for d in detectors}
    for d in det_entries:
        if d["key"] not in known:
            detectors.append(d)
            known.add(d["key"])
    manifest = {
        "format": RESULT_VERSION,
        "suite": suite.name,
        "suite_version": suite.version,
        "suite_hash": suite.suite_hash,
        "suite_path": suite.path,
        "suite_data": suite.to_dict(),
        "detectors": detectors,
        "package_version": old.get("package_version", __version__),
        "source_hash": old.get("source_hash", code),
        "created_utc": old.get("created_utc",
                               time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())),
    }
    if manifest != old:
        _write_json(path, manifest)
    return manifest


def _load_stored_design(pkl: Path, meta: Path) -> bytes | None:
    """Bytes of a persisted fitted detector, or None if it no longer unpickles (refit)."""
    blob = pkl.read_bytes()
    try:
        pickle.loads(blob)
    except Exception:  # e.g. the detector class changed since the design was stored
        return None
    return blob


def _result_path(out: Path, key: str, index: int) -> Path:
    return out / "results" / key / f"{index:06d}.json"


def _remove_stale_tmp(out: Path) -> None:
    """Delete temporary files of atomic writes interrupted by a crash (never read)."""
    for sub in ("results", "designs", "examples"):
        d = out / sub
        if d.is_dir():
            for p in d.rglob(".*.tmp"):
                try:
                    p.unlink()
                except OSError:
                    pass
    for p in out.glob(".*.tmp"):
        try:
            p.unlink()
        except OSError:
            pass


def _chunks(seq: list, size: int) -> list[list]:
    return [seq[i:i + size] for i in range(0, len(seq), size)]


def run_suite(suite: Suite, detectors: Sequence[DetectorSpec], out_dir: str | os.PathLike, *,
              workers: int | None = None, dask=None, progress: bool = True,
              detector_factory: Callable = default_detector_factory, source=None,
              episode_cache: str | os.PathLike | None = None,
              episodes_per_task: int | None = None, log=None) -> RunResult:
    """Run (or resume) ``detectors`` on ``suite``, writing everything under ``out_dir``.

    Parameters
    ----------
    suite : Suite
    detectors : list of DetectorSpec
    out_dir : path
        Run directory; an existing one of the same suite is resumed.
    workers : int, optional
        Process-pool size (default ``os.cpu_count()``); 1 runs in-process. With
        ``dask="local"`` the number of LocalCluster worker processes.
    dask : str or distributed.Client, optional
        ``"local"``, a scheduler address, or a client: run on dask.distributed.
    progress : bool
        Show a tqdm progress bar (stderr).
    detector_factory : callable(DetectorSpec) -> detector
        Default :func:`default_detector_factory`; must be picklable.
    source : object, optional
        Episode source with ``episodes(seeds)`` and ``design_kit()`` (default
        :class:`ScenarioSource` of the suite); must be picklable.
    episode_cache : path, optional
        Cache directory for simulated episodes (see :class:`ScenarioSource`).
    episodes_per_task : int, optional
        Episodes per worker task (default: the suite's, else automatic).
    log : callable(str), optional
        Receives one-line status messages (default: print to stderr when ``progress``).

    Returns
    -------
    RunResult
    """
    from tqdm.auto import tqdm

    from . import leaderboard as lb

    t_start = time.perf_counter()
    if log is None:
        def log(msg):
            if progress:
                print(msg, file=sys.stderr, flush=True)
    if workers is None:
        workers = os.cpu_count() or 1
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    workers = int(workers)
    specs = list(detectors)
    if not specs:
        raise ValueError("detectors: give at least one detector")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"detectors: duplicate labels in {labels}")
    if source is None:
        source = ScenarioSource.from_suite(suite, cache_dir=episode_cache)
        source.validate()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale_tmp(out)

    # detector identities (built unfitted in the main process: __init__ only stores)
    entries, build_errors = [], {}
    for i, spec in enumerate(specs):
        try:
            det = detector_factory(spec)
            spec, det = _with_suite_calibration(spec, det, suite, detector_factory)
            specs[i] = spec
            phash, qual = _params_hash(det, spec)
        except Exception as exc:
            phash = hashlib.sha256(canonical_json(
                {"name": spec.name, "params": _json_safe(spec.params)}).encode()).hexdigest()[:12]
            qual = ""
            build_errors[spec.label] = "detector construction failed: " + _error_text(exc)
            log(f"  {spec.label}: {build_errors[spec.label]}")
        chash = _code_hash(type(det)) if spec.label not in build_errors else "none"
        # results are reused on resume only for the same class, parameters *and* code
        key = f"{_safe_label(spec.label)}-{phash}-{chash[:8]}"
        entries.append({"label": spec.label, "name": spec.name,
                        "params": _json_safe(spec.params), "params_hash": phash,
                        "code_hash": chash, "class": qual, "key": key})
    manifest = _update_manifest(out, suite, entries, log)
    spec_by_key = {e["key"]: s for e, s in zip(entries, specs, strict=False)}

    executor = _make_executor(workers, dask)
    n_fits = n_computed = 0
    try:
        # 1. designs: reuse persisted ones, fit the others in parallel
        blobs: dict[str, bytes] = {}
        to_fit = []
        for e in entries:
            key = e["key"]
            if e["label"] in build_errors:
                continue
            pkl, meta = out / "designs" / f"{key}.pkl", out / "designs" / f"{key}.json"
            stored = _load_stored_design(pkl, meta) if pkl.is_file() and meta.is_file() else None
            if stored is not None:
                blobs[key] = stored
            else:
                to_fit.append(key)
        if to_fit:
            log(f"fitting {len(to_fit)} detector(s) on the {suite.name} design kit ...")
            try:
                kit_arg = _prepared_kit(source, suite)
            except Exception as exc:  # each fit then fails with its own error row
                log(f"  design kit: {_error_text(exc)}")
                kit_arg = source
            to_fit = [(key, (detector_factory, spec_by_key[key], kit_arg)) for key in to_fit]
        for key, res in executor.map_unordered(_fit_task, to_fit):
            n_fits += 1
            err_path = out / "designs" / f"{key}.fit_error.json"
            if res["ok"]:
                atomic_write_bytes(out / "designs" / f"{key}.pkl", res["blob"])
                meta = {k: v for k, v in res.items() if k not in ("blob", "ok")}
                _write_json(out / "designs" / f"{key}.json", meta)
                if err_path.exists():
                    err_path.unlink()
                blobs[key] = res["blob"]
                log(f"  {spec_by_key[key].label}: designed in {res['design_time_s']:.2f} s")
            else:
                _write_json(err_path, res)
                log(f"  {spec_by_key[key].label}: fit FAILED: {res['error']}")

        # 2. pending (detector, episode) pairs
        seeds = suite.test_seeds()
        pending: dict[int, list[str]] = {}
        n_reused = 0
        for key in blobs:
            rdir = out / "results" / key
            have = {p.name for p in rdir.glob("*.json")} if rdir.is_dir() else set()
            for k in range(len(seeds)):
                if f"{k:06d}.json" in have:
                    n_reused += 1
                else:
                    pending.setdefault(k, []).append(key)
        items = [(k, seeds[k], sorted(pending[k])) for k in sorted(pending)]
        n_pairs = sum(len(i[2]) for i in items)
        if n_reused:
            log(f"resuming: {n_reused} result(s) already in {out}, {n_pairs} to compute")
        per_task = episodes_per_task or suite.episodes_per_task
        if not per_task:
            per_task = int(min(16, max(1, math.ceil(len(items) / (4 * executor.n_parallel)))))
        examples = frozenset(range(suite.n_examples))
        shared = executor.share({k: blobs[k] for k in sorted({k for _, _, ks in items
                                                              for k in ks})})
        tasks = []
        for chunk in _chunks(items, per_task):
            task_blobs = {k: shared[k] for _, _, keys in chunk for k in keys}
            tasks.append((chunk[0][0], (source, task_blobs, chunk, suite.warmup_s, examples)))
        bar = tqdm(total=n_pairs, desc=f"{suite.name}", unit="ep",
                   disable=not progress or n_pairs == 0,
                   file=sys.stderr, dynamic_ncols=True)
        n_err = 0
        transient_rows = []
        try:
            for _, rows in executor.map_unordered(_score_task, tasks):
                for row in rows:
                    key = row.pop("detector_key")
                    persist = row.pop("persist", True)
                    example = row.pop("_example", None)
                    row["detector_key"] = key
                    row["result_version"] = RESULT_VERSION
                    if row.get("status") != "ok":
                        n_err += 1
                    if example is not None:
                        buf = _npz_bytes(example)
                        atomic_write_bytes(out / "examples" / key / f"{row['episode']:06d}.npz",
                                           buf)
                    if persist:
                        _write_json(_result_path(out, key, row["episode"]), row)
                    else:  # simulation failure: reported, retried on the next run
                        transient_rows.append(row)
                    n_computed += 1
                    bar.update(1)
                bar.set_postfix(errors=n_err)
        finally:
            bar.close()
    finally:
        executor.close()

    fit_errors = {}
    for e in entries:
        if e["label"] in build_errors:
            fit_errors[e["key"]] = build_errors[e["label"]]
        elif e["key"] not in blobs:
            p = out / "designs" / f"{e['key']}.fit_error.json"
            fit_errors[e["key"]] = (json.loads(p.read_text()).get("error", "fit failed")
                                    if p.is_file() else "fit failed")
    board, episodes = lb.write_outputs(out, manifest=manifest, suite=suite,
                                       fit_errors=fit_errors, extra_rows=transient_rows)
    return RunResult(out, board, episodes, n_computed, n_reused, n_fits,
                     time.perf_counter() - t_start)


def _npz_bytes(arrays: dict) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()
