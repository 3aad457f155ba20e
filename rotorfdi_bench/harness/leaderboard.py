"""Leaderboards: per-episode table and per-detector aggregates of a run directory.

Files written by :func:`write_outputs` (all atomically):

``episodes.csv``
    One row per (detector, test episode): :data:`EPISODE_COLUMNS` (definitions in
    :mod:`rotorfdi_bench.harness.scoring`; ``status`` is ``ok`` or ``error`` with the message
    in ``error``; ``fault_params`` the ground truth's parameters as JSON).
``leaderboard.csv``
    One row per detector: :data:`LEADERBOARD_COLUMNS`. ``n_episodes`` counts the
    episodes scored without error (``n_errors`` the others); rates and delays are
    :func:`rotorfdi_bench.harness.scoring.aggregate` over them. ``design_time_s`` is the
    wall time of ``fit(kit)`` in the runner (the shared calibration episodes are simulated
    beforehand; ``design_info_time_s`` is the detector's own
    ``design_info_["design_time_s"]`` if it reports one); ``score_time_per_sample_s``
    is the total wall time of ``score(recording)`` divided by the number of samples
    scored. ``seed`` is the first test seed of the suite (episode ``k`` has seed
    ``seed + k``). ``evaluation`` is the residual normalisation the detector's
    evaluator used (``design_info_["normalisation"]``: ``global`` or ``speed``, see
    docs/SCORING.md; empty for a detector that does not report one; with several rigs
    the distinct values of the rigs' fits joined by ``/``). ``error`` holds a fit
    failure or the first episode error.
    Several rigs (:mod:`rotorfdi_bench.harness.rigs`): the aggregates pool the episodes
    of all rigs (each scored by the detector fitted on its rig); ``n_rigs`` rigs were
    scored; ``detection_rate_rig_min`` / ``detection_rate_rig_max`` and ``auc_rig_min`` /
    ``auc_rig_max`` are the range of the per-rig detection rate and AUC;
    ``design_time_s`` / ``design_info_time_s`` are means over the rigs' fits, and
    ``threshold`` is the single rig's threshold, or the JSON list of the thresholds of
    rigs 0, 1, ... when there are several.
``leaderboard_by_speed_band.csv`` / ``leaderboard_by_fault_type.csv``
    The same aggregates per speed band (of ``speed_hz``: the speed at the onset for
    faulty episodes, the mean speed otherwise) and per fault type.
``leaderboard_by_rig.csv``
    Per detector and rig: :data:`~rotorfdi_bench.harness.rigs.RIG_TABLE_COLUMNS` (``rig``
    is the rig's ``rig_seed``), the aggregates of that rig's episodes alone.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..utils.jsonio import atomic_write_bytes
from .rigs import (
    active_rigs,
    fit_error_messages,
    per_rig_aggregates,
    rig_spread,
    rig_table_rows,
)
from .rundir import RunDir, load_manifest, load_results
from .scoring import aggregate, breakdown_by_fault_type, breakdown_by_speed_band, speed_band_label
from .scoring.isolation import ISOLATION_EPISODE_COLUMNS, aggregate_isolation, confusion_table
from .suites import Suite
from .tables import as_float

__all__ = [
    "LEADERBOARD_COLUMNS",
    "EPISODE_COLUMNS",
    "TIMING_COLUMNS",
    "MARKDOWN_COLUMNS",
    "load_manifest",
    "load_results",
    "episodes_table",
    "build_leaderboard",
    "write_outputs",
    "compute_tables",
    "table_csv_bytes",
    "read_leaderboard",
    "to_markdown",
]

#: Required leaderboard columns first (the public contract), then extras.
LEADERBOARD_COLUMNS = (
    "suite", "suite_version", "detector", "params_hash", "n_episodes", "detection_rate",
    "missed_rate", "false_alarm_rate", "false_alarms_per_hour", "delay_mean_s",
    "delay_median_s", "delay_p90_s", "auc", "design_time_s", "score_time_per_sample_s",
    "package_version", "seed",
    # extras
    "n_faulty", "n_fault_free", "n_errors", "false_alarm_rate_fault_free", "fa_rate_target",
    "delay_median_at_test_fa_s", "detection_rate_at_fa", "nab_standard", "nab_low_fp", "nab_low_fn",
    "threshold", "evaluation", "design_info_time_s", "calibration_seed",
    "n_calibration_episodes", "warmup_s", "suite_hash", "detector_class", "error",
    "n_rigs", "detection_rate_rig_min", "detection_rate_rig_max", "auc_rig_min", "auc_rig_max",
    # isolation (docs/SCORING.md "Isolation"; empty for a detection-only detector)
    "isolation_accuracy", "isolation_delay_median_s", "isolation_rate",
)

#: Per-episode table columns.
EPISODE_COLUMNS = (
    "suite", "suite_version", "detector", "params_hash", "episode", "seed", "rig", "status",
    "error",
    "fault_type", "onset_s", "magnitude", "speed_hz", "speed_band", "speed_mean_hz",
    "speed_min_hz", "speed_max_hz", "n_samples", "sample_rate_hz", "duration_s", "horizon_s",
    "first_alarm_s", "detection_time_s", "detection_delay_s", "detected", "missed",
    "false_alarm", "n_false_alarms", "healthy_duration_s", "max_score_healthy",
    "max_score_fault", "score_time_s", "fault_params", *ISOLATION_EPISODE_COLUMNS,
)

#: Columns that are wall-clock measurements (differ between otherwise identical runs).
TIMING_COLUMNS = ("design_time_s", "design_info_time_s", "score_time_per_sample_s",
                  "score_time_s")

#: Columns of the markdown table printed by ``rotorfdi-bench leaderboard``.
MARKDOWN_COLUMNS = (
    "suite", "detector", "n_episodes", "detection_rate", "false_alarm_rate",
    "false_alarms_per_hour", "delay_median_s", "delay_p90_s", "auc", "delay_median_at_test_fa_s",
    "nab_standard", "evaluation", "detection_rate_rig_min", "detection_rate_rig_max",
    "auc_rig_min", "auc_rig_max", "design_time_s", "score_time_per_sample_s",
)


def episodes_table(rows: Sequence[dict], manifest: dict, suite: Suite) -> pd.DataFrame:
    """Per-episode DataFrame with :data:`EPISODE_COLUMNS` (plus ``detector_key``)."""
    det_by_key = {d["key"]: d for d in manifest["detectors"]}
    order = {d["key"]: i for i, d in enumerate(manifest["detectors"])}
    recs = []
    for r in rows:
        d = det_by_key.get(r["detector_key"], {"label": r["detector_key"], "params_hash": ""})
        rec = {c: r.get(c, math.nan) for c in EPISODE_COLUMNS}
        rec.update(suite=suite.name, suite_version=suite.version, detector=d["label"],
                   params_hash=d["params_hash"], detector_key=r["detector_key"])
        rec["error"] = r.get("error", "") or ""
        fp = r.get("fault_params")
        rec["fault_params"] = json.dumps(fp, sort_keys=True) if fp else ""
        sp = as_float(r.get("speed_hz"))  # a missing or non-numeric speed: no band
        rec["speed_band"] = ("unknown" if math.isnan(sp)
                             else speed_band_label(sp, suite.speed_bands_hz))
        recs.append(rec)
    df = pd.DataFrame.from_records(recs, columns=list(EPISODE_COLUMNS) + ["detector_key"])
    if len(df):
        df["_o"] = df["detector_key"].map(lambda k: order.get(k, len(order)))
        df = df.sort_values(["_o", "episode"], kind="mergesort").drop(columns="_o")
        df = df.reset_index(drop=True)
    return df


def _agg_kwargs(suite: Suite) -> dict:
    return {"fa_rate_target": suite.fa_rate_target, "profiles": suite.profiles}


def _design_metas(rd: RunDir | None, key: str, suite: Suite) -> dict[int, dict]:
    """``{rig_seed: stored design meta}`` of ``key`` over the active rigs."""
    metas = {}
    if rd is not None:
        for rig in active_rigs(suite):
            meta = rd.design_meta(key, rig.rig_seed)
            if meta:
                metas[rig.rig_seed] = meta
    return metas


def _mean_of(metas: dict, name: str) -> float:
    vals = [float(m[name]) for m in metas.values() if isinstance(m.get(name), (int, float))]
    return float(np.mean(vals)) if vals else math.nan


def _threshold_cell(metas: dict, suite: Suite):
    """The single rig's threshold, or the JSON list of the rigs' thresholds (rig order)."""
    thr = [metas.get(r.rig_seed, {}).get("threshold") for r in active_rigs(suite)]
    if suite.n_rigs == 1:
        t = thr[0] if thr else None
        return t if isinstance(t, (int, float)) else (json.dumps(t) if t is not None
                                                      else math.nan)
    return json.dumps(thr) if any(t is not None for t in thr) else math.nan


def _evaluation(metas: dict) -> str:
    """The rigs' ``design_info["normalisation"]`` values (distinct, ``/``-joined)."""
    found = []
    for m in metas.values():
        v = (m.get("design_info") or {}).get("normalisation")
        if isinstance(v, str) and v not in found:
            found.append(v)
    return "/".join(found)


