"""Benchmark runner: fit each detector once per suite, score the test episodes in parallel.

Work flow of :func:`run_suite`:

1. Every detector is built from its :class:`DetectorSpec` and fitted **once** on the
   suite's design kit ``DesignKit(scenario)``; detectors with the parameters
   ``n_calibration`` / ``calibration_seed`` (built-ins: ``evaluator__n_calibration`` /
   ``evaluator__calibration_seed``) get the suite's calibration count and seed.
   Thresholds therefore come from fault-free calibration episodes only; the
   runner never shows a detector a test label (it scores ``recording.without_truth()``).
   The calibration episodes are simulated once and shared by all fits (the kit
   memoises them); fits run in parallel on the executor; a fitted detector is pickled to
   ``OUT/designs/<key>.pkl`` (with ``<key>.json`` holding the pickle's HMAC tag under
   this machine's key), so a resumed run reuses the very same design; a pickle without
   this machine's tag (a received run directory) is never unpickled but refitted.
2. The test episodes ``make_episode(scenario, test_start + k)`` are split into tasks of
   a few episodes; a task simulates its episodes (batched) and scores them with every
   detector still missing a result. A detector that raises on an episode gives an
   error row (``status = "error"`` and the message) and the run goes on.
3. The main process writes one small JSON file per (detector, episode),
   ``OUT/results/<key>/<episode>.json``, atomically as results arrive. After a crash
   or ``kill -9`` a re-run with the same arguments finds them and computes only the
   rest. Finally ``episodes.csv``, ``leaderboard.csv`` and the breakdown tables are
   (re)built from these files (:mod:`rotorfdi_bench.harness.leaderboard`).

Executors (:mod:`rotorfdi_bench.harness.executors`): in-process (``workers=1``), a
local process pool (``workers=N``, the default) or dask.distributed (``dask="local"``
for a LocalCluster of ``workers`` processes, an address ``"tcp://host:8786"``, or a
``distributed.Client``). Each result depends only on (fitted detector, episode seed),
never on the task split or the executor, so every executor gives identical results
except the timing columns (:data:`rotorfdi_bench.harness.leaderboard.TIMING_COLUMNS`).

The pieces live in their own modules: specs (:mod:`.specs`), the episode source
(:mod:`.episode_cache`), hashes (:mod:`.identity`), the run directory (:mod:`.rundir`),
the worker tasks (:mod:`.tasks`) and the executors (:mod:`.executors`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..utils.jsonio import atomic_write_bytes, json_safe, write_json
from .episode_cache import ScenarioSource
from .executors import DEFAULT_TASK_TIMEOUT_S, TaskFailure, make_executor
from .identity import code_hash, detector_key, params_hash, spec_params_hash
from .rundir import RESULT_VERSION, RunDir, seal_result
from .specs import (
    DetectorSpec,
    default_detector_factory,
    parse_detector_list,
    with_suite_calibration,
)
from .suites import Suite
from .tasks import EXAMPLE_POINTS, error_text, fit_task, npz_bytes, prepared_kit, score_task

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


def _check_run_args(workers: int | None, detectors: Sequence[DetectorSpec]
                    ) -> tuple[int, list[DetectorSpec]]:
    """Validated worker count (default ``os.cpu_count()``) and spec list."""
    if workers is None:
        workers = os.cpu_count() or 1
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    specs = list(detectors)
    if not specs:
        raise ValueError("detectors: give at least one detector")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"detectors: duplicate labels in {labels}")
    return int(workers), specs


def _detector_entries(specs: list[DetectorSpec], suite: Suite, factory: Callable, log
                      ) -> tuple[list[dict], list[DetectorSpec], dict[str, str]]:
    """Manifest entries (label, key, hashes, ...) of ``specs``.

    Detectors are built unfitted in the main process (``__init__`` only stores), with
    the suite's calibration parameters filled in. Returns the entries, the final specs
    and ``{label: message}`` of detectors whose construction failed.
    """
    entries, final_specs, build_errors = [], [], {}
    for spec in specs:
        try:
            det = factory(spec)
            spec, det = with_suite_calibration(spec, det, suite, factory)
            phash, qual = params_hash(det, spec)
            chash = code_hash(type(det))
        except Exception as exc:
            phash, qual, chash = spec_params_hash(spec), "", "none"
            build_errors[spec.label] = "detector construction failed: " + error_text(exc)
            log(f"  {spec.label}: {build_errors[spec.label]}")
        final_specs.append(spec)
        # results are reused on resume only for the same class, parameters *and* code
        entries.append({"label": spec.label, "name": spec.name,
                        "params": json_safe(spec.params), "params_hash": phash,
                        "code_hash": chash, "class": qual,
                        "key": detector_key(spec.label, phash, chash)})
    return entries, final_specs, build_errors


def _fit_designs(rd: RunDir, executor, to_fit: list[str], spec_by_key: dict, factory: Callable,
                 source, suite: Suite, log, timeout_s: float | None = None
                 ) -> tuple[dict[str, bytes], int]:
    """Fit the detectors ``to_fit`` on the executor; store designs or fit errors.

    Returns the pickled designs by key and the number of fits run.
    """
    blobs: dict[str, bytes] = {}
    if not to_fit:
        return blobs, 0
    log(f"fitting {len(to_fit)} detector(s) on the {suite.name} design kit ...")
    try:
        kit_arg = prepared_kit(source, suite)
    except Exception as exc:  # each fit then fails with its own error row
        log(f"  design kit: {error_text(exc)}")
        kit_arg = source
    tasks = [(key, (factory, spec_by_key[key], kit_arg)) for key in to_fit]
    n_fits = 0
    for key, res in executor.map_unordered(fit_task, tasks, timeout_s):
        n_fits += 1
        if isinstance(res, TaskFailure):
            res = {"ok": False, "error": res.message, "design_time_s": timeout_s}
        err_path = rd.fit_error_path(key)
        if res["ok"]:
            rd.store_design(key, res["blob"],
                            {k: v for k, v in res.items() if k not in ("blob", "ok")})
            if err_path.exists():
                err_path.unlink()
            blobs[key] = res["blob"]
            log(f"  {spec_by_key[key].label}: designed in {res['design_time_s']:.2f} s")
        else:
            write_json(err_path, res)
            log(f"  {spec_by_key[key].label}: fit FAILED: {res['error']}")
    return blobs, n_fits


def _pending_items(rd: RunDir, keys, n_episodes: int, seeds: list[int]
                   ) -> tuple[list[tuple[int, int, list[str]]], int]:
    """``(episode index, seed, [keys without a result])`` per episode, and the reused count."""
    pending: dict[int, list[str]] = {}
    n_reused = 0
    for key in keys:
        have = rd.stored_result_indices(key)
        for k in range(n_episodes):
            if k in have:
                n_reused += 1
            else:
                pending.setdefault(k, []).append(key)
    return [(k, seeds[k], sorted(pending[k])) for k in sorted(pending)], n_reused


def _score_tasks(executor, items: list, blobs: dict, source, suite: Suite,
                 episodes_per_task: int | None) -> list:
    """Tasks of a few episodes each (default size: about 4 tasks per parallel worker)."""
    per_task = episodes_per_task or suite.episodes_per_task
    if not per_task:
        per_task = int(min(16, max(1, math.ceil(len(items) / (4 * executor.n_parallel)))))
    examples = frozenset(range(suite.n_examples))
    shared = executor.share({k: blobs[k] for k in sorted({k for _, _, ks in items for k in ks})})
    tasks = []
    for i in range(0, len(items), per_task):
        chunk = items[i:i + per_task]
        task_blobs = {k: shared[k] for _, _, keys in chunk for k in keys}
        tasks.append((chunk[0][0], (source, task_blobs, chunk, suite.warmup_s, examples)))
    return tasks


def _store_row(rd: RunDir, row: dict) -> bool:
    """Write one result row (and its example trace); False if it is not to be persisted."""
    key = row.pop("detector_key")
    persist = row.pop("persist", True)
    example = row.pop("_example", None)
    row["detector_key"] = key
    row.update(seal_result(row))  # result_version and content_sha256, checked on reading
    if example is not None:
        atomic_write_bytes(rd.example_path(key, row["episode"]), npz_bytes(example))
    if persist:
        write_json(rd.result_path(key, row["episode"]), row)
    return persist


def _failure_rows(chunk: list, message: str) -> list[dict]:
    """Error rows of every (episode, detector) of a task that did not return (retried)."""
    return [{"episode": int(index), "seed": int(seed), "detector_key": key,
             "status": "error", "error": message, "persist": False}
            for index, seed, keys in chunk for key in keys]


def _run_scoring(rd: RunDir, executor, tasks: list, n_pairs: int, name: str,
                 progress: bool, timeout_s: float | None = None) -> tuple[int, list[dict]]:
    """Run the scoring tasks, store rows as they arrive; returns (count, transient rows).

    A task that times out or whose worker dies gives error rows for its episodes; they
    are not stored (the next run computes them again).
    """
    from tqdm.auto import tqdm

    bar = tqdm(total=n_pairs, desc=f"{name}", unit="ep", disable=not progress or n_pairs == 0,
               file=sys.stderr, dynamic_ncols=True)
    chunk_by_tag = {tag: args[2] for tag, args in tasks}
    n_computed = n_err = 0
    transient_rows = []
    try:
        for tag, rows in executor.map_unordered(score_task, tasks, timeout_s):
            if isinstance(rows, TaskFailure):
                rows = _failure_rows(chunk_by_tag[tag], rows.message)
            for row in rows:
                if row.get("status") != "ok":
                    n_err += 1
                if not _store_row(rd, row):  # simulation failure: reported, retried next run
                    transient_rows.append(row)
                n_computed += 1
                bar.update(1)
            bar.set_postfix(errors=n_err)
    finally:
        bar.close()
    return n_computed, transient_rows


def _fit_errors(rd: RunDir, entries: list[dict], blobs: dict,
                build_errors: dict[str, str]) -> dict[str, str]:
    """``{key: message}`` of detectors without a design (construction or fit failure)."""
    out = {}
    for e in entries:
        if e["label"] in build_errors:
            out[e["key"]] = build_errors[e["label"]]
        elif e["key"] not in blobs:
            out[e["key"]] = rd.fit_error(e["key"]) or "fit failed"
    return out


def _stderr_log(progress: bool) -> Callable[[str], None]:
    def log(msg: str) -> None:
        if progress:
            print(msg, file=sys.stderr, flush=True)
    return log


def run_suite(suite: Suite, detectors: Sequence[DetectorSpec], out_dir: str | os.PathLike, *,
              workers: int | None = None, dask=None, progress: bool = True,
              detector_factory: Callable = default_detector_factory, source=None,
              episode_cache: str | os.PathLike | None = None,
              episodes_per_task: int | None = None, log=None,
              task_timeout_s: float | None = DEFAULT_TASK_TIMEOUT_S) -> RunResult:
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
    task_timeout_s : float or None
        Time limit of one task in s (a fit, or the scoring of one task's episodes;
        default :data:`~.executors.DEFAULT_TASK_TIMEOUT_S`, None: no limit). A task over
        it gives fit errors or error rows (not stored: retried by the next run); its
        worker is stopped and the pool rebuilt.

    Returns
    -------
    RunResult
    """
    from . import leaderboard as lb

    t_start = time.perf_counter()
    log = log or _stderr_log(progress)
    workers, specs = _check_run_args(workers, detectors)
    if task_timeout_s is not None and not (isinstance(task_timeout_s, (int, float))
                                           and 0 < task_timeout_s < math.inf):
        raise ValueError(f"task_timeout_s (--task-timeout) must be a finite number > 0 s "
                         f"or None, got {task_timeout_s!r}")
    if source is None:
        source = ScenarioSource.from_suite(suite, cache_dir=episode_cache)
        source.validate()
    rd = RunDir(out_dir, log=log)
    rd.root.mkdir(parents=True, exist_ok=True)
    rd.remove_stale_tmp()
    entries, specs, build_errors = _detector_entries(specs, suite, detector_factory, log)
    manifest = rd.update_manifest(suite, entries, log)
    spec_by_key = {e["key"]: s for e, s in zip(entries, specs, strict=True)}
    buildable = [e["key"] for e in entries if e["label"] not in build_errors]
    blobs = {key: blob for key in buildable
             if (blob := rd.stored_design(key, log)) is not None}

    executor = make_executor(workers, dask)
    try:
        fitted, n_fits = _fit_designs(rd, executor, [k for k in buildable if k not in blobs],
                                      spec_by_key, detector_factory, source, suite, log,
                                      task_timeout_s)
        blobs.update(fitted)
        seeds = suite.test_seeds()
        items, n_reused = _pending_items(rd, blobs, len(seeds), seeds)
        n_pairs = sum(len(keys) for _, _, keys in items)
        if n_reused:
            log(f"resuming: {n_reused} result(s) already in {rd.root}, {n_pairs} to compute")
        tasks = _score_tasks(executor, items, blobs, source, suite, episodes_per_task)
        n_computed, transient_rows = _run_scoring(rd, executor, tasks, n_pairs, suite.name,
                                                  progress, task_timeout_s)
    except BaseException:  # interrupt, SIGTERM, error: stop the workers now, no orphans
        executor.close(abort=True)
        raise
    executor.close()

    board, episodes = lb.write_outputs(rd.root, manifest=manifest, suite=suite,
                                       fit_errors=_fit_errors(rd, entries, blobs, build_errors),
                                       extra_rows=transient_rows, log=log)
    return RunResult(rd.root, board, episodes, n_computed, n_reused, n_fits,
                     time.perf_counter() - t_start)
