"""Benchmark runner: fit each detector once per rig, score the test episodes in parallel.

Work flow of :func:`run_suite`:

1. Every detector is built from its :class:`DetectorSpec` and fitted **once per rig** of
   the suite (:mod:`rotorfdi_bench.harness.rigs`; one rig unless the suite sets
   ``n_rigs``) on that rig's design kit ``DesignKit(scenario with the rig's rig_seed)``;
   detectors with the parameters ``n_calibration`` / ``calibration_seed`` (built-ins:
   ``evaluator__n_calibration`` / ``evaluator__calibration_seed``) get the suite's
   calibration count and the rig's calibration seed.
   Thresholds therefore come from the rig's fault-free calibration episodes only; the
   runner never shows a detector a test label (it scores ``recording.without_truth()``).
   Each fit task prepares its rig's kit in the worker, where it stays for the next fit
   of that rig (:func:`~.tasks.worker_kit`; the kit memoises its calibration episodes
   and recordings, so the fits of a rig in one process share one simulation of them);
   the pool executor sends a rig's fits to the worker that last fitted on that rig
   (``affinity``); fits run in parallel on the executor; a fitted detector is pickled
   to ``OUT/designs/<key>.rig<R>.pkl`` (with its ``.json`` holding the pickle's HMAC
   tag under this machine's key), so a resumed run reuses the very same design; a
   pickle without this machine's tag (a received run directory) is never unpickled but
   refitted. A fit task first looks its fit up in the fit cache (:mod:`.fit_cache`:
   plain data keyed by the detector's class, code and parameters and the kit's
   identity) and prepares no kit on a hit; a later run of the same suite in a new
   directory fits nothing again.
2. The test episodes of each rig (``make_episode(rig scenario, test_start + k)``) are
   split into tasks of a few episodes; a task simulates its episodes (batched) and
   scores them with every detector (fitted on that rig) still missing a result. A
   detector that raises on an episode gives an error row (``status = "error"`` and the
   message) and the run goes on.
3. The main process writes one small JSON file per (detector, episode),
   ``OUT/results/<key>/<episode>.json`` (with the episode's ``rig``), atomically as
   results arrive (a task's files fsynced together,
   :func:`~.rundir.write_files_atomically`). After a crash or ``kill -9`` a re-run with
   the same arguments finds them and computes only the rest (a stored result counts
   only for the same rig). Finally ``episodes.csv``, ``leaderboard.csv`` and the
   breakdown tables are (re)built from these files and the rows just written
   (:mod:`rotorfdi_bench.harness.leaderboard`).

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

import hashlib
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..utils.jsonio import json_safe, write_json
from ..utils.memory import retain_freed_memory
from .episode_cache import ScenarioSource
from .executors import DEFAULT_TASK_TIMEOUT_S, SharedBlob, TaskFailure, make_executor
from .fit_cache import fit_cache_dir, fit_cache_enabled
from .identity import code_hash, detector_key, params_hash, spec_params_hash
from .progress import RunProgress
from .resultio import PhaseClock, seal_row, write_files_atomically
from .rigs import (
    episode_rig_seeds,
    fit_error_messages,
    rig_sources,
    rig_specs,
)
from .rundir import RESULT_VERSION, RunDir
from .specs import (
    DetectorSpec,
    default_detector_factory,
    parse_detector_list,
    with_suite_calibration,
)
from .suites import Suite
from .tasks import (
    EXAMPLE_POINTS,
    error_text,
    fit_task,
    release_worker_kit,
    score_task,
)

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
    #: fits loaded from the fit cache (:mod:`.fit_cache`; counted in ``n_fits`` too)
    n_fits_cached: int = 0
    #: per phase of the main process (``setup``, ``fits``, ``scoring``, ``tables``):
    #: ``{"wall_s": ..., "cpu_s": ...}`` (CPU of the main process only)
    phase_times_s: dict = field(default_factory=dict)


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


def _truth_identity(sources: dict) -> str | None:
    """The sources' common ``truth_identity`` (``"fast"`` / ``"exact"``, see
    :class:`ScenarioSource`), ``"mixed"`` if they differ, None if none has one."""
    ids = {getattr(s, "truth_identity", None) for s in sources.values()}
    ids.discard(None)
    if not ids:
        return None
    return ids.pop() if len(ids) == 1 else "mixed"


def _detector_entries(specs: list[DetectorSpec], suite: Suite, factory: Callable, log,
                      truth: str | None = None
                      ) -> tuple[list[dict], list[DetectorSpec], dict[str, str]]:
    """Manifest entries (label, key, hashes, ...) of ``specs``.

    Detectors are built unfitted in the main process (``__init__`` only stores), with
    the suite's calibration parameters filled in. ``truth`` (the episode source's truth
    model form) is folded into each key, so that results and designs of one truth
    model are never reused for another. Returns the entries, the final specs and
    ``{label: message}`` of detectors whose construction failed.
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
        # results are reused on resume only for the same class, parameters, code *and*
        # truth model of the episodes
        kchash = chash if truth is None else hashlib.sha256(
            f"{chash}:truth={truth}".encode()).hexdigest()[:16]
        entry = {"label": spec.label, "name": spec.name,
                 "params": json_safe(spec.params), "params_hash": phash,
                 "code_hash": chash, "class": qual,
                 "key": detector_key(spec.label, phash, kchash)}
        if truth is not None:
            entry["episode_truth"] = truth
        entries.append(entry)
    return entries, final_specs, build_errors