def _board_row(head: dict, d: dict, ok: list, errs: list, metas: dict, suite: Suite,
               pkg: str, fit_error: str | None) -> dict:
    """One leaderboard row (see the module docstring for the columns)."""
    agg = aggregate(ok, **_agg_kwargs(suite))
    per_rig = per_rig_aggregates(ok, aggregate, **_agg_kwargs(suite))
    n_samples = sum(int(r["n_samples"]) for r in ok)
    t_score = sum(float(r["score_time_s"]) for r in ok)
    missing = suite.n_test_episodes - len(ok) - len(errs)
    return {
        **head, **agg, **aggregate_isolation(ok),
        "n_episodes": len(ok),
        "n_errors": len(errs) + (max(missing, 0) if fit_error else 0),
        "design_time_s": _mean_of(metas, "design_time_s"),
        "design_info_time_s": _mean_of(metas, "design_info_time_s"),
        "score_time_per_sample_s": t_score / n_samples if n_samples else math.nan,
        "package_version": pkg,
        "seed": suite.test_seed_start,
        "threshold": _threshold_cell(metas, suite),
        "evaluation": _evaluation(metas),
        "calibration_seed": suite.calibration_seed,
        "n_calibration_episodes": suite.n_calibration_episodes,
        "warmup_s": suite.warmup_s,
        "suite_hash": suite.suite_hash,
        "detector_class": d.get("class", ""),
        "error": fit_error or (errs[0].get("error", "") if errs else ""),
        "n_rigs": len(per_rig),
        **rig_spread(per_rig),
    }


