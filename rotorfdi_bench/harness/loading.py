"""Reading a run directory's leaderboard and breakdowns as pandas DataFrames, checked.

:func:`load_leaderboard` is the public reader (``rotorfdi_bench.load_leaderboard``). It
trusts nothing it reads:

* ``run.json`` must be a manifest with a readable suite (``suite_data``) and detectors;
* the per-episode result files must pass the checks of
  :meth:`~rotorfdi_bench.harness.rundir.RunDir.checked_results` (format version,
  required keys, owner, ``content_sha256``);
* the tables are rebuilt from those verified results, and every table file present must
  equal the rebuilt one byte for byte (so an edited CSV is caught).

A directory without ``results/`` (the published leaderboards under
``benchmarks/leaderboard/`` keep only the tables) is read from its CSV files after a
column check, and marked ``verified=False``.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .leaderboard import LEADERBOARD_COLUMNS, compute_tables, table_csv_bytes
from .rundir import TABLE_FILES, RunDir
from .scoring.isolation import CONFUSION_COLUMNS
from .suites import Suite

__all__ = ["LeaderboardTables", "load_leaderboard", "REQUIRED_TABLE_COLUMNS"]

_AGGREGATE_COLUMNS = ("n_episodes", "detection_rate", "false_alarm_rate", "auc")

#: Columns each table file must have (the leaderboard: its public contract columns).
REQUIRED_TABLE_COLUMNS = {
    "leaderboard": LEADERBOARD_COLUMNS[:LEADERBOARD_COLUMNS.index("seed") + 1],
    "by_speed_band": ("suite", "detector", "speed_band", *_AGGREGATE_COLUMNS),
    "by_fault_type": ("suite", "detector", "fault_type", *_AGGREGATE_COLUMNS),
    "by_rig": ("suite", "detector", "rig", *_AGGREGATE_COLUMNS),
    "episodes": ("suite", "detector", "episode", "seed", "status", "fault_type", "detected"),
    "confusion": CONFUSION_COLUMNS,
}


@dataclass(frozen=True)
class LeaderboardTables:
    """The tables of one run directory (what :func:`load_leaderboard` returns).

    Attributes
    ----------
    leaderboard : DataFrame
        One row per detector (``leaderboard.csv``; columns in
        :mod:`rotorfdi_bench.harness.leaderboard`, delays in s).
    by_speed_band, by_fault_type, by_rig : DataFrame
        The same aggregates per speed band (Hz), fault type and rig.
    episodes : DataFrame
        One row per (detector, test episode) (``episodes.csv``).
    confusion : DataFrame
        Isolation confusion counts per detector (``confusion.csv``; empty without
        isolating detectors).
    manifest : dict
        ``run.json``: suite, suite version and hash, detectors, package version.
    verified : bool
        True when the tables were rebuilt from content-hashed result files; False for
        a directory that holds only the tables (read after a column check).
    """

    leaderboard: pd.DataFrame
    by_speed_band: pd.DataFrame
    by_fault_type: pd.DataFrame
    by_rig: pd.DataFrame
    episodes: pd.DataFrame
    confusion: pd.DataFrame
    manifest: dict = field(repr=False)
    verified: bool = True

    def __iter__(self):
        """``leaderboard, by_speed_band, by_fault_type, by_rig`` (tuple unpacking)."""
        return iter((self.leaderboard, self.by_speed_band, self.by_fault_type, self.by_rig))


def _suite_of(rd: RunDir, manifest: dict) -> Suite:
    """The manifest's suite (ValueError if the manifest lacks a part)."""
    missing = [k for k in ("suite_data", "suite_hash", "detectors") if k not in manifest]
    if missing:
        raise ValueError(f"{rd.manifest_path}: not a run manifest (missing keys {missing})")
    # Its suite_hash is not recomputed: it covers the defaults of the version that wrote
    # it (a later field with a default changes it); the tables rebuilt with this suite
    # must match the stored ones instead (_verified_tables).
    suite = Suite.from_dict(manifest["suite_data"], path=manifest.get("suite_path", ""))
    for d in manifest["detectors"]:
        if not (isinstance(d, dict) and {"key", "label", "params_hash"} <= set(d)):
            raise ValueError(f"{rd.manifest_path}: damaged detector entry {d!r}")
    return suite