def _fit_designs(rd: RunDir, executor, to_fit: list[tuple[str, int]], fit_specs: dict,
                 factory: Callable, sources: dict, suite: Suite, log,
                 timeout_s: float | None = None, progress: RunProgress | None = None,
                 fit_cache: str | None = None
                 ) -> tuple[dict[tuple[str, int], bytes], int]:
    """Fit the (detector key, rig index) pairs ``to_fit``; store designs or fit errors.

    ``fit_cache``: directory of the fit cache (:mod:`.fit_cache`) or None.
    Returns the pickled designs by (key, rig index), the number of fit tasks run (fits
    loaded from the fit cache included) and the number of those loaded.
    """
    blobs: dict[tuple[str, int], bytes] = {}
    if not to_fit:
        return blobs, 0, 0
    rigs = suite.rigs()
    log(f"fitting {len(to_fit)} detector design(s) on the {suite.name} design kit"
        + (f"s of {len({r for _, r in to_fit})} rig(s)" if suite.n_rigs > 1 else "") + " ...")
    # rig by rig: each worker then prepares about one kit per rig it works on
    order = sorted(range(len(to_fit)), key=lambda i: (to_fit[i][1], i))
    local = getattr(executor, "local_files", False)
    tasks = [((key, r), (factory, fit_specs[key, r], sources[r], suite.rig_suite(r),
                         fit_cache,
                         (str(rd.design_pickle(key, rigs[r].rig_seed)),
                          rd.design_purpose(key, rigs[r].rig_seed)) if local else None))
             for key, r in (to_fit[i] for i in order)]
    n_fits = n_cached = 0

    def name(key, r):
        where = f" (rig {rigs[r].rig_seed})" if suite.n_rigs > 1 else ""
        return fit_specs[key, r].label + where

    progress = progress or RunProgress(enabled=False)
    with progress.design([name(key, r) for key, r in to_fit]) as phase:
        for (key, r), res in executor.map_unordered(fit_task, tasks, timeout_s,
                                                    affinity=lambda tag: tag[1]):
            n_fits += 1
            n_cached += isinstance(res, dict) and res.get("fit_cache") == "hit"
            _store_fit(rd, res, key, rigs[r], name(key, r), blobs, r, log, timeout_s)
            phase.done(name(key, r), error=not blobs.get((key, r)))
    release_worker_kit()  # in-process fits (workers=1) kept the last kit here
    return blobs, n_fits, n_cached


