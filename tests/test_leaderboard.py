"""Leaderboard tables, markdown output and the ``leaderboard`` command."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest
from test_runner import SPECS, _run, make_suite

from rotorfdi_bench.cli.main import main
from rotorfdi_bench.harness.leaderboard import (
    LEADERBOARD_COLUMNS,
    read_leaderboard,
    to_markdown,
    write_outputs,
)
from rotorfdi_bench.harness.suites import Suite
from rotorfdi_bench.harness.tables import SUMMARY_COLUMNS, header_of

REQUIRED = ("suite, suite_version, detector, params_hash, n_episodes, detection_rate, "
            "missed_rate, false_alarm_rate, false_alarms_per_hour, delay_mean_s, "
            "delay_median_s, delay_p90_s, auc, design_time_s, score_time_per_sample_s, "
            "package_version, seed").split(", ")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("lb") / "run"
    _run(out, workers=1)
    return out


def test_required_columns_are_the_contract(run_dir):
    assert list(LEADERBOARD_COLUMNS[:len(REQUIRED)]) == REQUIRED
    board = pd.read_csv(run_dir / "leaderboard.csv")
    assert set(REQUIRED) <= set(board.columns)
    assert (board["package_version"].astype(str) != "").all()
    assert ((board["missed_rate"] + board["detection_rate"]) - 1).abs().max() < 1e-9


def test_markdown_format():
    df = pd.DataFrame({"suite": ["s"], "detector": ["a|b"], "n_episodes": [3],
                       "detection_rate": [0.66666], "auc": [math.nan],
                       "delay_median_s": [0.0123456], "score_time_per_sample_s": [1.5e-7],
                       "nab_standard": [55.56]})
    md = to_markdown(df, None)
    lines = md.strip().splitlines()
    assert lines[0] == ("| suite | detector | n_episodes | detection_rate | auc | delay_median_s"
                        " | score_time_per_sample_s | nab_standard |")
    assert lines[1].count("---") == 8
    assert lines[2] == "| s | a\\|b | 3 | 0.667 | - | 0.0123 | 1.50e-07 | 55.6 |"


def test_leaderboard_command_prints_markdown(run_dir, capsys):
    assert main(["leaderboard", str(run_dir), "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0]
    assert header.startswith("| suite | detector |")
    board = pd.read_csv(run_dir / "leaderboard.csv")
    shown = [c for c in SUMMARY_COLUMNS if c in board.columns or c.startswith("rig_spread")]
    shown = [c for c in shown if c in board.columns and board[c].notna().any()
             or c.startswith("rig_spread")]
    assert [c.strip() for c in header.strip("|").split("|")] == [header_of(c) for c in shown]
    assert "delay median [ms]" in header and "delay_median_s" not in header
    assert out.count("\n| fake | mean") == 2
    assert main(["leaderboard", str(run_dir), "--format", "csv", "--all-columns"]) == 0
    csv = capsys.readouterr().out
    assert csv.splitlines()[0].split(",")[:len(REQUIRED)] == REQUIRED
    assert main(["leaderboard", str(run_dir), "--by", "speed_band"]) == 0
    assert "0-50 Hz" in capsys.readouterr().out


def test_leaderboard_text_table(run_dir, capsys):
    """The default: title, aligned readable headers, delays in ms, a legend line."""
    assert main(["leaderboard", str(run_dir)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "suite fake v1"
    board = pd.read_csv(run_dir / "leaderboard.csv")
    rule = next(i for i, ln in enumerate(lines) if set(ln) <= {"-", " "} and ln)
    rows = lines[rule + 1:rule + 1 + len(board)]
    assert [r.split()[0] for r in rows] == list(board["detector"])
    assert len({len(r) for r in lines[2:rule + 1 + len(board)]}) <= 3  # aligned columns
    head = " ".join(lines[2:rule])
    assert "[ms]" in head and "episodes" in head and "detection" in head
    # a delay in ms, exactly the CSV value in s x 1000 with one decimal
    d = board["delay_median_s"].iloc[0]
    if d == d:
        assert f"{d * 1e3:.1f}" in rows[0].split()
    assert any(ln.startswith("legend: ") for ln in lines[rule:])
    assert main(["leaderboard", str(run_dir), "--format", "json"]) == 0
    records = json.loads(capsys.readouterr().out)
    assert [r["detector"] for r in records] == list(board["detector"])
    assert records[0]["detection_rate"] == pytest.approx(board["detection_rate"].iloc[0])


def test_fault_type_breakdown_explains_counts(run_dir, capsys):
    assert main(["leaderboard", str(run_dir), "--by", "fault_type"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "fault-free" in out and "the 'none' row has the fault-free episodes alone" in out
    df = pd.read_csv(run_dir / "leaderboard_by_fault_type.csv")
    assert (df["n_episodes"] == df["n_faulty"] + df["n_fault_free"]).all()


def test_leaderboard_of_missing_dir_is_one_line_error(tmp_path, capsys):
    assert main(["leaderboard", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and len(err.strip().splitlines()) == 1


def test_recompute_rebuilds_identical_tables(run_dir):
    before = pd.read_csv(run_dir / "leaderboard.csv")
    (run_dir / "leaderboard.csv").unlink()
    (run_dir / "episodes.csv").unlink()
    board = read_leaderboard(run_dir)  # a run dir without tables is rebuilt
    assert (run_dir / "episodes.csv").is_file()
    pd.testing.assert_frame_equal(pd.read_csv(run_dir / "leaderboard.csv"), before)
    assert len(board) == 2


def test_several_dirs_in_given_order(tmp_path, capsys):
    _run(tmp_path / "a", workers=1, specs=SPECS[:1])
    _run(tmp_path / "b", suite=make_suite(n=10), workers=1, specs=SPECS[1:])
    assert main(["leaderboard", str(tmp_path / "b"), str(tmp_path / "a"), "--format",
                 "markdown"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines()[2:] if ln.startswith("|")]
    assert [r.split("|")[2].strip() for r in rows] == ["mean-w5", "mean"]
    assert main(["leaderboard", str(tmp_path / "a"), str(tmp_path / "b"), "--by",
                 "fault_type", "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    assert "| fake | mean | disc |" in out and "| fake | mean-w5 | none |" in out


def test_tree_of_runs_is_concatenated(tmp_path):
    _run(tmp_path / "runs" / "a", workers=1, specs=SPECS[:1])
    _run(tmp_path / "runs" / "b", suite=make_suite(n=10), workers=1, specs=SPECS[1:])
    board = read_leaderboard(tmp_path / "runs")
    assert sorted(board["detector"]) == ["mean", "mean-w5"]
    assert sorted(board["n_episodes"]) == [10, 24]


def test_suite_round_trips_through_manifest(run_dir):
    import json

    m = json.loads((run_dir / "run.json").read_text())
    s = Suite.from_dict(m["suite_data"])
    assert s.suite_hash == m["suite_hash"] == make_suite().suite_hash
    board, episodes = write_outputs(run_dir)
    assert len(episodes) == 48 and set(episodes["speed_band"]) <= {
        "0-50 Hz", "50-100 Hz", "100-150 Hz"}
