"""The fits and the scoring of a run, as one stream of tasks where the executor allows.

:func:`fit_and_score` runs the fit tasks (rig by rig, the longest first within a rig)
and the scoring tasks (a few episodes of one rig each) of :func:`.runner.run_suite`, as one
call of the executor's ``map_unordered`` with the scoring tasks as its ``more``
(:mod:`.executors`). On the process pool the scoring tasks of a rig are handed to the
executor as soon as that rig's fits are done, so a worker that has no fit left scores
episodes instead of waiting for the other worker's last fit (measured on paper-8sensor
with 2 workers: a worker idled 2.4 s at the end of the fits). Other executors run every
fit first, then every scoring task. Either way each result depends only on its task's
arguments, never on the order.
"""

from __future__ import annotations

import contextlib
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from ..utils.jsonio import write_json
from .executors import TaskFailure
from .progress import RunProgress
from .resultio import seal_row, write_files_atomically
from .rigs import episode_rig_seeds
from .rundir import RunDir
from .sharedblob import SharedBlob
from .suites import Suite
from .tasks import release_worker_kit, run_task

__all__ = ["RunSetup", "fit_and_score"]

#: Typical fit cost order of the built-in detectors (longest first within a rig, so that
#: the short fits fill the end of the fit phase); unknown names come last.
FIT_ORDER = ("oracle", "signal", "uio", "mmp", "riccati", "observer")


def _fit_rank(name: str) -> int:
    return FIT_ORDER.index(name) if name in FIT_ORDER else len(FIT_ORDER)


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


def _pending_items(rd: RunDir, keys: list[str], has_design: Callable, suite: Suite,
                   stored: dict[str, dict[int, dict]]
                   ) -> tuple[dict[int, list[tuple[int, int, list[str]]]], int]:
    """Per rig index, ``(episode index, seed, [keys without a result on that rig])``;
    and the number of reused results. A stored result counts only if its ``rig`` is the
    episode's rig; a detector without a design on a rig (``has_design(key, r)``) scores
    none of its episodes."""
    seeds = suite.test_seeds()
    rig_seeds = episode_rig_seeds(suite)
    pending: dict[int, list[str]] = {}
    n_reused = 0
    for key in keys:
        have = rd.stored_result_rigs(key, stored[key])
        for k in range(len(seeds)):
            if have.get(k) == rig_seeds[k]:
                n_reused += 1
            elif has_design(key, suite.rig_of_episode(k)):
                pending.setdefault(k, []).append(key)
    items: dict[int, list] = {}
    for k in sorted(pending):
        items.setdefault(suite.rig_of_episode(k), []).append((k, seeds[k], sorted(pending[k])))
    return items, n_reused


def _failure_rows(chunk: list, message: str) -> list[dict]:
    """Error rows of every (episode, detector) of a task that did not return (retried)."""
    return [{"episode": int(index), "seed": int(seed), "detector_key": key,
             "status": "error", "error": message, "persist": False}
            for index, seed, keys in chunk for key in keys]


class _ScoringTasks:
    """The scoring tasks of the rigs whose fits are done (``more`` of the pool executor).

    Called, it returns the tasks of the rigs made ready since the last call (each rig's
    detectors shared once, :meth:`executor.share`); ``exhausted`` once every rig's tasks
    were handed out.
    """

    def __init__(self, executor, items: dict, blobs: dict, sources: dict, suite: Suite,
                 per_task: int):
        self.executor, self.items, self.blobs = executor, items, blobs
        self.sources, self.suite, self.per_task = sources, suite, per_task
        self.ready: list[int] = []
        self.left = set(range(suite.n_rigs))
        self.chunks: dict = {}  # task tag -> its items (for failure rows)
        self.examples = frozenset(range(suite.n_examples))

    @property
    def exhausted(self) -> bool:
        return not self.left

    def rig_ready(self, r: int) -> None:
        self.ready.append(r)

    def __call__(self) -> list:
        tasks = []
        for r in sorted(self.ready):
            self.left.discard(r)
            rig_items = [(k, seed, [key for key in ks if (key, r) in self.blobs])
                         for k, seed, ks in self.items.get(r, [])]
            rig_items = [it for it in rig_items if it[2]]
            keys = sorted({key for _, _, ks in rig_items for key in ks})
            shared = self.executor.share({key: self.blobs[key, r] for key in keys})
            for i in range(0, len(rig_items), self.per_task):
                chunk = rig_items[i:i + self.per_task]
                tag = ("score", chunk[0][0])
                self.chunks[tag] = chunk
                task_blobs = {key: shared[key] for _, _, ks in chunk for key in ks}
                tasks.append((tag, ("score", self.sources[r], task_blobs, chunk,
                                    self.suite.warmup_s, self.examples)))
        self.ready.clear()
        return tasks


