"""Run directories: one process per --out, suite names that stay inside.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import os
import sys

import pytest
from hostile_helpers import (
    SLEEPY,
    fake_run,
)
from test_runner import make_suite

from rotorfdi_bench.cli.main import main as cli_main
from rotorfdi_bench.harness.suites import Suite


def test_second_run_on_a_locked_out_fails_clearly(tmp_path, capsys):
    from rotorfdi_bench.harness.rundir import RunDir

    fake_run(tmp_path)
    with RunDir(tmp_path / "run").lock("run"):
        with pytest.raises(ValueError, match=r"--out .*run is in use by this process "
                                             rf"\(pid {os.getpid()} run since"):
            fake_run(tmp_path)
        assert cli_main(["leaderboard", "--recompute", str(tmp_path / "run")]) == 2
        assert "is in use by this process" in capsys.readouterr().err
    again, _ = fake_run(tmp_path)  # released
    assert again.n_reused == 4


def test_concurrent_cli_runs_on_one_out(tmp_path):
    """Two processes 0.15 s apart: one runs, the other fails with the lock message."""
    import subprocess
    import time

    from test_runner import _real_suite

    (tmp_path / "sleepy_plugin.py").write_text(SLEEPY)
    (tmp_path / "marks").mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "SLEEPY_MARKS": str(tmp_path / "marks")}
    suite = _real_suite(tmp_path, 1)
    cmd = [sys.executable, "-m", "rotorfdi_bench.cli", "run", "--suite", str(suite),
           "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"]
    first = subprocess.Popen(cmd + ["--detector", "sleepy_plugin:Sleepy"], env=env,
                             stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "o" / ".lock").exists() or not (tmp_path / "o" / ".lock").read_text():
        assert time.monotonic() < deadline and first.poll() is None
        time.sleep(0.05)
    time.sleep(0.15)
    try:
        second = subprocess.run(cmd + ["--detectors", "uio"], env=env, capture_output=True,
                                text=True, timeout=300)
        assert first.poll() is None  # the first still runs (it sleeps 120 s in score)
    finally:
        first.terminate()
        first.communicate(timeout=60)
    assert second.returncode == 2
    assert "is in use by another process" in second.stderr
    assert "Traceback" not in second.stderr


@pytest.mark.parametrize("name", ["../../../ESCAPED_RUN", "/tmp/ESCAPED_ABS", "a/b", "..",
                                  ".", "quick run", ""])
def test_suite_name_cannot_leave_the_working_directory(tmp_path, name):
    suite = make_suite()
    data = suite.to_dict()
    data["suite"]["name"] = name
    with pytest.raises(ValueError, match=r"\[suite\] name must match \[A-Za-z0-9._-\]\+"
                       if name else "non-empty"):
        Suite.from_dict(data)
