"""Runner: design once, parallel scoring, executors equivalence, resume after kill -9, errors.

Fast tests use a tiny synthetic episode source and detectors defined here (the
runner's protocol: ``source.episodes(seeds)``, ``source.design_kit()``, a detector
with ``fit(kit)`` and ``score(recording)``), so they test the harness alone; the
tests at the end run the real scenarios and detectors when those are available.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from suite_files import real_suite_text

from rotorfdi_bench.episodes.recording import GroundTruth, Recording
from rotorfdi_bench.harness.leaderboard import LEADERBOARD_COLUMNS, TIMING_COLUMNS
from rotorfdi_bench.harness.runner import DetectorSpec, run_suite
from rotorfdi_bench.harness.suites import Suite

FS = 1000.0
N = 500  # 0.5 s episodes
TESTS_DIR = Path(__file__).resolve().parent


# ----------------------------------------------------------------------------------------
# synthetic episodes and detectors
# ----------------------------------------------------------------------------------------
def _episode(seed: int, force_healthy: bool = False) -> Recording:
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    faulty = (not force_healthy) and rng.random() < 0.5
    speed_hz = rng.uniform(0, 150)
    y = rng.normal(0, 1, (N, 2))
    active = np.zeros(N, bool)
    if faulty:
        onset = rng.uniform(0.1, 0.3)
        k = int(math.ceil(onset * FS))
        y[k:] += rng.uniform(0.0, 0.3)
        active[k:] = True
        truth = GroundTruth(active, "disc", onset, 1.0)
    else:
        truth = GroundTruth(active)
    speed = np.full(N, 2 * np.pi * speed_hz)
    return Recording(FS, y, speed, np.cumsum(speed) / FS, np.zeros((N, 2)), ("s1", "s2"),
                     truth, {"seed": seed})


class FakeKit:
    def __init__(self, calibration_seed):
        self.calibration_seed = calibration_seed

    def calibration_episodes(self, n, seed=0):
        # a separate seed branch, as the real design kit: never a test episode
        return [_episode(10_000_000 + self.calibration_seed * 1000 + seed + k, True)
                for k in range(n)]


@dataclass
class FakeSource:
    calibration_seed: int = 3
    calls: int = 0

    def episodes(self, seeds):
        return [_episode(int(s)) for s in seeds]

    def design_kit(self):
        return FakeKit(self.calibration_seed)


class MeanShiftDetector:
    """Moving average of the mean over sensors; threshold from calibration maxima."""

    def __init__(self, window=20, margin=1.0, fail_on_seed=None, sleep_s=0.0,
                 n_calibration=2, calibration_seed=0):
        self.window, self.margin = window, margin
        self.fail_on_seed, self.sleep_s = fail_on_seed, sleep_s
        self.n_calibration, self.calibration_seed = n_calibration, calibration_seed

    def get_params(self):
        return {"window": self.window, "margin": self.margin,
                "fail_on_seed": self.fail_on_seed, "sleep_s": self.sleep_s,
                "n_calibration": self.n_calibration, "calibration_seed": self.calibration_seed}

    def _scores(self, rec):
        m = rec.y.mean(axis=1)
        c = np.cumsum(np.concatenate([[0.0], m]))
        w = self.window
        out = np.empty(rec.n_samples)
        for i in range(rec.n_samples):
            lo = max(0, i + 1 - w)
            out[i] = (c[i + 1] - c[lo]) / (i + 1 - lo)
        return out

    def fit(self, kit):
        cal = kit.calibration_episodes(self.n_calibration, seed=self.calibration_seed)
        self.threshold_ = self.margin * np.mean([self._scores(r)[20:].max() for r in cal])
        self.design_info_ = {"design_time_s": 0.001, "n_calibration": len(cal)}
        return self

    def score(self, rec):
        assert rec.truth is None, "runner leaked the truth"
        # detectors see no seed (without_truth drops meta): recognise the episode by its data
        if self.fail_on_seed is not None and np.array_equal(rec.y, _episode(self.fail_on_seed).y):
            raise RuntimeError(f"boom on seed {self.fail_on_seed}")
        if self.sleep_s:
            time.sleep(self.sleep_s)
        s = self._scores(rec)
        a = s > self.threshold_
        first = float(np.flatnonzero(a)[0] / FS) if a.any() else math.nan
        return _Result(s, a, first, None)


@dataclass
class _Result:
    scores: np.ndarray
    alarms: np.ndarray
    first_alarm_s: float
    residuals: np.ndarray | None


class BadFitDetector(MeanShiftDetector):
    def fit(self, kit):
        raise np.linalg.LinAlgError("design failed: singular matrix")


DETECTORS = {"mean": MeanShiftDetector, "badfit": BadFitDetector}


def fake_factory(spec: DetectorSpec):
    return DETECTORS[spec.name](**spec.params)


def make_suite(n=24, **scoring) -> Suite:
    data = {
        "suite": {"name": "fake", "version": "1", "n_test_episodes": n,
                  "n_calibration_episodes": 6},
        "seeds": {"test_start": 1000, "calibration": 3},
        "scoring": {"warmup_s": 0.02, "n_examples": 2, "speed_bands_hz": [0, 50, 100, 150],
                    **scoring},
        "scenario": {"kind": "synthetic"},
    }
    return Suite.from_dict(data)


SPECS = [DetectorSpec("mean", "mean", {}),
         DetectorSpec("mean-w5", "mean", {"window": 5, "margin": 1.2})]


def _run(tmp, suite=None, specs=SPECS, **kw):
    kw.setdefault("progress", False)
    return run_suite(suite or make_suite(), specs, tmp, detector_factory=fake_factory,
                     source=FakeSource(), **kw)


def _strip_timing(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


# ----------------------------------------------------------------------------------------
# tests
# ----------------------------------------------------------------------------------------
def test_run_writes_contract_files_and_independent_scoring(tmp_path):
    res = _run(tmp_path / "run", workers=1)
    out = tmp_path / "run"
    for name in ("run.json", "episodes.csv", "leaderboard.csv",
                 "leaderboard_by_speed_band.csv", "leaderboard_by_fault_type.csv"):
        assert (out / name).is_file(), name
    board = pd.read_csv(out / "leaderboard.csv")
    assert list(board.columns[:len(LEADERBOARD_COLUMNS)]) == list(LEADERBOARD_COLUMNS)
    assert list(board["detector"]) == ["mean", "mean-w5"]
    assert board["params_hash"].nunique() == 2
    assert (board["n_episodes"] == 24).all() and (board["seed"] == 1000).all()
    eps = pd.read_csv(out / "episodes.csv")
    assert len(eps) == 48 and set(eps["status"]) == {"ok"}
    assert list(eps[eps.detector == "mean"]["seed"]) == list(range(1000, 1024))

    # recompute one detector's numbers from scratch, without the runner; the suite's
    # calibration count (6) and seed (3) were given to the detector
    det = MeanShiftDetector(n_calibration=6, calibration_seed=3).fit(FakeKit(3))
    n_det = n_faulty = n_fa = 0
    delays = []
    for k in range(24):
        rec = _episode(1000 + k)
        a = det.score(rec.without_truth()).alarms
        t = np.arange(N) / FS
        ev = t >= 0.02
        onset = rec.truth.onset_s if rec.truth.is_faulty else np.inf
        n_fa += bool(np.any(a & ev & (t < onset)))
        if rec.truth.is_faulty:
            n_faulty += 1
            hit = np.flatnonzero(a & ev & (t >= onset))
            if hit.size:
                n_det += 1
                delays.append(t[hit[0]] - onset)
    row = board.iloc[0]
    assert 0 < n_det < n_faulty and n_fa > 0  # a non-trivial case
    assert row["detection_rate"] == pytest.approx(n_det / n_faulty)
    assert row["false_alarm_rate"] == pytest.approx(n_fa / 24)
    assert row["delay_median_s"] == pytest.approx(np.median(delays))
    assert row["n_faulty"] == n_faulty
    assert 0.5 < row["auc"] <= 1.0
    assert row["threshold"] == pytest.approx(det.threshold_)
    # example traces of the first n_examples episodes
    assert len(list((out / "examples").rglob("*.npz"))) == 2 * 2
    assert res.n_computed == 48 and res.n_reused == 0 and res.n_fits == 2


def test_calibration_never_sees_test_episodes(tmp_path):
    suite = make_suite()
    kit = FakeSource().design_kit()
    cal = kit.calibration_episodes(6, seed=3)
    test = FakeSource().episodes(suite.test_seeds())
    for c in cal:
        assert c.truth.fault_type == "none"
        assert all(not np.array_equal(c.y, t.y) for t in test)


def test_workers_and_executors_give_identical_results(tmp_path):
    """Serial, process pool (2 workers, 1-episode tasks) and dask LocalCluster agree."""
    suite = make_suite(n=20)
    serial = _run(tmp_path / "serial", suite, workers=1)
    pool = _run(tmp_path / "pool", suite, workers=2, episodes_per_task=1)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:  # a client given by the caller
            dsk = _run(tmp_path / "dask", suite, dask=client, episodes_per_task=3)
        # a scheduler address, as with --dask ADDRESS (the runner opens its own client)
        dsk2 = _run(tmp_path / "dask2", suite, dask=cluster.scheduler_address, workers=2)
    ref_b, ref_e = _strip_timing(serial.leaderboard), _strip_timing(serial.episodes)
    for other in (pool, dsk, dsk2):
        pd.testing.assert_frame_equal(_strip_timing(other.leaderboard), ref_b)
        pd.testing.assert_frame_equal(_strip_timing(other.episodes), ref_e)
    # the per-episode files (score records included) are identical too
    for key_dir in (tmp_path / "serial" / "results").iterdir():
        for f in key_dir.glob("*.json"):
            a = json.loads(f.read_text())
            b = json.loads((tmp_path / "pool" / "results" / key_dir.name / f.name).read_text())
            a.pop("score_time_s"), b.pop("score_time_s")
            a.pop("content_sha256"), b.pop("content_sha256")  # hashes the timing too
            assert a == b


def test_dask_missing_gives_helpful_error(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *a, **k):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ValueError, match=r"rotorfdi-bench\[dask\]"):
        _run(tmp_path / "x", dask="local")


def test_detector_error_gives_error_row_and_run_goes_on(tmp_path):
    specs = [DetectorSpec("flaky", "mean", {"fail_on_seed": 1005}),
             DetectorSpec("badfit", "badfit", {})]
    res = _run(tmp_path / "run", specs=specs, workers=2)
    eps = res.episodes
    flaky = eps[eps.detector == "flaky"]
    assert len(flaky) == 24
    bad = flaky[flaky.status == "error"]
    assert list(bad["seed"]) == [1005]
    assert "RuntimeError: boom on seed 1005" in bad["error"].iloc[0]
    board = res.leaderboard.set_index("detector")
    assert board.loc["flaky", "n_episodes"] == 23 and board.loc["flaky", "n_errors"] == 1
    assert board.loc["badfit", "n_episodes"] == 0
    assert board.loc["badfit", "n_errors"] == 24
    assert "singular matrix" in board.loc["badfit", "error"]
    # the deterministic episode error is persisted (not recomputed); the failed fit is retried
    again = _run(tmp_path / "run", specs=specs, workers=1)
    assert again.n_computed == 0 and again.n_fits == 1


def test_resume_in_process_computes_only_missing(tmp_path):
    out = tmp_path / "run"
    full = _run(out, workers=1)
    files = sorted((out / "results").rglob("*.json"))
    for f in files[::3]:
        f.unlink()
    again = _run(out, workers=2)
    assert again.n_computed == len(files[::3]) and again.n_fits == 0
    assert again.n_reused == len(files) - len(files[::3])
    pd.testing.assert_frame_equal(_strip_timing(again.leaderboard),
                                  _strip_timing(full.leaderboard))


def test_unloadable_stored_design_is_refitted(tmp_path):
    out = tmp_path / "run"
    full = _run(out, workers=1)
    for p in (out / "designs").glob("*.pkl"):
        p.write_bytes(b"not a pickle")
    for p in (out / "results").rglob("*.json"):
        p.unlink()
    again = _run(out, workers=1)
    assert again.n_fits == 2 and again.n_computed == 48
    pd.testing.assert_frame_equal(_strip_timing(again.leaderboard),
                                  _strip_timing(full.leaderboard))


def test_out_dir_of_another_suite_is_refused(tmp_path):
    _run(tmp_path / "run", workers=1)
    with pytest.raises(ValueError, match="holds a run of suite"):
        _run(tmp_path / "run", suite=make_suite(n=25), workers=1)


def _kill_child_main(out: str, n: int, sleep_s: float, workers: int) -> None:
    """Entry point of the subprocess of the kill -9 test."""
    specs = [DetectorSpec("slow", "mean", {"sleep_s": sleep_s}),
             DetectorSpec("mean-w5", "mean", {"window": 5, "margin": 1.2})]
    run_suite(make_suite(n=n), specs, out, detector_factory=fake_factory,
              source=FakeSource(), workers=workers, progress=False, episodes_per_task=2)


@pytest.mark.parametrize("workers", [1, 2])
def test_resume_after_kill_9_gives_same_leaderboard(tmp_path, workers):
    n, sleep_s = 40, 0.03
    out = tmp_path / "killed"
    code = (f"import sys; sys.path.insert(0, {str(TESTS_DIR)!r}); import test_runner; "
            f"test_runner._kill_child_main({str(out)!r}, {n}, {sleep_s}, {workers})")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            done = len(list((out / "results").rglob("*.json"))) if out.exists() else 0
            if done >= 16 or proc.poll() is not None:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its pool workers, like a crash
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "leaderboard.csv").exists()  # killed before the end
    kept = len(list((out / "results").rglob("*.json")))
    assert 16 <= kept < 2 * n
    specs = [DetectorSpec("slow", "mean", {"sleep_s": sleep_s}),
             DetectorSpec("mean-w5", "mean", {"window": 5, "margin": 1.2})]
    resumed = run_suite(make_suite(n=n), specs, out, detector_factory=fake_factory,
                        source=FakeSource(), workers=1, progress=False)
    assert resumed.n_fits == 0  # the persisted designs are reused
    assert resumed.n_reused == kept and resumed.n_computed == 2 * n - kept
    fresh = run_suite(make_suite(n=n), specs, tmp_path / "fresh",
                      detector_factory=fake_factory, source=FakeSource(), workers=1,
                      progress=False)
    pd.testing.assert_frame_equal(_strip_timing(resumed.leaderboard),
                                  _strip_timing(fresh.leaderboard))
    pd.testing.assert_frame_equal(_strip_timing(resumed.episodes),
                                  _strip_timing(fresh.episodes))
    assert not list(out.rglob("*.tmp"))  # stale temporary files cleaned


# ----------------------------------------------------------------------------------------
# real scenarios and detectors through the command line
# ----------------------------------------------------------------------------------------


#: speed_max_rad_s of a real suite whose episodes all run at speed_min_rad_s = 200 rad/s
ONE_SPEED = 200.0


def _real_suite(tmp_path, n, name="real-small", speed_max_rad_s=800.0):
    """Suite file of the real scenario: speeds drawn from 200..``speed_max_rad_s`` rad/s.

    With :data:`ONE_SPEED` every episode runs at 200 rad/s, so the residual evaluators
    normalise globally and the runner's prepared kit simulates no speed table (360
    fault-free recordings, about 4 s CPU per run); for tests of the runner's bookkeeping
    (resume, plugin import), which the speed range does not concern."""
    pytest.importorskip("rotorfdi_bench.episodes.scenario")
    pytest.importorskip("rotorfdi_bench.detectors.uio")
    p = tmp_path / f"{name}.toml"
    p.write_text(real_suite_text(name, n, speed_max_rad_s))
    return p


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "rotorfdi_bench.cli", *args],
                          capture_output=True, text=True, timeout=600, **kw)


@pytest.mark.slow
def test_real_cli_run_workers_1_and_2_identical_and_truth_mapped(tmp_path):
    """The same run with 1 and 2 workers, fits included: the fit cache off, or the second
    run would load the first one's fit (its key holds no worker count)."""
    suite_file = _real_suite(tmp_path, 8)
    outs = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        r = _cli("run", "--suite", str(suite_file), "--detectors", "uio", "--out", str(out),
                 "--workers", str(w), "--no-progress", "--format", "markdown",
                 "--no-fit-cache")
        assert r.returncode == 0, r.stderr[-3000:]
        assert "from the fit cache" not in r.stderr
        assert r.stdout.startswith("| suite | detector |")
        outs[w] = out
    b1, b2 = (pd.read_csv(outs[w] / "leaderboard.csv") for w in (1, 2))
    pd.testing.assert_frame_equal(_strip_timing(b1), _strip_timing(b2))
    e1, e2 = (pd.read_csv(outs[w] / "episodes.csv") for w in (1, 2))
    pd.testing.assert_frame_equal(_strip_timing(e1), _strip_timing(e2))
    assert (e1["status"] == "ok").all() and b1.loc[0, "n_episodes"] == 8
    # the ground truth in the table is the scenario's
    from rotorfdi_bench.episodes.assembly import make_episode
    from rotorfdi_bench.harness.suites import load_suite

    s = load_suite(suite_file)
    for _, row in e1.iterrows():
        truth = make_episode(s.build_scenario(), int(row["seed"])).truth
        assert row["fault_type"] == truth.fault_type
        if truth.is_faulty:
            assert row["onset_s"] == pytest.approx(truth.onset_s)
        else:
            assert math.isnan(row["onset_s"])
    # the leaderboard command prints the same table
    r = _cli("leaderboard", str(outs[2]), "--format", "markdown")
    assert r.returncode == 0 and "| real-small | uio |" in r.stdout


