"""Input validation: one line naming parameter, value and range; exit code 2.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import os

import pytest
from hostile_helpers import (
    suite_toml,
)
from test_runner import make_suite

from rotorfdi_bench.cli.main import main as cli_main
from rotorfdi_bench.harness.suites import Suite


@pytest.mark.parametrize("key,value,message", [
    ("speed_max_rad_s", 1200.0, r"speed_max_rad_s must be a finite number <= 1000 rad/s, "
                                r"got 1200"),
    ("speed_min_rad_s", 1500.0, r"speed_max_rad_s must be a finite number >= speed_min_rad_s"),
    ("fault_weights", [float("nan")], r"fault_weights must be >= 0 with a positive sum"),
    ("duration_s", 1e9, r"duration_s must lie in \(0, 3600\] s, got 1000000000"),
    ("duration_s", float("inf"), r"duration_s must lie in \(0, 3600\] s, got inf"),
])
def test_scenario_bounds(quick_scenario_dict, key, value, message):
    from rotorfdi_bench.episodes.scenario import Scenario

    with pytest.raises(ValueError, match=message):
        Scenario.from_dict({**quick_scenario_dict, key: value})


@pytest.mark.parametrize("table,key,value,message", [
    ("scoring", "warmup_s", float("inf"), r"warmup_s must be a finite number >= 0 s, got inf"),
    ("scoring", "warmup_s", "0.1", r"warmup_s must be a finite number >= 0 s, got '0.1'"),
    ("scoring", "fa_rate_target", [0.1], r"fa_rate_target must lie in \[0, 1\], got \[0.1\]"),
    ("scoring", "speed_bands_hz", "0,50", "speed_bands_hz must be a list of numbers"),
    ("scoring", "speed_bands_hz", [0, "50"], "speed_bands_hz entries must be a finite number"),
    ("scoring", "n_examples", 2.5, r"n_examples must be an integer >= 0, got 2.5"),
    ("scoring", "profiles", 3, "profiles must be a table"),
    ("scoring", "profiles", {"standard": {"fp_weight": "high"}},
     r"\[scoring.profiles.standard\] fp_weight must be a finite number >= 0, got 'high'"),
    ("suite", "n_test_episodes", 10**12, r"n_test_episodes must be an integer in \[1, 1000000\]"),
    ("suite", "n_calibration_episodes", 10**9,
     r"n_calibration_episodes must be an integer in \[0, 100000\]"),
])
def test_suite_types_and_bounds(table, key, value, message):
    data = make_suite().to_dict()
    data[table][key] = value
    with pytest.raises(ValueError, match=message):
        Suite.from_dict(data)


def test_warmup_not_shorter_than_the_episode_is_refused(tmp_path, capsys):
    suite = tmp_path / "w.toml"
    suite.write_text(suite_toml('["uio"]', "[scoring]\nwarmup_s = 0.6\n"))
    rc = cli_main(["run", "--suite", str(suite), "--out", str(tmp_path / "o"), "--workers",
                   "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "warmup_s must lie in [0, duration_s) = [0, 0.6) s" in err
    assert len(err.strip().splitlines()) == 1


def _argparse_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as info:
        cli_main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_out_pointing_at_a_file_or_unwritable_place(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    err = _argparse_error(["run", "--suite", "quick", "--out", str(f)], capsys)
    assert f"argument --out: directory '{f}' is an existing file" in err
    err = _argparse_error(["run", "--suite", "quick", "--out", str(f / "sub")], capsys)
    assert f"'{f}' is a file, not a directory" in err
    err = _argparse_error(["report", str(tmp_path), "--out", str(f)], capsys)
    assert "argument --out" in err
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        err = _argparse_error(["run", "--suite", "quick", "--out", str(ro / "x")], capsys)
        assert "is not writable" in err


@pytest.mark.parametrize("value,message", [
    (".", "is a directory; give a file name ending in .png"),
    ("diagram", "must end in .png"),
])
def test_campbell_must_be_a_png_file(tmp_path, monkeypatch, capsys, value, message):
    monkeypatch.chdir(tmp_path)
    err = _argparse_error(["model", "--campbell", value], capsys)
    assert f"argument --campbell: '{value}' {message}" in err
    assert not list(tmp_path.glob("*.png"))


def test_campbell_into_a_missing_directory_is_created(tmp_path, capsys):
    target = tmp_path / "new" / "c.png"
    assert cli_main(["model", "--campbell", str(target)]) == 0
    assert target.is_file() and f"written to {target}" in capsys.readouterr().out


def test_os_errors_are_one_line_and_bugs_keep_their_traceback(tmp_path, monkeypatch, capsys):
    import rotorfdi_bench.cli.bench as bench

    def denied(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x"))

    monkeypatch.setattr(bench, "_cmd_report", denied)
    assert cli_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rotorfdi-bench report: error: [Errno 13] Permission denied")

    def bug(args):
        raise TypeError("a real bug")

    monkeypatch.setattr(bench, "_cmd_report", bug)
    with pytest.raises(TypeError, match="a real bug"):
        cli_main(["report", str(tmp_path)])
