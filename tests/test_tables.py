"""Readable table renderings: number formats, undefined cells, machine formats."""

from __future__ import annotations

import io
import json
import math

import pandas as pd
import pytest

from rotorfdi_bench.harness.tables import (
    as_float,
    cell_text,
    is_missing,
    leaderboard_text,
    render,
)


def _board() -> pd.DataFrame:
    return pd.DataFrame({
        "suite": ["s", "s"], "suite_version": ["1.2", "1.2"], "detector": ["a", "b"],
        "n_episodes": [40, 40], "detection_rate": [0.26086956, 0.0],
        "false_alarm_rate": [0.0, 0.05], "false_alarms_per_hour": [0.0, 687.5],
        "delay_median_s": [0.05225, math.nan], "auc": [0.92, 0.5],
        "detection_rate_rig_min": [0.2, 0.0], "detection_rate_rig_max": [0.3, 0.0],
        "score_time_per_sample_s": [8.16e-7, 1.5e-6], "evaluation": ["global", "speed"],
    })


def test_as_float_treats_non_numbers_as_absent():
    assert as_float("0.25") == 0.25 and as_float(3) == 3.0 and as_float(True) == 1.0
    for v in (None, "", "abc", math.nan, [1]):
        assert math.isnan(as_float(v))


def test_is_missing_keeps_text_values():
    assert is_missing(None) and is_missing(math.nan) and is_missing(" ")
    assert not is_missing("global") and not is_missing(0) and not is_missing(0.0)


def test_cell_formats_one_per_column():
    row = _board().iloc[0]
    assert cell_text(row, "detection_rate") == "0.261"
    assert cell_text(row, "false_alarm_rate") == "0.000"
    assert cell_text(row, "false_alarms_per_hour") == "0.0"  # not "0" beside "0.000"
    assert cell_text(row, "delay_median_s") == "52.2"  # ms
    assert cell_text(row, "score_time_per_sample_s") == "0.82"  # us per sample
    assert cell_text(row, "rig_spread_detection_rate") == "0.200-0.300"
    assert cell_text(_board().iloc[1], "delay_median_s") == "-"


def test_text_table_title_instead_of_a_constant_suite_column():
    text = leaderboard_text(_board(), "text")
    lines = text.splitlines()
    assert lines[0] == "suite s v1.2" and not any(ln.startswith("s ") for ln in lines[1:])
    assert "delay" in text and "[ms]" in text and "legend:" in text
    assert "n_episodes" not in text  # readable headers only


def test_machine_formats_are_the_raw_csv_columns():
    df = _board()
    csv = leaderboard_text(df, "csv")
    back = pd.read_csv(io.StringIO(csv))
    assert "rig_spread_detection_rate" not in back.columns
    assert {"detection_rate_rig_min", "detection_rate_rig_max"} <= set(back.columns)
    assert back["delay_median_s"].iloc[0] == pytest.approx(0.05225)
    records = json.loads(leaderboard_text(df, "json"))
    assert records[1]["delay_median_s"] is None and records[0]["n_episodes"] == 40
    assert list(back.columns) == [
        "suite", "suite_version", "detector", "n_episodes", "detection_rate",
        "false_alarm_rate", "false_alarms_per_hour", "delay_median_s", "auc",
        "detection_rate_rig_min", "detection_rate_rig_max", "score_time_per_sample_s"]


def test_unknown_format_is_a_clear_error():
    with pytest.raises(ValueError, match="format must be one of"):
        render(_board(), "xml")
