"""Detectors cannot hurt each other or the run: inputs, outputs, hangs, deaths, signals.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import json
import os
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hostile_helpers import (
    SLEEPY,
    children_of,
    is_alive,
)
from test_runner import FakeSource, MeanShiftDetector, _episode, _Result, make_suite

from rotorfdi_bench.harness.runner import DetectorSpec, run_suite


class WriterDetector(MeanShiftDetector):
    """Writes into the recording it is given (as a careless detector might)."""

    def score(self, rec):
        rec.y[:] = 0.0
        return super().score(rec)


class HostileDetector(MeanShiftDetector):
    """Misbehaves on one seed: ``mode`` in nan, float_alarms, exit, die, hang."""

    def __init__(self, mode="nan", seed=1001, **kw):
        super().__init__(**kw)
        self.mode, self.seed = mode, seed

    def get_params(self):
        return {**super().get_params(), "mode": self.mode, "seed": self.seed}

    def score(self, rec):
        res = super().score(rec)
        if not np.array_equal(rec.y, _episode(self.seed).y):  # detectors see no seed
            return res
        if self.mode == "nan":
            res.scores[5] = np.nan
        elif self.mode == "float_alarms":
            return _Result(res.scores, res.alarms.astype(float) * 0.5, res.first_alarm_s, None)
        elif self.mode == "exit":
            raise SystemExit(3)
        elif self.mode == "die":
            os._exit(7)
        elif self.mode == "hang":
            while True:  # a hang that even swallows exceptions
                try:
                    threading.Event().wait(0.05)
                except Exception:
                    pass
        return res


HOSTILE = {"mean": MeanShiftDetector, "writer": WriterDetector, "hostile": HostileDetector}


def hostile_factory(spec):
    return HOSTILE[spec.name](**spec.params)


class NaNSource(FakeSource):
    """Episodes with one non-finite sample in sensor 0 (a dropout)."""

    def episodes(self, seeds):
        recs = super().episodes(seeds)
        for r in recs:
            r.y[100, 0] = np.nan
            r.speed_rad_s[0] = np.inf
        return recs


def _hostile_run(tmp_path, specs, out="run", n=6, source=None, **kw):
    return run_suite(make_suite(n), specs, tmp_path / out, progress=False,
                     detector_factory=hostile_factory, source=source or FakeSource(), **kw)


def _rows(res, label):
    return res.episodes[res.episodes["detector"] == label].reset_index(drop=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_detector_writing_its_input_cannot_change_another(tmp_path, workers):
    alone = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], "alone", workers=1)
    both = _hostile_run(tmp_path, [DetectorSpec("writer", "writer"),
                                   DetectorSpec("mean", "mean")], "both", workers=workers)
    cols = ["episode", "detected", "first_alarm_s", "max_score_healthy", "max_score_fault",
            "status"]
    import pandas as pd

    pd.testing.assert_frame_equal(_rows(both, "mean")[cols], _rows(alone, "mean")[cols],
                                  check_dtype=False)
    writer = _rows(both, "writer")
    assert (writer["status"] == "error").all()
    assert writer["error"].str.contains("read-only").all()


def test_nan_sample_is_held_and_flagged_not_silencing(tmp_path):
    from rotorfdi_bench.harness.isolation import hold_last_finite

    held, bad = hold_last_finite(np.array([[np.nan, 1.0], [2.0, np.inf], [3.0, 4.0]]))
    np.testing.assert_array_equal(held, [[2.0, 1.0], [2.0, 1.0], [3.0, 4.0]])
    np.testing.assert_array_equal(bad, [True, True, False])
    res = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], source=NaNSource(),
                       workers=1)
    assert (res.episodes["status"] == "ok").all()
    scores = res.episodes[["max_score_healthy", "max_score_fault"]].fillna(0)
    assert np.isfinite(scores).all(axis=None)
    row = json.loads(next((tmp_path / "run" / "results").glob("*/000000.json")).read_text())
    assert row["n_nonfinite_samples"] == 2  # samples 0 (speed) and 100 (y)


@pytest.mark.parametrize("mode,message", [
    ("nan", r"scores: 1 of 500 non-finite \(first at sample 5"),
    ("float_alarms", "alarms must be boolean, got dtype float64"),
    ("exit", "SystemExit: 3"),
])
@pytest.mark.parametrize("workers", [1, 2])
def test_bad_output_or_exit_is_an_error_row(tmp_path, mode, message, workers):
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": mode}),
                                  DetectorSpec("mean", "mean")], workers=workers,
                       episodes_per_task=1)
    hostile = _rows(res, "hostile")
    bad = hostile[hostile["seed"] == 1001]
    assert list(bad["status"]) == ["error"]
    assert bad["error"].str.contains(message).all(), bad["error"].tolist()
    assert (hostile[hostile["seed"] != 1001]["status"] == "ok").all()
    assert (_rows(res, "mean")["status"] == "ok").all() and len(res.episodes) == 12


@pytest.mark.parametrize("workers", [1, 2])
def test_hanging_detector_is_stopped_by_the_task_timeout(tmp_path, workers):
    import time

    t0 = time.monotonic()
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": "hang"}),
                                  DetectorSpec("mean", "mean")], workers=workers,
                       episodes_per_task=1, task_timeout_s=2.0)
    assert time.monotonic() - t0 < 300  # bounded (a hang would never end), load-tolerant
    bad = res.episodes[(res.episodes["seed"] == 1001) & (res.episodes["status"] == "error")]
    assert len(bad) >= 1 and bad["error"].str.contains("time limit of 2 s").all()
    ok = res.episodes[res.episodes["seed"] != 1001]
    assert (ok["status"] == "ok").all() and len(ok) == 10


def test_dying_worker_gives_error_rows_and_the_pool_is_rebuilt(tmp_path):
    res = _hostile_run(tmp_path, [DetectorSpec("hostile", "hostile", {"mode": "die"}),
                                  DetectorSpec("mean", "mean")], workers=2,
                       episodes_per_task=1)
    bad = res.episodes[res.episodes["status"] == "error"]
    assert set(bad["seed"]) == {1001}
    assert bad["error"].str.contains("worker process running this task died").all()
    assert (res.episodes[res.episodes["seed"] != 1001]["status"] == "ok").all()
    # not stored: the next run tries again
    again = _hostile_run(tmp_path, [DetectorSpec("mean", "mean")], workers=2)
    assert again.n_computed == 1


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_signal_stops_the_run_without_orphaned_workers(tmp_path, sig):
    import signal
    import subprocess
    import time

    from test_runner import _real_suite

    (tmp_path / "sleepy_plugin.py").write_text(SLEEPY)
    marks = tmp_path / "marks"
    marks.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "SLEEPY_MARKS": str(marks)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rotorfdi_bench.cli", "run", "--suite",
         str(_real_suite(tmp_path, 4)), "--detector", "sleepy_plugin:Sleepy",
         "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # start as from a shell: an ignored SIGINT is inherited through exec, and Python
        # then installs no KeyboardInterrupt handler. The session itself ignores SIGINT
        # when pytest is a background job of a non-interactive shell (`.ci/run > log &`;
        # conftest.py says so at the start): without this reset the test then fails as in
        # the clean-clone CI at 57d982b (the run's main thread polling in map_unordered,
        # the handler never ran). No test leaves its worker ignoring SIGINT: conftest.py
        # checks every test's signal dispositions.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 600  # a loaded machine simulates slowly
        while not list(marks.iterdir()) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        scoring = [int(p.name) for p in marks.iterdir()]
        workers = children_of(proc.pid)  # every child process (the pool's workers)
        assert scoring and set(scoring) <= set(workers) and len(workers) >= 2
        proc.send_signal(getattr(signal, sig))
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            # still running: the stacks of its threads (faulthandler on SIGUSR1) say where
            proc.send_signal(signal.SIGUSR1)
            time.sleep(2.0)
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"{sig} did not stop the run within 30 s; its stacks:\n{err[-6000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    time.sleep(0.5)
    assert not [w for w in workers if is_alive(w)]