def _store_fit(rd: RunDir, res, key: str, rig, name: str, blobs: dict, r: int, log,
               timeout_s) -> None:
    """Store one fit's design (into ``blobs`` too) or its fit error."""
    if isinstance(res, TaskFailure):
        res = {"ok": False, "error": res.message, "design_time_s": timeout_s}
    err_path = rd.fit_error_path(key, rig.rig_seed)
    if res["ok"]:
        meta = {k: v for k, v in res.items()
                if k not in ("blob", "ok", "blob_file", "blob_sha256", "pickle_hmac")}
        meta.update(rig=rig.rig_seed, rig_index=rig.index,
                    calibration_seed=rig.calibration_seed)
        if "blob_file" in res:  # the worker wrote the pickle (PoolExecutor.local_files)
            rd.store_design_meta(key, meta, res["pickle_hmac"], rig=rig.rig_seed)
            blobs[key, r] = SharedBlob(res["blob_file"], res["blob_sha256"])
        else:
            rd.store_design(key, res["blob"], meta, rig=rig.rig_seed)
            blobs[key, r] = res["blob"]
        if err_path.exists():
            err_path.unlink()
        if res.get("fit_cache") == "hit":
            log(f"  {name}: loaded from the fit cache in {res['load_time_s']:.2f} s "
                f"(designed in {res['design_time_s']:.2f} s)")
        else:
            log(f"  {name}: designed in {res['design_time_s']:.2f} s")
    else:
        write_json(err_path, {**res, "rig": rig.rig_seed})
        log(f"  {name}: fit FAILED: {res['error']}")


def _pending_items(rd: RunDir, keys: list[str], blobs: dict, suite: Suite,
                   stored: dict[str, dict[int, dict]]
                   ) -> tuple[dict[int, list[tuple[int, int, list[str]]]], int]:
    """Per rig index, ``(episode index, seed, [keys without a result on that rig])``;
    and the number of reused results. A stored result counts only if its ``rig`` is the
    episode's rig; a detector without a design on a rig scores none of its episodes."""
    seeds = suite.test_seeds()
    rig_seeds = episode_rig_seeds(suite)
    pending: dict[int, list[str]] = {}
    n_reused = 0
    for key in keys:
        have = rd.stored_result_rigs(key, stored[key])
        for k in range(len(seeds)):
            if have.get(k) == rig_seeds[k]:
                n_reused += 1
            elif (key, suite.rig_of_episode(k)) in blobs:
                pending.setdefault(k, []).append(key)
    items: dict[int, list] = {}
    for k in sorted(pending):
        items.setdefault(suite.rig_of_episode(k), []).append((k, seeds[k], sorted(pending[k])))
    return items, n_reused


def _score_tasks(executor, items: dict[int, list], blobs: dict, sources: dict, suite: Suite,
                 episodes_per_task: int | None) -> list:
    """Tasks of a few episodes of one rig each (default size: about 4 tasks per parallel
    worker over all rigs)."""
    n_items = sum(len(v) for v in items.values())
    per_task = episodes_per_task or suite.episodes_per_task
    if not per_task:
        per_task = int(min(16, max(1, math.ceil(n_items / (4 * executor.n_parallel)))))
    examples = frozenset(range(suite.n_examples))
    tasks = []
    for r in sorted(items):
        rig_items = items[r]
        keys = sorted({k for _, _, ks in rig_items for k in ks})
        shared = executor.share({k: blobs[k, r] for k in keys})
        for i in range(0, len(rig_items), per_task):
            chunk = rig_items[i:i + per_task]
            task_blobs = {k: shared[k] for _, _, ks in chunk for k in ks}
            tasks.append((chunk[0][0], (sources[r], task_blobs, chunk, suite.warmup_s,
                                        examples)))
    return tasks


def _failure_rows(chunk: list, message: str) -> list[dict]:
    """Error rows of every (episode, detector) of a task that did not return (retried)."""
    return [{"episode": int(index), "seed": int(seed), "detector_key": key,
             "status": "error", "error": message, "persist": False}
            for index, seed, keys in chunk for key in keys]


