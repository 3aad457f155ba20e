"""benchmarks/sitting.py: every target judged from the benchmarks' JSON, failures recorded."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@pytest.fixture(scope="module")
def sitting():
    saved = {n: os.environ.get(n) for n in _THREAD_VARS}
    spec = importlib.util.spec_from_file_location("sitting", BENCH / "sitting.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.target_table()  # imports the benchmark scripts (they pin BLAS threads)
    assert {n: os.environ.get(n) for n in _THREAD_VARS} == saved  # restored for later tests
    return module


def _row(judged, target):
    (row,) = [r for r in judged if r["target"] == target]
    return row


def test_limits_come_from_the_benchmark_scripts(sitting):
    sys.path.insert(0, str(BENCH))
    try:
        import bench_detectors
        import bench_env
    finally:
        sys.path.remove(str(BENCH))
    rows = {r["target"]: r for r in sitting.target_table()}
    assert rows["uio score() rate"]["limit"] == bench_detectors.LINEAR_TARGET_SAMPLES_PER_S
    assert rows["oracle speed-up vs dlsim"]["limit"] == bench_detectors.LINEAR_TARGET_SPEEDUP
    assert rows["signal score() rate"]["limit"] == bench_detectors.SIGNAL_TARGET_SAMPLES_PER_S
    assert rows["RotorFDI-v0 step, median"]["limit"] == bench_env.STEP_TARGET_MS
    assert rows["PPO training rate"]["limit"] == bench_env.PPO_TARGET_STEPS_PER_S
    # every built-in linear detector has its two rows
    assert {r["target"].split()[0] for r in rows.values() if "dlsim" in r["target"]} == set(
        sitting.LINEAR_DETECTORS)


def test_targets_met_missed_missing_failed_and_not_run(sitting):
    limits = {"linear_samples_per_s": 10e6, "linear_speedup": 100.0,
              "signal_samples_per_s": 5e6, "reset_ms": 5.0, "step_ms": 0.2,
              "ppo_steps_per_s": 300.0}
    rows = sitting.target_table(limits)
    results = {
        "bench_detectors": {"detectors": {
            "uio": {"samples_per_s": 12e6, "speedup_vs_dlsim": 99.9},
            "signal": {"samples_per_s": 5e6},  # exactly at the limit: met
            "mmp": {"samples_per_s": float("nan"), "speedup_vs_dlsim": True},
        }},
        "bench_env": {"single": {"reset_ms": 4.0, "step_ms": 0.21}},  # no PPO (extra rl)
        "bench_design": {"mmp_design_s": 3.0, "mmp_verified": False},
        "bench_simulation": None,  # failed
    }
    judged = sitting.evaluate_targets(results, rows)
    assert _row(judged, "uio score() rate")["met"] is True
    assert _row(judged, "uio speed-up vs dlsim")["met"] is False
    assert _row(judged, "uio speed-up vs dlsim")["measured"] == pytest.approx(99.9)
    assert _row(judged, "signal score() rate")["met"] is True
    assert _row(judged, "RotorFDI-v0 reset, median")["met"] is True
    assert _row(judged, "RotorFDI-v0 step, median")["met"] is False
    nan = _row(judged, "mmp score() rate")
    assert nan["met"] is False and nan["measured"] is None and "not finite" in nan["note"]
    boolean = _row(judged, "mmp speed-up vs dlsim")
    assert boolean["measured"] is None and "not reported" in boolean["note"]
    missing = _row(judged, "observer score() rate")
    assert missing["met"] is False and "detectors.observer.samples_per_s" in missing["note"]
    ppo = _row(judged, "PPO training rate")
    assert ppo["met"] is False and "ppo_steps_per_s not reported" in ppo["note"]
    design = _row(judged, "MMP design, 8 sensors, cold")  # fast, but not verified
    assert design["measured"] == 3.0 and design["met"] is False
    assert "mmp_verified is not true" in design["note"]
    failed = _row(judged, "batch simulation vs lsim")
    assert failed["met"] is False and "failed" in failed["note"]
    not_run = _row(judged, "test suite, slow tests included")
    assert not_run["met"] is False and "not run" in not_run["note"]
    assert "| uio score() rate | 1.2e+07 samples/s | >= 1e+07 samples/s | yes |" in (
        sitting.markdown(judged))


def test_pytest_output_parsed_for_the_tests_target(sitting):
    text = """........ [100%]
