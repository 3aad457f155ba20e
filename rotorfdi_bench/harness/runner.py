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
   :func:`~.resultio.write_files_atomically`). After a crash or ``kill -9`` a re-run with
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

from ..utils.jsonio import json_safe
from ..utils.memory import retain_freed_memory
from .episode_cache import ScenarioSource
from .executors import DEFAULT_TASK_TIMEOUT_S, make_executor
from .fit_cache import fit_cache_dir, fit_cache_enabled, fit_cache_max_bytes
from .identity import code_hash, detector_key, params_hash, spec_params_hash
from .pipeline import RunSetup, fit_and_score
from .progress import RunProgress
from .resultio import PhaseClock
from .rigs import (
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
        if use_fit_cache:
            fit_cache_max_bytes()  # a bad $ROTORFDI_BENCH_FIT_CACHE_MAX_MB fails here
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
    keys = [e["key"] for e in entries if e["label"] not in build_errors]
    # the intact result files, read once: for the pending pairs and for the tables
    stored = {key: rd.valid_results(key) for key in keys}
    try:
        setup = RunSetup(rd=rd, executor=executor, suite=suite, sources=sources,
                         factory=detector_factory, log=log, progress=display,
                         timeout_s=task_timeout_s, fit_cache=fit_cache,
                         episodes_per_task=episodes_per_task)
        done = fit_and_score(setup, [u for u in fit_specs if u not in blobs], fit_specs, blobs,
                             keys, {e["key"]: e["label"] for e in entries}, stored,
                             on_fits_done=lambda: clock.mark("fits"))
    except BaseException:  # interrupt, SIGTERM, error: stop the workers now, no orphans
        executor.close(abort=True)
        raise
    executor.close()
    clock.mark("scoring")

    board, episodes = lb.write_outputs(rd.root, manifest=manifest, suite=suite,
                                       fit_errors=_fit_errors(rd, entries, blobs, suite,
                                                              build_errors),
                                       extra_rows=done["transient_rows"], log=log,
                                       known_results=stored)
    clock.mark("tables")
    wall = sum(p["wall_s"] for p in clock.times.values())
    return RunResult(rd.root, board, episodes, done["n_computed"], done["n_reused"],
                     done["n_fits"], wall, done["n_fits_cached"], clock.times)