def _run_scoring(rd: RunDir, executor, tasks: list, labels: dict[str, str], suite: Suite,
                 progress: RunProgress, timeout_s: float | None = None,
                 stored: dict[str, dict[int, dict]] | None = None
                 ) -> tuple[int, list[dict]]:
    """Run the scoring tasks, store rows as they arrive; returns (count, transient rows).

    A task that times out or whose worker dies gives error rows for its episodes; they
    are not stored (the next run computes them again). ``stored``: ``{key: {episode:
    row}}`` of the intact result files, updated with every file written here (as it
    reads back: keys sorted).
    """
    rig_seeds = episode_rig_seeds(suite)
    chunk_by_tag = {tag: args[2] for tag, args in tasks}
    totals = {label: 0 for label in labels.values()}  # episodes per detector, manifest order
    for _, (_, _, chunk, _, _) in tasks:
        for _, _, keys in chunk:
            for key in keys:
                totals[labels[key]] += 1
    n_computed = 0
    transient_rows = []
    with progress.scoring(totals) as phase:
        # a rig's tasks to the worker that scored that rig last: each worker then loads
        # (reads, checks, unpickles) the detectors of fewer rigs (oracle: 52 MB a rig)
        for tag, rows in executor.map_unordered(score_task, tasks, timeout_s,
                                                affinity=suite.rig_of_episode):
            if isinstance(rows, TaskFailure):
                rows = _failure_rows(chunk_by_tag[tag], rows.message)
            files, done = [], []
            for row in rows:
                key = row["detector_key"]
                persist, row_files = seal_row(rd, row, rig_seeds)
                if not persist:  # simulation failure: retried next run
                    transient_rows.append(row)
                elif stored is not None:
                    stored.setdefault(key, {})[int(row["episode"])] = dict(sorted(row.items()))
                files += row_files
                done.append((labels[key], row.get("status") != "ok"))
            write_files_atomically(files)  # a task's result files, fsynced together
            for label, error in done:
                n_computed += 1
                phase.done(label, error=error)
    return n_computed, transient_rows


def _fit_errors(rd: RunDir, entries: list[dict], blobs: dict, suite: Suite,
                build_errors: dict[str, str]) -> dict[str, str]:
    """``{key: message}`` of detectors without a design (construction or fit failure)."""
    out = {e["key"]: build_errors[e["label"]] for e in entries if e["label"] in build_errors}
    index_of = {r.rig_seed: r.index for r in suite.rigs()}
    out.update(fit_error_messages(
        [e["key"] for e in entries if e["label"] not in build_errors], suite,
        lambda key, seed: (key, index_of[seed]) in blobs, rd.fit_error))
    return out


def _stderr_log(progress: bool) -> Callable[[str], None]:
    def log(msg: str) -> None:
        if progress:
            from tqdm import tqdm

            tqdm.write(msg, file=sys.stderr)  # above an active progress bar
            sys.stderr.flush()
    return log


def run_suite(suite: Suite, detectors: Sequence[DetectorSpec], out_dir: str | os.PathLike, *,
              workers: int | None = None, dask=None, progress: bool = True,
              detector_factory: Callable = default_detector_factory, source=None,
              episode_cache: str | os.PathLike | None = None,
              episodes_per_task: int | None = None, log=None,
              task_timeout_s: float | None = DEFAULT_TASK_TIMEOUT_S,
              fit_cache: bool = True) -> RunResult:
    """Run (or resume) ``detectors`` on ``suite``, writing everything under ``out_dir``.

    Parameters
    ----------
    suite : Suite
        The benchmark suite (:func:`~rotorfdi_bench.harness.suites.load_suite`).
    detectors : list of DetectorSpec
        What to run: ``DetectorSpec(label, name, params)`` each.
    out_dir : path
        Run directory; an existing one of the same suite is resumed.
    workers : int, optional
        Process-pool size (default ``os.cpu_count()``); 1 runs in-process. With
        ``dask="local"`` the number of LocalCluster worker processes.
    dask : str or distributed.Client, optional
        ``"local"``, a scheduler address, or a client: run on dask.distributed.
    progress : bool
        Show the progress on stderr (:class:`~.progress.RunProgress`: tqdm bars of the
        designs and one per detector on a terminal, a status line every 10 s otherwise).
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
    fit_cache : bool
        Look fitted detectors up in the fit cache and store new fits there
        (:mod:`.fit_cache`, ``<cache root>/fits``; default True). Only with the default
        ``detector_factory`` (a custom factory may build detectors that their
        parameters do not describe) and unless ``$ROTORFDI_BENCH_FIT_CACHE`` is ``0``.

    Returns
    -------
    RunResult
        The run directory, the leaderboard and per-episode DataFrames, and counts of
        computed and reused pairs and of fits, with the wall time in s.
    """
    t_start, c_start = time.perf_counter(), time.process_time()
    retain_freed_memory()  # episodes allocate MB of arrays each (utils.memory); forks inherit it
    log = log or _stderr_log(progress)
    workers, specs = _check_run_args(workers, detectors)
    if task_timeout_s is not None and not (isinstance(task_timeout_s, (int, float))
                                           and 0 < task_timeout_s < math.inf):
        raise ValueError(f"task_timeout_s (--task-timeout) must be a finite number > 0 s "
                         f"or None, got {task_timeout_s!r}")
    sources = rig_sources(suite, source, episode_cache)
    rd = RunDir(out_dir, log=log)
    with rd.lock("run"):  # one process per run directory; stale temp files are its own
        rd.remove_stale_tmp()
        use_fit_cache = (fit_cache and fit_cache_enabled()
                         and detector_factory is default_detector_factory)
        return _run_locked(rd, suite, specs, workers, dask, detector_factory, sources,
                           episodes_per_task, progress, log, task_timeout_s,
                           PhaseClock(t_start, c_start),
                           fit_cache_dir() if use_fit_cache else None)