def _frame(data: bytes) -> pd.DataFrame:
    """A table file's bytes as a DataFrame (an empty table has no columns)."""
    if not data.strip():
        return pd.DataFrame()
    return pd.read_csv(io.BytesIO(data))


def _verified_tables(rd: RunDir, manifest: dict, suite: Suite) -> dict[str, pd.DataFrame]:
    """Tables rebuilt from the checked result files; every stored table must match."""
    rows, damaged = [], []
    for d in manifest["detectors"]:
        intact, bad = rd.checked_results(d["key"])
        rows.extend(row for _, row in sorted(intact.items()))
        damaged.extend(bad)
    fix = (f"run `rotorfdi-bench leaderboard {rd.root} --recompute` to set damaged files "
           "aside and rewrite the tables from the intact results")
    if damaged:
        listing = "; ".join(f"{p}: {why}" for p, why in damaged[:5])
        more = f" (and {len(damaged) - 5} more)" if len(damaged) > 5 else ""
        raise ValueError(f"{len(damaged)} damaged result file(s) in {rd.root}: "
                         f"{listing}{more}; {fix}")
    out = {}
    for name, df in compute_tables(rd, manifest, suite, rows).items():
        data = table_csv_bytes(name, df)
        path = rd.table_path(name)
        if path.is_file() and path.read_bytes() != data:
            raise ValueError(f"{path} differs from the table rebuilt from the verified result "
                             f"files (edited, or written by another package version); {fix}")
        out[name] = _frame(data)
    return out


def _stored_tables(rd: RunDir) -> dict[str, pd.DataFrame]:
    """Tables read from their CSV files (no result files to verify them against)."""
    if not rd.table_path("leaderboard").is_file():
        raise ValueError(f"{rd.root} has neither result files nor {TABLE_FILES['leaderboard']}")
    out = {}
    for name in TABLE_FILES:
        path = rd.table_path(name)
        df = _frame(path.read_bytes()) if path.is_file() else pd.DataFrame()
        missing = [c for c in REQUIRED_TABLE_COLUMNS[name] if c not in df.columns]
        if missing and (len(df.columns) or name == "leaderboard"):  # an empty breakdown is fine
            raise ValueError(f"{path}: not a {name} table (missing columns {missing})")
        out[name] = df
    return out


def load_leaderboard(run_dir: str | os.PathLike) -> LeaderboardTables:
    """Leaderboard, breakdowns and per-episode table of a run directory, checked.

    Parameters
    ----------
    run_dir : path
        A run directory (``rotorfdi-bench run --out``), or a published leaderboard
        directory with ``run.json`` and the table files.

    Returns
    -------
    LeaderboardTables
        ``.leaderboard``, ``.by_speed_band``, ``.by_fault_type``, ``.by_rig``,
        ``.episodes`` and ``.confusion`` DataFrames (values as in the CSV files: rates
        in [0, 1], delays and times in s, speeds in Hz), the manifest and whether the
        tables were verified against content-hashed result files (module docstring).

    Raises
    ------
    ValueError
        Not a run directory; a manifest without a readable suite; a damaged
        or foreign result file; a table file that differs from the table rebuilt from
        the verified results; a table file without its required columns. Nothing in
        the directory is changed.

    Examples
    --------
    >>> tables = load_leaderboard("runs/quick")  # doctest: +SKIP
    >>> tables.leaderboard[["detector", "detection_rate", "auc"]]  # doctest: +SKIP
    """
    rd = RunDir(Path(run_dir))
    manifest = rd.manifest()
    suite = _suite_of(rd, manifest)
    if (rd.root / "results").is_dir():
        tables, verified = _verified_tables(rd, manifest, suite), True
    else:
        tables, verified = _stored_tables(rd), False
    return LeaderboardTables(tables["leaderboard"], tables["by_speed_band"],
                             tables["by_fault_type"], tables["by_rig"], tables["episodes"],
                             tables["confusion"], manifest, verified)
