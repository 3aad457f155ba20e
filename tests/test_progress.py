"""Progress display of a run: episodes counted per detector, plain lines off a terminal."""

from __future__ import annotations

import io
import time

import pytest
from test_runner import SPECS, _run

from rotorfdi_bench.harness.progress import RunProgress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_off_a_terminal_are_periodic_and_per_detector():
    stream = io.StringIO()
    p = RunProgress(stream=stream, interval_s=0.05)
    assert not p.tty
    with p.scoring({"uio": 3, "mmp": 2}) as phase:
        phase.done("uio")
        time.sleep(0.2)  # a few periods: status lines while nothing finishes
        phase.done("uio")
        phase.done("mmp", error=True)
    text = stream.getvalue()
    assert "\r" not in text  # no carriage-return pile-up in a log file
    lines = text.splitlines()
    assert len(lines) >= 3 and all(ln.startswith("scoring: ") for ln in lines)
    assert "scoring: 1/5 episodes done" in lines[0] and "uio 1/3, mmp 0/2" in lines[0]
    assert lines[-1].endswith("(finished)")
    assert "3/5 episodes done" in lines[-1] and "1 error(s)" in lines[-1]


def test_design_phase_names_what_it_waits_for():
    stream = io.StringIO()
    p = RunProgress(stream=stream, interval_s=0.05)
    with p.design(["uio (rig 0)", "mmp (rig 0)"]) as phase:
        phase.done("uio (rig 0)")
        time.sleep(0.15)  # a long design: lines keep coming
    lines = stream.getvalue().splitlines()
    assert len(lines) >= 2
    assert "design: 1/2 designs done" in lines[0] and "waiting for mmp (rig 0)" in lines[0]


def test_terminal_bars_one_per_detector_counting_its_episodes():
    stream = _Tty()
    p = RunProgress(stream=stream)
    assert p.tty
    with p.scoring({"uio": 40, "observer": 40}) as phase:
        for _ in range(40):
            phase.done("uio")
        phase.done("observer")
    text = stream.getvalue()
    assert "40/40" in text and "1/40" in text and "/80" not in text  # not one pooled bar
    assert "uio" in text and "observer" in text


def test_disabled_prints_nothing():
    stream = io.StringIO()
    p = RunProgress(enabled=False, stream=stream)
    with p.design(["a"]) as d, p.scoring({"a": 1}) as s:
        d.done("a")
        s.done("a")
    assert stream.getvalue() == ""
    with pytest.raises(ValueError, match="interval_s"):
        RunProgress(interval_s=0)


def test_run_suite_progress_counts_episodes_per_detector(tmp_path, capsys):
    _run(tmp_path / "run", workers=1, progress=True)
    err = capsys.readouterr().err
    final = [ln for ln in err.splitlines() if ln.startswith("scoring:")][-1]
    n = 24  # episodes of the fake suite, for each of the two detectors
    assert f"{2 * n}/{2 * n} episodes done" in final
    assert all(f"{s.label} {n}/{n}" in final for s in SPECS)
    assert "design: 2/2 designs done" in err
