"""Isolation scoring: which class an isolating detector reports, and when it is right.

Pure functions on per-sample alarms, reported classes and labels (contract quoted in
docs/SCORING.md, section "Isolation"). Sample ``i`` is at ``t_i = i / f_s``; the
evaluated samples, the fault segment and the first true alarm are those of
:func:`rotorfdi_bench.harness.scoring.score_episode`. Classes are compared at the
location level (:func:`rotorfdi_bench.sim.faults.top_level_class`: ``"sensor_3/sensor_bias"``
counts as ``sensor_3``).

Per faulty episode (:func:`score_isolation`)
    * ``isolation_true_class``: :func:`~rotorfdi_bench.sim.faults.isolation_class` of
      the ground truth;
    * ``isolation_predicted_class``: the class reported at the *first true alarm* (the
      first evaluated alarm sample at or after the onset); ``"none"`` when missed;
    * ``isolation_correct``: predicted == true (only for a detected episode, else None);
    * ``isolation_delay_s``: ``t* - onset_s``, ``t*`` the first alarm sample of the
      fault segment from which on *every* alarm sample reports the true class (the
      first correct class that is not later revised); NaN if the last alarm sample of
      the fault segment reports another class, or if missed.

A fault-free episode has ``isolation_true_class = "none"`` and no other isolation value.

Aggregates (:func:`aggregate_isolation`, per detector over its rows with isolation output):

    * ``isolation_accuracy`` = correct / detected faulty episodes;
    * ``isolation_delay_median_s`` = median ``isolation_delay_s`` over the detected
      faulty episodes where it is finite (those finally isolated);
    * ``isolation_rate`` = detected faulty episodes finally isolated / detected ones.

    All NaN (an empty CSV cell) for a detection-only detector or without detected faults.

Confusion matrix (:func:`confusion_rows`): per detector, over its faulty episodes, the
count of each (true class, predicted class) pair; ``predicted_class = "none"`` counts
the missed faults.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping

import numpy as np

from ...sim.faults import ISOLATION_CLASSES, top_level_class

__all__ = ["ISOLATION_EPISODE_COLUMNS", "ISOLATION_AGGREGATE_COLUMNS", "CONFUSION_COLUMNS",
           "score_isolation", "aggregate_isolation", "confusion_rows", "confusion_table",
           "has_isolation"]

ISOLATION_EPISODE_COLUMNS = ("isolation_true_class", "isolation_predicted_class",
                             "isolation_correct", "isolation_delay_s")
ISOLATION_AGGREGATE_COLUMNS = ("isolation_accuracy", "isolation_delay_median_s",
                               "isolation_rate")
CONFUSION_COLUMNS = ("detector", "true_class", "predicted_class", "count")


def score_isolation(alarms, classes, sample_rate_hz: float, onset_s: float, true_class: str,
                    warmup_s: float = 0.0) -> dict:
    """Isolation outcome of one episode (module docstring).

    Parameters
    ----------
    alarms : (n,) bool array
    classes : (n,) sequence of str
        Reported class per sample (ignored where there is no alarm).
    sample_rate_hz : float
    onset_s : float
        Fault onset (s); NaN for a fault-free episode.
    true_class : str
        The episode's class, ``"none"`` if fault-free.
    warmup_s : float
    """
    alarms = np.asarray(alarms, dtype=bool)
    classes = np.asarray(classes, dtype=object)
    if classes.shape != alarms.shape:
        raise ValueError(f"classes must have the shape of alarms {alarms.shape}, got "
                         f"{classes.shape}")
    true_class = top_level_class(true_class)
    out = {"isolation_true_class": true_class, "isolation_predicted_class": None,
           "isolation_correct": None, "isolation_delay_s": math.nan}
    if true_class == "none":
        return out
    t = np.arange(alarms.size) / float(sample_rate_hz)
    fault_alarms = np.flatnonzero(alarms & (t >= warmup_s) & (t >= float(onset_s)))
    if fault_alarms.size == 0:
        out["isolation_predicted_class"] = "none"
        return out
    reported = [_class_or_unknown(c) for c in classes[fault_alarms]]
    out["isolation_predicted_class"] = reported[0]
    out["isolation_correct"] = reported[0] == true_class
    wrong = [i for i, c in enumerate(reported) if c != true_class]
    if not wrong:
        out["isolation_delay_s"] = float(t[fault_alarms[0]] - onset_s)
    elif wrong[-1] < len(reported) - 1:
        out["isolation_delay_s"] = float(t[fault_alarms[wrong[-1] + 1]] - onset_s)
    return out


def _class_or_unknown(label) -> str:
    """Top-level class of a reported label; ``"unknown"`` for an empty or foreign one."""
    try:
        cls = top_level_class(label)
    except ValueError:
        return "unknown"
    return "unknown" if cls == "none" else cls


def _get(ep, key, default=None):
    return ep.get(key, default) if isinstance(ep, Mapping) else getattr(ep, key, default)


def _float(v) -> float:
    """``float(v)``; NaN for None (a NaN stored as JSON null)."""
    return math.nan if v is None else float(v)


def has_isolation(ep) -> bool:
    """Whether an episode row carries isolation output (an isolating detector's row)."""
    return _get(ep, "isolation_true_class") not in (None, "") and not (
        isinstance(_get(ep, "isolation_true_class"), float))


def aggregate_isolation(episodes: Iterable) -> dict:
    """``isolation_accuracy``, ``isolation_delay_median_s``, ``isolation_rate`` (module doc)."""
    eps = [e for e in episodes if has_isolation(e)]
    detected = [e for e in eps if _get(e, "isolation_true_class") != "none"
                and bool(_get(e, "detected"))]
    out = dict.fromkeys(ISOLATION_AGGREGATE_COLUMNS, math.nan)
    if not detected:
        return out
    correct = [bool(_get(e, "isolation_correct")) for e in detected]
    delays = np.array([_float(_get(e, "isolation_delay_s")) for e in detected])
    finite = delays[np.isfinite(delays)]
    out["isolation_accuracy"] = float(np.mean(correct))
    out["isolation_delay_median_s"] = float(np.median(finite)) if finite.size else math.nan
    out["isolation_rate"] = float(finite.size / len(detected))
    return out


def confusion_rows(detector: str, episodes: Iterable) -> list[dict]:
    """Rows ``(detector, true_class, predicted_class, count)`` over the faulty episodes
    with isolation output, in :data:`ISOLATION_CLASSES` order (then ``none``, ``unknown``)."""
    pairs = Counter()
    for e in episodes:
        if not has_isolation(e) or _get(e, "isolation_true_class") == "none":
            continue
        pairs[(_get(e, "isolation_true_class"), _get(e, "isolation_predicted_class"))] += 1
    rank = {c: i for i, c in enumerate((*ISOLATION_CLASSES, "none", "unknown"))}
    keys = sorted(pairs, key=lambda k: (rank.get(k[0], 99), rank.get(k[1], 99), k))
    return [{"detector": detector, "true_class": tc, "predicted_class": pc,
             "count": int(pairs[(tc, pc)])} for tc, pc in keys]


def confusion_table(episodes):
    """``confusion.csv`` as a DataFrame (:data:`CONFUSION_COLUMNS`) from the per-episode
    table (``status == "ok"`` rows; one block of :func:`confusion_rows` per detector, in
    table order)."""
    import pandas as pd

    rows = []
    if len(episodes):
        ok = episodes[episodes["status"] == "ok"]
        for det in dict.fromkeys(ok["detector"]):
            rows.extend(confusion_rows(det, ok[ok["detector"] == det].to_dict("records")))
    return pd.DataFrame.from_records(rows, columns=list(CONFUSION_COLUMNS))