@pytest.mark.slow
def test_real_cli_resume_after_kill_9(tmp_path):
    """kill -9 of ``rotorfdi-bench run`` (and its pool) mid-run; the re-run completes it."""
    n = 30
    suite_file = _real_suite(tmp_path, n, name="real-kill", speed_max_rad_s=ONE_SPEED)
    out = tmp_path / "killed"
    args = ["run", "--suite", str(suite_file), "--detectors", "uio", "--out", str(out),
            "--workers", "2", "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "rotorfdi_bench.cli", *args],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 300
        while time.time() < deadline:
            done = len(list((out / "results").rglob("*.json"))) if out.exists() else 0
            if done >= 4 or proc.poll() is not None:
                break
            time.sleep(0.005)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    kept = len(list((out / "results").rglob("*.json")))
    assert 4 <= kept < n and not (out / "leaderboard.csv").exists()
    r = _cli(*args)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"{n - kept} computed, {kept} reused" in r.stderr
    fresh = tmp_path / "fresh"
    r = _cli("run", "--suite", str(suite_file), "--detectors", "uio", "--out", str(fresh),
             "--workers", "2", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    pd.testing.assert_frame_equal(_strip_timing(pd.read_csv(out / "leaderboard.csv")),
                                  _strip_timing(pd.read_csv(fresh / "leaderboard.csv")))
    pd.testing.assert_frame_equal(_strip_timing(pd.read_csv(out / "episodes.csv")),
                                  _strip_timing(pd.read_csv(fresh / "episodes.csv")))


def test_episode_cache_round_trip(tmp_path):
    suite_file = _real_suite(tmp_path, 2)
    from rotorfdi_bench.episodes.assembly import make_episode
    from rotorfdi_bench.harness.runner import ScenarioSource
    from rotorfdi_bench.harness.suites import load_suite

    s = load_suite(suite_file)
    src = ScenarioSource.from_suite(s, cache_dir=tmp_path / "cache")
    first = src.episodes([5000, 5001])
    files = sorted((tmp_path / "cache").rglob("*.npz"))
    assert [f.name for f in files] == ["5000.npz", "5001.npz"]
    assert files[0].parent.name == src.cache_key
    again = src.episodes([5001, 5000])  # from the cache
    # the runner's episodes use the fast truth model (ScenarioSource's default)
    direct = make_episode(s.build_scenario(), 5000, fast_truth=True)
    for rec in (again[1], first[0]):
        np.testing.assert_array_equal(rec.y, direct.y)
        np.testing.assert_array_equal(rec.truth.fault_active, direct.truth.fault_active)
        assert rec.truth.fault_type == direct.truth.fault_type
    # the exact truth model has its own cache entries: never the fast model's episodes
    exact = ScenarioSource.from_suite(s, cache_dir=tmp_path / "cache", fast_truth=False)
    assert exact.cache_key != src.cache_key and exact.kit_key != src.kit_key
    assert (exact.truth_identity, src.truth_identity) == ("exact", "fast")
    rec = exact.episodes([5000])[0]
    assert (tmp_path / "cache" / exact.cache_key / "5000.npz").is_file()
    np.testing.assert_array_equal(rec.y, make_episode(s.build_scenario(), 5000).y)
    assert not np.array_equal(rec.y, direct.y)
    peak = np.max(np.abs(rec.y))
    assert np.max(np.abs(rec.y - direct.y)) < 1e-6 * peak
    assert exact.design_kit().fast_truth is False and src.design_kit().fast_truth is True


def test_parse_detector_list():
    from rotorfdi_bench.harness.runner import parse_detector_list

    d = {"suite": {"name": "x", "version": "1", "n_test_episodes": 2,
                   "detectors": ["uio", "signal"]},
         "seeds": {"test_start": 10, "calibration": 0}, "scenario": {},
         "detectors": {"uio": {"window_s": 0.02}}}
    suite = Suite.from_dict(d)
    specs = parse_detector_list("uio, mmp,uio", ["pkg.mod:Det", "mmp"], suite)
    assert [s.name for s in specs] == ["uio", "mmp", "pkg.mod:Det"]
    assert specs[0].params == {"window_s": 0.02} and specs[1].params == {}
    assert [s.name for s in parse_detector_list(None, (), suite)] == ["uio", "signal"]
    assert [s.name for s in parse_detector_list(None, ["a.b:C"], suite)] == ["a.b:C"]
    with pytest.raises(ValueError, match="at least one"):
        parse_detector_list(" , ", (), suite)


def test_cli_run_with_unknown_detector_reports_failure(tmp_path):
    suite_file = _real_suite(tmp_path, 2)
    r = _cli("run", "--suite", str(suite_file), "--detectors", "no-such-detector",
             "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress")
    assert r.returncode == 1
    assert "unknown detector 'no-such-detector'" in r.stderr
    board = pd.read_csv(tmp_path / "o" / "leaderboard.csv")
    assert board.loc[0, "n_episodes"] == 0 and board.loc[0, "n_errors"] == 2


@pytest.mark.slow
def test_cli_plugin_detector_by_import_path(tmp_path):
    """``--detector module:Class`` with a user detector on the real scenario and design kit."""
    suite_file = _real_suite(tmp_path, 3, speed_max_rad_s=ONE_SPEED)
    env = {**os.environ, "PYTHONPATH": str(TESTS_DIR) + os.pathsep
           + os.environ.get("PYTHONPATH", "")}
    r = _cli("run", "--suite", str(suite_file), "--detector", "test_runner:MeanShiftDetector",
             "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    board = pd.read_csv(tmp_path / "o" / "leaderboard.csv")
    assert list(board["detector"]) == ["test_runner:MeanShiftDetector"]
    assert board.loc[0, "n_episodes"] == 3 and board.loc[0, "detector_class"] == (
        "test_runner.MeanShiftDetector")
    m = json.loads((tmp_path / "o" / "run.json").read_text())
    # the suite's calibration count and seed were given to the plugin
    assert m["detectors"][0]["params"]["n_calibration"] == 3
    assert m["detectors"][0]["params"]["calibration_seed"] == 1


# ----------------------------------------------------------------------------------------
# thread limits: every fit and every scoring runs with one BLAS / OpenMP thread
# ----------------------------------------------------------------------------------------
def _pool_threads() -> list[int]:
    """Thread count of every BLAS / OpenMP library loaded in this process."""
    from threadpoolctl import threadpool_info

    return [int(lib["num_threads"]) for lib in threadpool_info()]


def _thread_probe_class():
    from rotorfdi_bench.detectors.observer import ObserverDetector

    class ThreadProbeObserver(ObserverDetector):
        """The real observer; records the thread counts seen inside ``fit`` and ``score``."""

        def fit(self, kit):
            super().fit(kit)
            self.design_info_ = {**self.design_info_, "fit_threads": _pool_threads()}
            return self

        def score(self, rec):
            threads = _pool_threads()
            if not threads or max(threads) != 1:
                raise RuntimeError(f"score ran with BLAS/OpenMP threads {threads}")
            return super().score(rec)

    ThreadProbeObserver.__qualname__ = ThreadProbeObserver.__name__  # picklable by name
    return ThreadProbeObserver


try:
    ThreadProbeObserver = _thread_probe_class()
except ImportError:  # pragma: no cover - detectors not importable
    ThreadProbeObserver = None


def probe_factory(spec: DetectorSpec):
    """The probe with the spec's parameters (nested ``evaluator__*`` ones included)."""
    return ThreadProbeObserver().set_params(**spec.params)


def test_task_thread_limits_sets_one_thread_and_restores_in_the_main_thread():
    from threadpoolctl import threadpool_limits

    from rotorfdi_bench.harness.executors import task_thread_limits

    with threadpool_limits(limits=2):
        before = _pool_threads()
        if max(before) < 2:
            pytest.skip(f"BLAS cannot run 2 threads here ({before}): the check cannot fail")
        with task_thread_limits():
            assert set(_pool_threads()) == {1}
            with task_thread_limits():  # nested (a fit inside a prepared kit)
                assert set(_pool_threads()) == {1}
            assert set(_pool_threads()) == {1}
        assert _pool_threads() == before


def test_task_thread_limits_refuses_when_another_thread_holds_the_blas_limit():
    """A limit it cannot enforce is an error, never a task run with other thread counts."""
    import threading

    from threadpoolctl import threadpool_limits

    from rotorfdi_bench.harness.executors import task_thread_limits

    errors = []

    def in_worker_thread():
        try:
            with task_thread_limits():
                pass
        except RuntimeError as exc:
            errors.append(str(exc))

    with threadpool_limits(limits=2):  # the main thread now controls OpenBLAS
        if max(_pool_threads()) < 2:
            pytest.skip("BLAS cannot run 2 threads here: the check cannot fail")
        t = threading.Thread(target=in_worker_thread)
        t.start()
        t.join()
    import threadpoolctl

    if tuple(int(v) for v in threadpoolctl.__version__.split(".")[:2]) < (3, 8):
        assert errors == []  # older threadpoolctl: any thread may set the limit
    else:
        assert len(errors) == 1 and "another thread" in errors[0]


def _thread_probe_main(tmp: str) -> None:
    """Child process of the test below: the probe on every executor; prints a JSON summary."""
    import distributed

    from rotorfdi_bench.harness.rundir import RunDir
    from rotorfdi_bench.harness.suites import load_suite

    tmp_path = Path(tmp)
    suite = load_suite(tmp_path / "threads.toml")
    spec = [DetectorSpec("probe", "probe")]
    summary = {"outside": _pool_threads()}
    out = {"serial": tmp_path / "serial", "pool": tmp_path / "pool", "dask": tmp_path / "dask"}
    run_suite(suite, spec, out["serial"], workers=1, detector_factory=probe_factory,
              progress=False)
    run_suite(suite, spec, out["pool"], workers=2, detector_factory=probe_factory,
              progress=False)
    summary["after_main_thread_runs"] = _pool_threads()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            run_suite(suite, spec, out["dask"], dask=client, detector_factory=probe_factory,
                      progress=False)
    for kind, path in out.items():
        rd = RunDir(path)
        (entry,) = rd.manifest()["detectors"]
        summary[kind] = []
        for rig in suite.rigs():  # one design per rig
            meta = rd.design_meta(entry["key"], rig=rig.rig_seed)
            if "design_info" not in meta:  # the fit failed: say why
                raise AssertionError(
                    f"{kind}: no design on rig {rig.rig_seed}; leaderboard error: "
                    f"{pd.read_csv(path / 'leaderboard.csv')['error'].iloc[0]}")
            summary[kind] += meta["design_info"]["fit_threads"]
    print("SUMMARY " + json.dumps(summary))


@pytest.mark.slow
def test_fits_and_scoring_are_single_threaded_in_every_executor(tmp_path):
    """Serial, process pool and dask (processes=False): a real fit and scoring see 1 thread.

    Run in a fresh process whose BLAS / OpenMP default is 2 threads (as on any multi-core
    machine), so that a fit or scoring outside the limit would see 2.
    """
    pytest.importorskip("distributed")
    _real_suite(tmp_path, 3, name="threads")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2",
           "MKL_NUM_THREADS": "2"}
    code = (f"import sys; sys.path.insert(0, {str(TESTS_DIR)!r}); import test_runner; "
            f"test_runner._thread_probe_main({str(tmp_path)!r})")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("SUMMARY ")]
    summary = json.loads(line[len("SUMMARY "):])
    assert max(summary["outside"]) == 2, summary  # else the probe could not fail
    assert summary["after_main_thread_runs"] == summary["outside"]  # limit lifted afterwards
    boards = {}
    for kind in ("serial", "pool", "dask"):
        assert summary[kind] and set(summary[kind]) == {1}, (kind, summary[kind])
        boards[kind] = pd.read_csv(tmp_path / kind / "leaderboard.csv")
        row = boards[kind].iloc[0]
        # the probe's score() raises unless it runs with one thread: no error rows
        assert row["n_errors"] == 0 and row["n_episodes"] == 3, (kind, row["error"])
    for kind in ("pool", "dask"):
        pd.testing.assert_frame_equal(_strip_timing(boards["serial"]),
                                      _strip_timing(boards[kind]))
