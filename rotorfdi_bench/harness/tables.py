"""Readable renderings of the result tables: terminal text, markdown, CSV and JSON.

The CSV files of a run directory stay the source of truth (SI units, the column names of
:mod:`rotorfdi_bench.harness.leaderboard`). This module only *presents* them:

``text``
    An aligned plain-text table for the terminal: readable headers with units (wrapped on
    up to three lines), delays in ms, one number format per column, ``-`` for an
    undefined value, and a short legend of the columns shown.
``markdown``
    The same headers and numbers as a GitHub table (README, LEADERBOARD.md).
``csv`` / ``json``
    For machines: the raw column names and SI values of the CSV files (JSON: a list of
    one object per row, undefined values as ``null``).

:data:`COLUMNS` holds the header, unit scaling, number format and legend of every column
that has one; other columns are shown under their CSV name. The virtual columns
:data:`RIG_SPREAD_DETECTION` and :data:`RIG_SPREAD_AUC` show the per-rig range
``min-max`` of the detection rate and the AUC in one cell.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "Column",
    "COLUMNS",
    "FORMATS",
    "RIG_SPREAD_DETECTION",
    "RIG_SPREAD_AUC",
    "SUMMARY_COLUMNS",
    "breakdown_columns",
    "is_missing",
    "cell_text",
    "header_of",
    "legend",
    "render",
    "BREAKDOWNS",
    "BREAKDOWN_NOTES",
    "as_float",
    "table_title",
    "leaderboard_text",
]

#: Output formats of :func:`render`.
FORMATS = ("text", "markdown", "csv", "json")

#: Virtual column: per-rig range of the detection rate (``detection_rate_rig_min/max``).
RIG_SPREAD_DETECTION = "rig_spread_detection_rate"
#: Virtual column: per-rig range of the AUC (``auc_rig_min/max``).
RIG_SPREAD_AUC = "rig_spread_auc"
_SPREADS = {RIG_SPREAD_DETECTION: ("detection_rate_rig_min", "detection_rate_rig_max"),
            RIG_SPREAD_AUC: ("auc_rig_min", "auc_rig_max")}


@dataclass(frozen=True)
class Column:
    """How one column is shown.

    Attributes
    ----------
    header : str
        Readable header with its unit in brackets (``"delay median [ms]"``).
    kind : str
        Number format: ``rate`` (fraction, 3 decimals), ``count`` (integer), ``ms``
        (seconds shown as milliseconds, 1 decimal), ``s`` (seconds, 2 significant
        decimals below 10 s), ``per_hour`` (1 decimal), ``score`` (1 decimal), ``us``
        (seconds shown as microseconds, 2 decimals) or ``text``.
    legend : str
        Short explanation for the legend line (empty: none).
    """

    header: str
    kind: str = "text"
    legend: str = ""


COLUMNS: dict[str, Column] = {
    "suite": Column("suite"),
    "suite_version": Column("version"),
    "detector": Column("detector"),
    "speed_band": Column("speed band", legend=""),
    "fault_type": Column("fault type"),
    "rig": Column("rig", legend="rig: rig_seed"),
    "n_episodes": Column("episodes", "count", ""),
    "n_faulty": Column("faulty", "count"),
    "n_fault_free": Column("fault-free", "count"),
    "n_errors": Column("errors", "count"),
    "detection_rate": Column("detection rate", "rate",
                             "rates = fractions of episodes"),
    "missed_rate": Column("missed rate", "rate"),
    "false_alarm_rate": Column("false-alarm rate", "rate",
                               "false alarm = alarm before the onset or without fault"),
    "false_alarm_rate_fault_free": Column("false-alarm rate fault-free", "rate"),
    "false_alarms_per_hour": Column("false alarms per hour", "per_hour",
                                    "per hour of healthy operation"),
    "delay_mean_s": Column("delay mean [ms]", "ms"),
    "delay_median_s": Column("delay median [ms]", "ms",
                             "delay = first alarm - onset"),
    "delay_p90_s": Column("delay p90 [ms]", "ms"),
    "auc": Column("ROC AUC", "rate", ""),
    "delay_median_at_test_fa_s": Column(
        "delay at FA target [ms]", "ms",
        "at FA target = threshold re-set on the test labels (reference only)"),
    "detection_rate_at_fa": Column("detection rate at FA target", "rate"),
    "fa_rate_target": Column("FA target", "rate"),
    "nab_standard": Column("NAB score", "score", "NAB 0-100"),
    "nab_low_fp": Column("NAB low FP", "score"),
    "nab_low_fn": Column("NAB low FN", "score"),
    "evaluation": Column("evaluation", legend="evaluation = residual normalisation"),
    RIG_SPREAD_DETECTION: Column("detection rate rig range",
                                 legend="rig range = min-max over the rigs"),
    RIG_SPREAD_AUC: Column("AUC rig range"),
    "detection_rate_rig_min": Column("detection rate rig min", "rate"),
    "detection_rate_rig_max": Column("detection rate rig max", "rate"),
    "auc_rig_min": Column("AUC rig min", "rate"),
    "auc_rig_max": Column("AUC rig max", "rate"),
    "n_rigs": Column("rigs", "count"),
    "threshold": Column("threshold"),
    "design_time_s": Column("design time [s]", "s"),
    "design_info_time_s": Column("design time (detector) [s]", "s"),
    "score_time_per_sample_s": Column("score time [us/sample]", "us"),
    "isolation_accuracy": Column("isolation accuracy", "rate",
                                 "isolation accuracy = detected faults named correctly"),
    "isolation_delay_median_s": Column("isolation delay median [ms]", "ms"),
}

#: Summary columns of the terminal / markdown leaderboard.
SUMMARY_COLUMNS = (
    "suite", "detector", "n_episodes", "detection_rate", "false_alarm_rate",
    "false_alarms_per_hour", "delay_median_s", "delay_p90_s", "auc",
    "delay_median_at_test_fa_s", "nab_standard", "isolation_accuracy",
    "isolation_delay_median_s", RIG_SPREAD_DETECTION, RIG_SPREAD_AUC,
    "design_time_s", "score_time_per_sample_s",
)


def breakdown_columns(by: str) -> tuple[str, ...]:
    """Summary columns of a ``leaderboard_by_<by>.csv`` table."""
    return ("suite", "detector", by, "n_episodes", "n_faulty", "n_fault_free",
            "detection_rate", "false_alarm_rate", "delay_median_s", "delay_p90_s", "auc",
            "isolation_accuracy") + (("threshold",) if by == "rig" else ())


def is_missing(v) -> bool:
    """True for None, NaN and empty text: an undefined cell (shown as ``-``).

    Anything else, including text that is not a number, is a value.
    """
    if v is None or (isinstance(v, str) and not v.strip()):
        return True
    try:
        return math.isnan(v)
    except TypeError:
        return False


def header_of(col: str) -> str:
    """Readable header of ``col`` (its CSV name when it has none)."""
    return COLUMNS[col].header if col in COLUMNS else col


def _number(v, kind: str) -> str:
    v = float(v)
    if kind == "count":
        return str(int(round(v))) if float(v).is_integer() else f"{v:g}"
    if kind == "rate":
        return f"{v:.3f}"
    if kind == "ms":
        return f"{v * 1e3:.1f}"
    if kind == "us":
        return f"{v * 1e6:.2f}"
    if kind in ("per_hour", "score"):
        return f"{v:.1f}"
    if kind == "s":
        return f"{v:.2f}" if abs(v) < 10 else f"{v:.1f}"
    return f"{v:.4g}"


def cell_text(row: pd.Series | dict, col: str) -> str:
    """Text of one cell of ``row`` (virtual rig-spread columns included)."""
    if col in _SPREADS:
        lo, hi = (row.get(c) for c in _SPREADS[col])
        if is_missing(lo) or is_missing(hi):
            return "-"
        return f"{float(lo):.3f}-{float(hi):.3f}"
    v = row.get(col)
    if is_missing(v):
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    kind = COLUMNS[col].kind if col in COLUMNS else "text"
    if isinstance(v, (int, float, np.integer, np.floating)):
        return _number(v, kind if kind != "text" else "")
    return str(v)


def _present(df: pd.DataFrame, columns: Sequence[str] | None) -> list[str]:
    """Columns of ``columns`` (None: all) that ``df`` has (a spread needs both ends);
    a column with only undefined values is left out of a summary."""
    if columns is None:
        return list(df.columns)
    out = []
    for c in columns:
        needed = _SPREADS.get(c, (c,))
        if all(n in df.columns for n in needed) and not all(
                df[n].map(is_missing).all() for n in needed):
            out.append(c)
    return out


def legend(columns: Sequence[str], width: int = 100) -> str:
    """The legend of ``columns``: ``legend: a; b; ...`` wrapped to ``width`` characters."""
    parts = [COLUMNS[c].legend for c in columns if c in COLUMNS and COLUMNS[c].legend]
    parts.append("- = undefined")
    return textwrap.fill("legend: " + "; ".join(parts), width=width,
                         subsequent_indent="  ")


def _wrap_header(header: str, data_width: int) -> list[str]:
    """``header`` on at most two lines, as narrow as the data allows."""
    width = max([data_width] + [len(w) for w in header.split()])
    while True:
        lines = textwrap.wrap(header, width=width, break_long_words=False,
                              break_on_hyphens=False) or [""]
        if len(lines) <= 2:
            return lines
        width += 1


def _text_table(df: pd.DataFrame, cols: list[str]) -> list[str]:
    cells = [[cell_text(r, c) for c in cols] for _, r in df.iterrows()]
    numeric = [c in _SPREADS or (c in COLUMNS and COLUMNS[c].kind != "text") for c in cols]
    heads = []
    for j, c in enumerate(cols):
        heads.append(_wrap_header(header_of(c), max([len(row[j]) for row in cells] + [1])))
    widths = [max([len(row[j]) for row in cells] + [len(h) for h in heads[j]])
              for j in range(len(cols))]
    n_head = max(len(h) for h in heads)
    lines = []
    for i in range(n_head):
        lines.append("  ".join(((h[i] if i < len(h) else "").rjust(w) if num else
                                (h[i] if i < len(h) else "").ljust(w))
                               for h, w, num in zip(heads, widths, numeric, strict=True)))
    lines.append("  ".join("-" * w for w in widths))
    for row in cells:
        lines.append("  ".join(v.rjust(w) if num else v.ljust(w)
                               for v, w, num in zip(row, widths, numeric, strict=True)))
    return [ln.rstrip() for ln in lines]


def _markdown_table(df: pd.DataFrame, cols: list[str]) -> list[str]:
    lines = ["| " + " | ".join(header_of(c) for c in cols) + " |",
             "| " + " | ".join("---" for _ in cols) + " |"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(cell_text(r, c).replace("|", "\\|") for c in cols)
                     + " |")
    return lines


def _json_value(v):
    if is_missing(v):
        return None
    if isinstance(v, (np.integer, np.floating, np.bool_)):
        return v.item()
    return v


def render(df: pd.DataFrame, fmt: str = "text", columns: Sequence[str] | None = None, *,
           title: str = "", notes: Sequence[str] = (), show_legend: bool = True) -> str:
    """``df`` as text in format ``fmt`` (:data:`FORMATS`).

    Parameters
    ----------
    df : DataFrame
        A leaderboard or breakdown table (CSV column names, SI units).
    fmt : {"text", "markdown", "csv", "json"}
    columns : sequence of str, optional
        Columns to show, in order (None: all columns of ``df``); columns ``df`` lacks or
        that are undefined in every row are skipped. ``csv`` and ``json`` expand a
        virtual rig-spread column into its two CSV columns.
    title, notes : str
        ``text`` and ``markdown`` only: a title line above, note lines below the table.
    show_legend : bool
        ``text`` and ``markdown`` only: a legend line of the columns shown.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    cols = _present(df, columns)
    if fmt in ("csv", "json"):
        raw = []
        for c in cols:
            for n in _SPREADS.get(c, (c,)):
                if n not in raw:
                    raw.append(n)
        if fmt == "csv":
            return df.to_csv(index=False, columns=raw)
        records = [{c: _json_value(r[c]) for c in raw} for _, r in df.iterrows()]
        return json.dumps(records, indent=2) + "\n"
    body = _text_table(df, cols) if fmt == "text" else _markdown_table(df, cols)
    lines = ([title, ""] if title else []) + body
    tail = [textwrap.fill(n, width=100) for n in notes] + ([legend(cols)] if show_legend
                                                             else [])
    if tail:
        lines.append("")
        lines.extend(tail)
    return "\n".join(lines) + "\n"