============================= slowest 10 durations =============================
40.79s call     tests/test_docs_build.py::test_sphinx_build_has_no_warnings
0.50s setup    tests/test_a.py::test_x
37.72s call     tests/test_determinism.py::test_quick
15.37s teardown tests/test_mmp.py::test_cli
=========================== short test summary info ============================
SKIPPED [1] tests/test_env_spaces.py:125: could not import 'moviepy'
1213 passed, 3 skipped, 3 warnings in 257.03s (0:04:17)
"""
    parsed = sitting.parse_pytest_output(text)
    assert parsed["pytest_time_s"] == 257.03
    assert parsed["summary"] == "1213 passed, 3 skipped, 3 warnings"
    assert [d["test"] for d in parsed["slowest"]] == [
        "tests/test_docs_build.py::test_sphinx_build_has_no_warnings",
        "tests/test_determinism.py::test_quick", "tests/test_mmp.py::test_cli"]
    assert parsed["slowest"][2] == {"seconds": 15.37, "phase": "teardown",
                                    "test": "tests/test_mmp.py::test_cli"}
    assert sitting.parse_pytest_output("2 failed, 1211 passed in 250.0s") is None
    judged = sitting.evaluate_targets({"tests": {"wall_time_s": 239.0, **parsed}},
                                      sitting.target_table())
    assert _row(judged, "test suite, slow tests included")["met"] is True


def _run_sitting(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH / "sitting.py"), "--out", str(out),
                           "--only", "bench_simulation", *args],
                          capture_output=True, text=True, timeout=600)


def test_a_real_benchmark_and_a_failing_one(tmp_path, sitting):
    small = "--samples 2000 --batch 64 --repeat 1 --episodes 0"
    # an earlier sitting's files: the benchmark's and the verdict are replaced, another
    # benchmark's (not run now) is left alone
    (tmp_path / "ok").mkdir()
    for name in ("sitting.json", "bench_simulation.json", "bench_design.json"):
        (tmp_path / "ok" / name).write_text('{"stale": true}\n')
    proc = _run_sitting(tmp_path / "ok", "--args", f"bench_simulation={small}", "--json")
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    assert record == json.loads((tmp_path / "ok" / "sitting.json").read_text())
    bench = json.loads((tmp_path / "ok" / "bench_simulation.json").read_text())
    entry = record["benchmarks"]["bench_simulation"]
    assert entry["returncode"] == 0 and entry["error"] is None
    assert entry["command"][2:] == ["--json", *small.split()]
    single = _row(record["targets"], "single episode simulation vs lsim")
    assert single["measured"] == pytest.approx(bench["single_speedup"]) and single["measured"] > 0
    assert single["met"] == (bench["single_speedup"] >= 60.0)
    assert record["references"]["lsim_samples_per_s"] == bench["lsim_samples_per_s"]
    assert record["all_met"] is False  # the other benchmarks did not run
    for when in ("start", "end"):  # host-speed probes, all positive rates
        probes = record["host_probes"][when]
        assert set(probes) == {"dgemm_1000_gflop_per_s", "copy_64mb_gb_per_s",
                               "small_matvec_k_per_s", "python_loop_m_per_s"}
        assert all(v > 0 for v in probes.values())
    assert _row(record["targets"], "MMP design, 8 sensors, cold")["note"] == (
        "bench_design not run in this sitting")
    assert "stale" not in bench
    assert json.loads((tmp_path / "ok" / "bench_design.json").read_text()) == {"stale": True}
    # a benchmark that fails (an argument it refuses) is recorded, its targets not met, and
    # an earlier sitting's JSON of it is gone
    out = tmp_path / "bad"
    out.mkdir()
    (out / "bench_simulation.json").write_text('{"stale": true}\n')
    rec = sitting.sitting(out, only=["bench_simulation"],
                          extra_args={"bench_simulation": ["--batch", "3"]}, probes=False)
    assert rec["host_probes"] is None
    assert json.loads((out / "sitting.json").read_text()) == rec
    entry = rec["benchmarks"]["bench_simulation"]
    assert entry["returncode"] == 2 and "--batch must be >= 64" in entry["error"]
    assert "json_file" not in entry and not (out / "bench_simulation.json").exists()
    assert "--batch must be >= 64" in (out / "bench_simulation.err").read_text()
    assert "failed" in _row(rec["targets"], "batch simulation vs lsim")["note"]
    assert sorted(p.name for p in out.iterdir()) == ["bench_simulation.err", "sitting.json"]


def test_bad_options_are_refused(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCH / "sitting.py"), "--out", str(tmp_path),
                           "--only", "bench_nothing"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--only must list benchmarks among" in proc.stderr
    proc = subprocess.run([sys.executable, str(BENCH / "sitting.py"), "--out", str(tmp_path),
                           "--args", "bench_simulation"], capture_output=True, text=True)
    assert proc.returncode == 2 and 'NAME="ARGS"' in proc.stderr
    assert not any(tmp_path.iterdir())  # nothing run, nothing written