def _run_locked(rd: RunDir, suite: Suite, specs: list, workers: int, dask, detector_factory,
                sources, episodes_per_task, progress: bool, log, task_timeout_s,
                clock: PhaseClock, fit_cache: str | None = None) -> RunResult:
    """The body of :func:`run_suite` under the directory lock: fit, score, write tables."""
    from . import leaderboard as lb

    display = RunProgress(enabled=progress)
    entries, _, build_errors = _detector_entries(specs, suite, detector_factory, log,
                                                 _truth_identity(sources))
    manifest = rd.update_manifest(suite, entries, log)
    fit_specs = {}  # (key, rig index) -> the spec fitted on that rig
    for e, spec in zip(entries, specs, strict=True):
        if e["label"] not in build_errors:
            for r, rig_spec in rig_specs(spec, suite, detector_factory).items():
                fit_specs[e["key"], r] = rig_spec
    rig_seed_of = {r.index: r.rig_seed for r in suite.rigs()}
    blobs = {unit: blob for unit in fit_specs
             if (blob := rd.stored_design(unit[0], log, rig=rig_seed_of[unit[1]])) is not None}

    executor = make_executor(workers, dask)
    clock.mark("setup")
    try:
        fitted, n_fits, n_cached = _fit_designs(
            rd, executor, [u for u in fit_specs if u not in blobs], fit_specs,
            detector_factory, sources, suite, log, task_timeout_s, display, fit_cache)
        blobs.update(fitted)
        clock.mark("fits")
        keys = [e["key"] for e in entries if e["label"] not in build_errors]
        # the intact result files, read once: for the pending pairs and for the tables
        stored = {key: rd.valid_results(key) for key in keys}
        items, n_reused = _pending_items(rd, keys, blobs, suite, stored)
        n_pairs = sum(len(ks) for rig_items in items.values() for _, _, ks in rig_items)
        if n_reused:
            log(f"resuming: {n_reused} result(s) already in {rd.root}, {n_pairs} to compute")
        tasks = _score_tasks(executor, items, blobs, sources, suite, episodes_per_task)
        labels = {e["key"]: e["label"] for e in entries}
        n_computed, transient_rows = _run_scoring(rd, executor, tasks, labels, suite,
                                                  display, task_timeout_s, stored)
    except BaseException:  # interrupt, SIGTERM, error: stop the workers now, no orphans
        executor.close(abort=True)
        raise
    executor.close()
    clock.mark("scoring")

    board, episodes = lb.write_outputs(rd.root, manifest=manifest, suite=suite,
                                       fit_errors=_fit_errors(rd, entries, blobs, suite,
                                                              build_errors),
                                       extra_rows=transient_rows, log=log,
                                       known_results=stored)
    clock.mark("tables")
    wall = sum(p["wall_s"] for p in clock.times.values())
    return RunResult(rd.root, board, episodes, n_computed, n_reused, n_fits, wall,
                     n_cached, clock.times)