@dataclass(frozen=True)
class RunSetup:
    """What the fits and the scoring of a run work with, fixed for the run.

    Attributes
    ----------
    rd : RunDir
        The run directory.
    executor : object
        Where the tasks run (:mod:`.executors`).
    suite : Suite
        The suite.
    sources : dict
        Episode source of each rig index.
    factory : callable(DetectorSpec) -> detector
        Builds the unfitted detectors (in the workers).
    log : callable(str)
        Status messages.
    progress : RunProgress
        The progress display.
    timeout_s : float or None
        Time limit of one task, s.
    fit_cache : str or None
        Fit cache directory (None: off).
    episodes_per_task : int or None
        Episodes per scoring task (None: the suite's, else automatic).
    """

    rd: RunDir
    executor: object
    suite: Suite
    sources: dict
    factory: Callable
    log: Callable[[str], None]
    progress: RunProgress
    timeout_s: float | None
    fit_cache: str | None
    episodes_per_task: int | None


class _Pipeline:
    """State of :func:`fit_and_score` (its parameters, the counts, the progress phases)."""

    def __init__(self, setup: RunSetup, to_fit, fit_specs, blobs, keys, labels, stored,
                 on_fits_done):
        self.setup = setup
        rd, executor, suite, log = setup.rd, setup.executor, setup.suite, setup.log
        self.rd, self.executor, self.suite, self.log = rd, executor, suite, log
        self.to_fit, self.fit_specs = to_fit, fit_specs
        self.blobs, self.labels, self.stored = blobs, labels, stored
        self.on_fits_done = on_fits_done
        self.rigs = suite.rigs()
        self.rig_seeds = episode_rig_seeds(suite)
        fitting = set(to_fit)
        self.items, n_reused = _pending_items(
            rd, keys, lambda k, r: (k, r) in blobs or (k, r) in fitting, suite, stored)
        if n_reused:
            log(f"resuming: {n_reused} result(s) already in {rd.root}, "
                f"{sum(len(ks) for v in self.items.values() for _, _, ks in v)} to compute")
        n_items = sum(len(v) for v in self.items.values())
        per_task = setup.episodes_per_task or suite.episodes_per_task or int(
            min(16, max(1, math.ceil(n_items / (4 * executor.n_parallel)))))
        self.scoring = _ScoringTasks(executor, self.items, blobs, setup.sources, suite,
                                     per_task)
        self.open_fits = Counter(r for _, r in to_fit)
        for r in range(suite.n_rigs):
            if not self.open_fits[r]:
                self.scoring.rig_ready(r)
        self.out = {"n_fits": 0, "n_fits_cached": 0, "n_computed": 0, "n_reused": n_reused,
                    "transient_rows": []}
        self.shown: list = []  # scoring progress not yet shown (rows during the fits)
        self.stack = contextlib.ExitStack()
        self.design_phase = self.score_phase = None

    def name(self, key: str, r: int) -> str:
        where = f" (rig {self.rigs[r].rig_seed})" if self.suite.n_rigs > 1 else ""
        return self.fit_specs[key, r].label + where

    def fit_tasks(self) -> list:
        """Rig by rig (a worker prepares about one kit per rig it works on), the longest
        fits of a rig first."""
        rd, rigs, to_fit = self.rd, self.rigs, self.to_fit
        order = sorted(to_fit, key=lambda u: (u[1], _fit_rank(self.fit_specs[u].name),
                                              to_fit.index(u)))
        local = getattr(self.executor, "local_files", False)
        return [(("fit", key, r),
                 ("fit", self.setup.factory, self.fit_specs[key, r], self.setup.sources[r],
                  self.suite.rig_suite(r), self.setup.fit_cache,
                  (str(rd.design_pickle(key, rigs[r].rig_seed)),
                   rd.design_purpose(key, rigs[r].rig_seed)) if local else None))
                for key, r in order]

    def affinity(self, tag) -> int:
        return tag[2] if tag[0] == "fit" else self.suite.rig_of_episode(tag[1])

    def handle(self, tag, res) -> None:
        """Store a fit's design or a scoring task's rows."""
        if tag[0] == "fit":
            _, key, r = tag
            self.out["n_fits"] += 1
            self.out["n_fits_cached"] += isinstance(res, dict) and res.get("fit_cache") == "hit"
            _store_fit(self.rd, res, key, self.rigs[r], self.name(key, r), self.blobs, r,
                       self.log, self.setup.timeout_s)
            self.design_phase.done(self.name(key, r), error=not self.blobs.get((key, r)))
            self.open_fits[r] -= 1
            if not self.open_fits[r]:
                self.scoring.rig_ready(r)
            if self.out["n_fits"] == len(self.to_fit):
                self.fits_done()
            return
        rows = _failure_rows(self.scoring.chunks[tag], res.message) \
            if isinstance(res, TaskFailure) else res
        files = []
        for row in rows:
            key = row["detector_key"]
            persist, row_files = seal_row(self.rd, row, self.rig_seeds)
            if not persist:  # simulation failure: retried next run
                self.out["transient_rows"].append(row)
            else:
                self.stored.setdefault(key, {})[int(row["episode"])] = dict(sorted(row.items()))
            files += row_files
            self.shown.append((self.labels[key], row.get("status") != "ok"))
        write_files_atomically(files)  # a task's result files, fsynced together
        self.out["n_computed"] += len(rows)
        self.show()

    def show(self) -> None:
        if self.score_phase is not None:
            for label, error in self.shown:
                self.score_phase.done(label, error=error)
            self.shown.clear()

    def fits_done(self) -> None:
        """End the design display, start the scoring display (with the rows so far)."""
        self.stack.close()
        self.on_fits_done()
        release_worker_kit()  # in-process fits (workers=1) kept the last kit here
        totals = {label: 0 for label in self.labels.values()}
        for r, rig_items in self.items.items():
            for _, _, ks in rig_items:
                for key in ks:
                    totals[self.labels[key]] += (key, r) in self.blobs
        self.score_phase = self.stack.enter_context(self.setup.progress.scoring(totals))
        self.show()

    def run(self) -> dict:
        ex, to_fit = self.executor, self.to_fit
        if to_fit:
            self.log(f"fitting {len(to_fit)} detector design(s) on the {self.suite.name} "
                     "design kit" + (f"s of {len(self.open_fits)} rig(s)"
                                     if self.suite.n_rigs > 1 else "") + " ...")
        with self.stack:
            self.design_phase = self.stack.enter_context(
                self.setup.progress.design([self.name(key, r) for key, r in to_fit]))
            if not to_fit:
                self.fits_done()
            # the scoring tasks as ``more``: on the pool a rig's start once its fits are
            # done, elsewhere all of them after every fit (executors.in_stages)
            for tag, res in ex.map_unordered(run_task, self.fit_tasks(), self.setup.timeout_s,
                                             self.affinity, more=self.scoring):
                self.handle(tag, res)
        return self.out


def fit_and_score(setup: RunSetup, to_fit: list[tuple[str, int]], fit_specs: dict,
                  blobs: dict, keys: list[str], labels: dict[str, str], stored: dict,
                  on_fits_done: Callable[[], None] = lambda: None) -> dict:
    """Fit ``to_fit`` (``(key, rig index)`` pairs; ``fit_specs``: the spec of each) and
    score every pending pair of the detectors ``keys`` (``labels``: their labels).

    ``blobs`` (designs by ``(key, rig index)``, the stored ones) gets the new designs;
    ``stored`` (``{key: {episode: row}}`` of the intact result files) every result file
    written, as it reads back (keys sorted); ``on_fits_done`` is called once every fit
    is stored. Returns ``n_fits``, ``n_fits_cached``, ``n_computed``, ``n_reused`` and
    ``transient_rows`` (rows not stored: retried by the next run).
    """
    return _Pipeline(setup, to_fit, fit_specs, blobs, keys, labels, stored,
                     on_fits_done).run()
