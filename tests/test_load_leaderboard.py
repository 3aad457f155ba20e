"""``rotorfdi_bench.load_leaderboard``: the run directory's tables as checked DataFrames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from test_runner import _run

import rotorfdi_bench
from rotorfdi_bench.harness.loading import REQUIRED_TABLE_COLUMNS, load_leaderboard
from rotorfdi_bench.harness.rundir import TABLE_FILES

PUBLISHED = Path(__file__).resolve().parents[1] / "benchmarks" / "leaderboard"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    out = tmp_path_factory.mktemp("load") / "run"
    _run(out, workers=1)
    return out


@pytest.fixture
def run_dir(pristine, tmp_path):
    """A private copy (tests below damage it)."""
    return Path(shutil.copytree(pristine, tmp_path / "run"))


def test_tables_equal_the_csv_files_and_are_verified(run_dir):
    t = load_leaderboard(run_dir)
    assert t.verified
    assert rotorfdi_bench.load_leaderboard is load_leaderboard
    for name, file in TABLE_FILES.items():
        df = getattr(t, "leaderboard" if name == "leaderboard" else name)
        assert isinstance(df, pd.DataFrame)
        if (run_dir / file).stat().st_size > 1:
            pd.testing.assert_frame_equal(df, pd.read_csv(run_dir / file))  # pandas' own reader
            assert set(REQUIRED_TABLE_COLUMNS[name]) <= set(df.columns), name
    assert list(t.leaderboard["detector"]) == ["mean", "mean-w5"]
    assert len(t.episodes) == 48 and set(t.episodes["status"]) == {"ok"}
    assert t.manifest["suite"] == "fake"
    board, by_band, by_type, by_rig = t  # tuple unpacking: leaderboard and breakdowns
    assert board is t.leaderboard and by_band is t.by_speed_band and by_rig is t.by_rig
    assert set(by_type["fault_type"]) <= set(t.episodes["fault_type"])


def test_edited_table_is_refused(run_dir):
    path = run_dir / "leaderboard.csv"
    text = path.read_text()
    board = pd.read_csv(path)
    board.loc[0, "detection_rate"] = 1.0 if board.loc[0, "detection_rate"] != 1.0 else 0.5
    board.to_csv(path, index=False, float_format="%.10g")
    assert path.read_text() != text
    with pytest.raises(ValueError, match="leaderboard.csv differs from the table rebuilt"):
        load_leaderboard(run_dir)


def test_edited_result_file_is_refused_and_left_in_place(run_dir):
    path = sorted((run_dir / "results").glob("*/000003.json"))[0]
    row = json.loads(path.read_text())
    row["detected"] = not row.get("detected")
    path.write_text(json.dumps(row))
    with pytest.raises(ValueError, match="content hash mismatch.*--recompute"):
        load_leaderboard(run_dir)
    assert path.is_file() and not (run_dir / "quarantine").exists()  # reading changes nothing


def test_deleted_result_file_is_caught_by_the_table_check(run_dir):
    sorted((run_dir / "results").glob("*/000003.json"))[0].unlink()
    with pytest.raises(ValueError, match="differs from the table rebuilt"):
        load_leaderboard(run_dir)


def test_manifest_with_another_suite_is_caught_by_the_table_check(run_dir):
    path = run_dir / "run.json"
    manifest = json.loads(path.read_text())
    manifest["suite_data"]["scoring"]["speed_bands_hz"] = [0, 75, 150]
    path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"episodes.csv differs from the table rebuilt"):
        load_leaderboard(run_dir)
    del manifest["suite_data"]
    path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"not a run manifest \(missing keys \['suite_data'\]"):
        load_leaderboard(run_dir)


def test_not_a_run_directory(tmp_path):
    with pytest.raises(ValueError, match="not a run directory"):
        load_leaderboard(tmp_path)


def test_directory_of_tables_only_is_read_unverified(run_dir):
    expected = pd.read_csv(run_dir / "leaderboard.csv")
    shutil.rmtree(run_dir / "results")
    t = load_leaderboard(run_dir)
    assert not t.verified
    pd.testing.assert_frame_equal(t.leaderboard, expected)
    board = expected.drop(columns="auc")
    board.to_csv(run_dir / "leaderboard.csv", index=False)
    with pytest.raises(ValueError, match=r"missing columns \['auc'\]"):
        load_leaderboard(run_dir)


@pytest.mark.parametrize("suite", ["quick", "paper-8sensor"])
def test_published_leaderboards_load(suite):
    t = load_leaderboard(PUBLISHED / suite)
    assert not t.verified
    assert (t.leaderboard["suite"] == suite).all()
    assert set(t.leaderboard["detector"]) <= set(t.episodes["detector"]) | set(
        t.leaderboard.loc[t.leaderboard["n_episodes"] == 0, "detector"])
    assert len(t.by_speed_band) and len(t.by_fault_type)