def build_leaderboard(rows: Sequence[dict], manifest: dict, suite: Suite, *, out_dir=None,
                      fit_errors: dict | None = None):
    """Leaderboard and breakdown DataFrames from per-episode result rows.

    Returns
    -------
    board, by_speed_band, by_fault_type, by_rig : DataFrames
    """
    fit_errors = fit_errors or {}
    by_key: dict[str, list] = {}
    for r in rows:
        by_key.setdefault(r["detector_key"], []).append(r)
    board, by_band, by_type, by_rig = [], [], [], []
    pkg = manifest.get("package_version", "")
    rd = RunDir(out_dir) if out_dir is not None else None
    for d in manifest["detectors"]:
        key = d["key"]
        rs = by_key.get(key, [])
        ok = [r for r in rs if r.get("status") == "ok"]
        errs = [r for r in rs if r.get("status") != "ok"]
        metas = _design_metas(rd, key, suite)
        if not rs and key not in fit_errors and not metas:
            continue  # detector of the manifest never run in this directory
        head = {"suite": suite.name, "suite_version": suite.version, "detector": d["label"],
                "params_hash": d["params_hash"]}
        board.append(_board_row(head, d, ok, errs, metas, suite, pkg, fit_errors.get(key)))
        if ok:
            for b in breakdown_by_speed_band(ok, suite.speed_bands_hz, **_agg_kwargs(suite)):
                by_band.append({**head, **b})
            for b in breakdown_by_fault_type(ok, **_agg_kwargs(suite)):
                by_type.append({**head, **b})
            per_rig = per_rig_aggregates(ok, aggregate, **_agg_kwargs(suite))
            thresholds = {seed: m.get("threshold") for seed, m in metas.items()}
            by_rig.extend(rig_table_rows(head, suite, per_rig, thresholds))
    cols = list(LEADERBOARD_COLUMNS)
    extra = sorted({k for r in board for k in r} - set(cols))
    board_df = pd.DataFrame.from_records(board, columns=cols + extra)
    return (board_df, pd.DataFrame.from_records(by_band), pd.DataFrame.from_records(by_type),
            pd.DataFrame.from_records(by_rig))


def _csv_bytes(df: pd.DataFrame) -> bytes:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.10g")
    return buf.getvalue().encode()


