"""``compare_runs`` / ``rotorfdi-bench compare``: identical means every non-timing cell."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rotorfdi_bench.cli.main import main
from rotorfdi_bench.harness.compare import compare_runs

PUBLISHED = Path(__file__).resolve().parents[1] / "benchmarks" / "leaderboard" / "quick"


@pytest.fixture()
def two_copies(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        for f in PUBLISHED.glob("*.csv"):
            shutil.copy(f, d / f.name)
    return a, b


def _edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, count))


def test_copies_are_identical_and_row_order_does_not_matter(two_copies):
    a, b = two_copies
    lines = (b / "episodes.csv").read_text().splitlines()
    (b / "episodes.csv").write_text("\n".join([lines[0]] + lines[1:][::-1]) + "\n")
    assert compare_runs(a, b) == []
    assert main(["compare", str(a), str(b)]) == 0


def test_timing_columns_are_skipped(two_copies):
    import pandas as pd

    a, b = two_copies
    board = pd.read_csv(b / "leaderboard.csv", dtype=str, keep_default_na=False)
    board["design_time_s"] = "123.0"
    board["score_time_per_sample_s"] = "9.0"
    board.to_csv(b / "leaderboard.csv", index=False)
    assert compare_runs(a, b) == []


def test_a_changed_cell_is_found_and_named(two_copies, capsys):
    import pandas as pd

    a, b = two_copies
    board = pd.read_csv(b / "leaderboard.csv", dtype=str, keep_default_na=False)
    old = board.loc[0, "threshold"]
    board.loc[0, "threshold"] = old + "1"  # one more digit: a 1e-10 change is a difference
    board.to_csv(b / "leaderboard.csv", index=False)
    diffs = compare_runs(a, b)
    assert len(diffs) == 1
    d = diffs[0]
    assert (d.file, d.column, d.left, d.right) == ("leaderboard.csv", "threshold", old, old + "1")
    assert f"detector={board.loc[0, 'detector']}" in d.row
    assert main(["compare", str(a), str(b)]) == 1
    assert "threshold" in capsys.readouterr().out


def test_missing_file_and_other_row_count_are_differences(two_copies):
    a, b = two_copies
    (b / "leaderboard_by_speed_band.csv").unlink()
    lines = (b / "episodes.csv").read_text().splitlines()
    (b / "episodes.csv").write_text("\n".join(lines[:-1]) + "\n")
    found = {(d.file, d.column) for d in compare_runs(a, b)}
    assert found == {("leaderboard_by_speed_band.csv", "file"), ("episodes.csv", "rows")}


def test_bad_input_names_the_parameter(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "nope"), str(tmp_path)]) == 2
    assert "left run directory" in capsys.readouterr().err