#: Breakdown tables of a run directory (``leaderboard_by_<name>.csv``).
BREAKDOWNS = ("speed_band", "fault_type", "rig")

#: Note under a breakdown table: what the rows count.
BREAKDOWN_NOTES = {
    "fault_type": "episodes = faulty + fault-free: each fault-type row scores that type's "
                  "faulty episodes together with all fault-free episodes (the negatives of "
                  "its false-alarm rate and AUC); the 'none' row has the fault-free "
                  "episodes alone.",
    "speed_band": "episodes per band: faulty ones by the speed at their onset, fault-free "
                  "ones by their mean speed.",
    "rig": "per rig: its episodes, scored by the detector fitted and calibrated on that rig.",
}


def as_float(v) -> float:
    """``v`` as a float, NaN when it is missing or not a number (None, '', 'abc', NaN).

    The one reading of an optional numeric cell (an onset time, a speed) in the
    leaderboard and the report: a value that is not a number is treated as absent.
    """
    if isinstance(v, (bool, np.bool_)):
        return float(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def table_title(df: pd.DataFrame) -> str:
    """``suite NAME vX`` when ``df`` holds one suite's rows (else empty)."""
    if "suite" not in df.columns or df["suite"].nunique() != 1:
        return ""
    title = f"suite {df['suite'].iloc[0]}"
    if "suite_version" in df.columns and df["suite_version"].nunique() == 1:
        title += f" v{df['suite_version'].iloc[0]}"
    return title


def leaderboard_text(df: pd.DataFrame, fmt: str = "text", by: str | None = None,
                     all_columns: bool = False) -> str:
    """A leaderboard (``by=None``) or breakdown table as printed by the command line.

    ``text``: a one-suite table gets the suite as its title instead of a column, and
    several suites get a ``version`` column; a breakdown gets the note of what its rows
    count (:data:`BREAKDOWN_NOTES`).
    """
    if all_columns:
        cols = None
    else:
        cols = list(breakdown_columns(by) if by else SUMMARY_COLUMNS)
    title = table_title(df) if fmt in ("text", "markdown") else ""
    if cols is not None:
        if title and fmt == "text":
            cols.remove("suite")
        elif not title and "suite_version" in df.columns:
            cols.insert(cols.index("suite") + 1, "suite_version")
    notes = [BREAKDOWN_NOTES[by]] if by in BREAKDOWN_NOTES else []
    return render(df, fmt, cols, title=title if fmt == "text" else "", notes=notes)