def write_outputs(out_dir, *, manifest: dict | None = None, suite: Suite | None = None,
                  fit_errors: dict | None = None, extra_rows: Sequence[dict] = (), log=None,
                  known_results: dict | None = None):
    """(Re)build ``episodes.csv``, ``leaderboard.csv`` and the breakdowns from the results.

    Only intact result files are read (:meth:`RunDir.valid_results`); damaged or foreign
    ones are named through ``log`` (default: stderr) and moved to ``quarantine/``.
    ``known_results``: ``{key: {episode: row}}`` the caller holds exactly as the files
    read back (:meth:`RunDir.results`): those keys are not read again.

    Returns
    -------
    board, episodes : DataFrames
    """
    rd = RunDir(out_dir, log=log)
    if manifest is None:
        manifest = rd.manifest()
    if suite is None:
        suite = Suite.from_dict(manifest["suite_data"], path=manifest.get("suite_path", ""))
    keys = [d["key"] for d in manifest["detectors"]]
    rows = rd.results(keys, known=known_results) + list(extra_rows)
    tables = compute_tables(rd, manifest, suite, rows, fit_errors)
    for name, df in tables.items():
        atomic_write_bytes(rd.table_path(name), table_csv_bytes(name, df))
    return tables["leaderboard"], tables["episodes"]


def compute_tables(rd: RunDir, manifest: dict, suite: Suite, rows: Sequence[dict],
                   fit_errors: dict | None = None) -> dict[str, pd.DataFrame]:
    """The tables of :data:`~rotorfdi_bench.harness.rundir.TABLE_FILES` from result rows.

    ``fit_errors`` None: the stored fit errors of the run directory (a detector failed on
    a rig with a stored fit error and no design). Returns ``{table name: DataFrame}``;
    ``episodes`` keeps its ``detector_key`` column (:func:`table_csv_bytes` drops it).
    """
    keys = [d["key"] for d in manifest["detectors"]]
    if fit_errors is None:
        fit_errors = fit_error_messages(
            keys, suite, lambda key, seed: (rd.design_pickle(key, seed).is_file()
                                            or rd.fit_error(key, seed) is None), rd.fit_error)
    board, by_band, by_type, by_rig = build_leaderboard(rows, manifest, suite, out_dir=rd.root,
                                                        fit_errors=fit_errors)
    episodes = episodes_table(rows, manifest, suite)
    return {"episodes": episodes, "leaderboard": board, "by_speed_band": by_band,
            "by_fault_type": by_type, "by_rig": by_rig, "confusion": confusion_table(episodes)}


def table_csv_bytes(name: str, df: pd.DataFrame) -> bytes:
    """The bytes of table file ``name`` as :func:`write_outputs` writes it."""
    if name == "episodes":
        df = df.drop(columns="detector_key")
    return _csv_bytes(df)


def read_leaderboard(path) -> pd.DataFrame:
    """Leaderboard of a run directory, a ``leaderboard*.csv`` file, or a tree of runs.

    A directory with ``leaderboard.csv`` gives that table; otherwise every
    ``leaderboard.csv`` below it (and ``*.csv`` files directly in it whose columns
    are a leaderboard) are concatenated, sorted by suite.
    """
    p = Path(path)
    if p.is_file():
        return pd.read_csv(p, keep_default_na=True)
    if not p.is_dir():
        raise ValueError(f"{path}: no such file or directory")
    rd = RunDir(p)
    if rd.table_path("leaderboard").is_file():
        return pd.read_csv(rd.table_path("leaderboard"))
    if rd.is_run():
        board, _ = write_outputs(p)
        return board
    frames = []
    for f in sorted(p.rglob("*.csv")):
        if f.name.startswith("leaderboard_by_"):
            continue
        try:
            df = pd.read_csv(f)
        except Exception:
            continue
        if {"suite", "detector", "detection_rate"} <= set(df.columns):
            frames.append(df)
    if not frames:
        raise ValueError(f"{path}: no leaderboard.csv found")
    return pd.concat(frames, ignore_index=True)


def _fmt(v, col: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if (col.endswith("_rate") or col in ("auc", "detection_rate_at_fa")
                or col.endswith(("_rig_min", "_rig_max"))):
            return f"{v:.3f}"
        if col.startswith("nab_"):
            return f"{v:.1f}"
        if col == "score_time_per_sample_s":
            return f"{v:.2e}"
        if col.endswith("_s"):
            return f"{v:.4f}" if abs(v) < 10 else f"{v:.1f}"
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def to_markdown(df: pd.DataFrame, columns: Sequence[str] | None = MARKDOWN_COLUMNS) -> str:
    """GitHub markdown table of ``df`` (``columns=None``: all), compact number formats."""
    cols = [c for c in (columns or df.columns) if c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c], c) for c in cols) + " |")
    return "\n".join(lines) + "\n"
