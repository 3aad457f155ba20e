"""Compare two run directories (or published leaderboard folders) cell by cell.

A benchmark's promise is that the same suite, seed and code give the same leaderboard on
any machine, executor, worker count or BLAS thread count.  :func:`compare_runs` checks
that promise on real output: it reads the result CSVs of two folders as text and
reports every non-timing cell that differs.  Values are compared as the exact strings
written to the CSV (no tolerance): "identical" means identical.

Timing columns (:data:`~rotorfdi_bench.harness.leaderboard.TIMING_COLUMNS`) are wall-clock
measurements and are skipped.  Files are read as plain data (``pandas.read_csv`` with
``dtype=str``); nothing in them is executed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .leaderboard import TIMING_COLUMNS

__all__ = ["CellDifference", "COMPARED_FILES", "compare_runs", "compare_csv"]

#: Result files compared by default (glob patterns, relative to the run directory).
COMPARED_FILES = ("leaderboard.csv", "leaderboard_by_*.csv", "episodes.csv")

#: Columns that identify a row, in the order used to sort and to name a row.
_KEY_COLUMNS = ("suite", "detector", "rig", "episode", "seed", "fault_type", "speed_band")


@dataclass(frozen=True)
class CellDifference:
    """One difference between two result files.

    Attributes
    ----------
    file : str
        File name relative to the run directory.
    row : str
        The row's key (``column=value`` of the key columns) or ``"-"`` for file-level
        differences (a missing file, other columns, another number of rows).
    column : str
        The differing column, or ``"-"`` for file-level differences.
    left, right : str
        The two values (``"<missing>"`` when absent).
    """

    file: str
    row: str
    column: str
    left: str
    right: str

    def __str__(self) -> str:
        return f"{self.file} [{self.row}] {self.column}: {self.left!r} != {self.right!r}"


def _read(path: Path) -> pd.DataFrame:
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    return frame.drop(columns=[c for c in TIMING_COLUMNS if c in frame.columns])


def compare_csv(left: Path, right: Path, name: str | None = None) -> list[CellDifference]:
    """Differences between two result CSV files, timing columns excluded.

    Rows are matched after sorting both files by their key columns (detector, rig,
    episode, group columns, whichever exist) and then by every remaining column, so
    that the row order written by different executors does not matter.
    """
    name = name or Path(left).name
    a, b = _read(Path(left)), _read(Path(right))
    if list(a.columns) != list(b.columns):
        return [CellDifference(name, "-", "columns", ",".join(a.columns), ",".join(b.columns))]
    if len(a) != len(b):
        return [CellDifference(name, "-", "rows", str(len(a)), str(len(b)))]
    keys = [c for c in _KEY_COLUMNS if c in a.columns]
    order = keys + [c for c in a.columns if c not in keys]
    a = a.sort_values(order, kind="stable").reset_index(drop=True)
    b = b.sort_values(order, kind="stable").reset_index(drop=True)
    diffs = []
    for column in a.columns:
        unequal = a[column] != b[column]
        for i in unequal[unequal].index:
            row = ",".join(f"{k}={a.at[i, k]}" for k in keys) or f"row {i}"
            diffs.append(CellDifference(name, row, column, a.at[i, column], b.at[i, column]))
    return diffs


def compare_runs(left: str | Path, right: str | Path,
                 files: tuple[str, ...] = COMPARED_FILES) -> list[CellDifference]:
    """Every non-timing difference between the result files of two folders.

    Parameters
    ----------
    left, right : path
        Run directories written by ``rotorfdi-bench run`` or published leaderboard
        folders (``benchmarks/leaderboard/SUITE``).
    files : tuple of str
        Glob patterns of the files to compare (default :data:`COMPARED_FILES`).  A file
        present on one side only is a difference; a pattern matching on neither side is
        not.

    Returns
    -------
    list of CellDifference
        Empty when every compared cell is identical as text.
    """
    left, right = Path(left), Path(right)
    for what, path in (("left", left), ("right", right)):
        if not path.is_dir():
            raise NotADirectoryError(f"{what} run directory {str(path)!r} is not a directory")
    diffs: list[CellDifference] = []
    for pattern in files:
        names = sorted({p.name for p in left.glob(pattern)} | {p.name for p in right.glob(pattern)})
        for name in names:
            a, b = left / name, right / name
            if not (a.is_file() and b.is_file()):
                diffs.append(CellDifference(name, "-", "file", "present" if a.is_file() else
                                            "<missing>", "present" if b.is_file() else "<missing>"))
                continue
            diffs.extend(compare_csv(a, b, name))
    return diffs
