"""Aggregates over episodes: rates, delays, AUC, NAB-like scores, per speed band / fault type."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .curves import delay_vs_fa_curve, non_nan_scores, roc_auc
from .episode import SCORING_PROFILES, ScoringProfile

__all__ = ["nab_score", "aggregate", "speed_band_label", "breakdown_by_speed_band",
           "breakdown_by_fault_type", "AGGREGATE_COLUMNS"]


def nab_score(detected, delays_s, n_false_alarms_total: int, n_faulty: int,
              profile: ScoringProfile) -> float:
    """Normalised NAB-like score (0 = never alarm, 100 = perfect; can be negative)."""
    if n_faulty == 0:
        return math.nan
    detected = np.asarray(detected, dtype=bool)
    delays = np.asarray(delays_s, dtype=float)
    reward = profile.tp_weight * np.power(2.0, -delays[detected] / profile.delay_half_life_s)
    raw = (reward.sum() - profile.fn_weight * (n_faulty - detected.sum())
           - profile.fp_weight * n_false_alarms_total)
    null = -profile.fn_weight * n_faulty
    perfect = profile.tp_weight * n_faulty
    return float(100.0 * (raw - null) / (perfect - null))


#: Columns produced by :func:`aggregate` (in this order).
AGGREGATE_COLUMNS = (
    "n_episodes", "n_faulty", "n_fault_free", "detection_rate", "missed_rate",
    "false_alarm_rate", "false_alarm_rate_fault_free", "false_alarms_per_hour",
    "delay_mean_s", "delay_median_s", "delay_p90_s", "auc", "fa_rate_target",
    "delay_median_at_test_fa_s", "detection_rate_at_fa",
)


def _get(ep, key):
    return ep[key] if isinstance(ep, Mapping) else getattr(ep, key)


def aggregate(episodes: Iterable, *, fa_rate_target: float = 0.05,
              profiles: Mapping[str, ScoringProfile] | None = None) -> dict:
    """Aggregate episode outcomes (definitions in the module docstring).

    Parameters
    ----------
    episodes : iterable of :class:`EpisodeScore` or mappings with the same keys
        (e.g. ``DataFrame.to_dict("records")``); ``score_records`` is optional
        (without it the label-tuned ``delay_median_at_test_fa_s`` / ``detection_rate_at_fa``
        columns are NaN).
    fa_rate_target : float
        ``alpha`` of ``delay_median_at_test_fa_s`` / ``detection_rate_at_fa``.
    profiles : dict of :class:`ScoringProfile`, optional
        Default :data:`SCORING_PROFILES`; adds a column ``nab_<name>`` each.
    """
    eps = list(episodes)
    if profiles is None:
        profiles = SCORING_PROFILES
    n = len(eps)
    is_faulty = np.array([bool(_get(e, "is_faulty")) for e in eps], dtype=bool)
    detected = np.array([bool(_get(e, "detected")) for e in eps], dtype=bool)
    false_alarm = np.array([bool(_get(e, "false_alarm")) for e in eps], dtype=bool)
    n_fa = np.array([int(_get(e, "n_false_alarms")) for e in eps], dtype=int)
    healthy_dur = np.array([float(_get(e, "healthy_duration_s")) for e in eps])
    delay = np.array([float(_get(e, "detection_delay_s")) for e in eps])
    max_h = np.array([float(_get(e, "max_score_healthy")) for e in eps])
    max_f = np.array([float(_get(e, "max_score_fault")) for e in eps])

    n_faulty = int(is_faulty.sum())
    n_free = n - n_faulty
    out: dict = {"n_episodes": n, "n_faulty": n_faulty, "n_fault_free": n_free}
    if n_faulty:
        out["detection_rate"] = float(detected[is_faulty].mean())
        out["missed_rate"] = 1.0 - out["detection_rate"]
    else:
        out["detection_rate"] = out["missed_rate"] = math.nan
    has_healthy = healthy_dur > 0
    out["false_alarm_rate"] = (float(false_alarm[has_healthy].mean()) if has_healthy.any()
                               else math.nan)
    free_h = has_healthy & ~is_faulty
    out["false_alarm_rate_fault_free"] = (float(false_alarm[free_h].mean()) if free_h.any()
                                          else math.nan)
    total_h = healthy_dur.sum()
    out["false_alarms_per_hour"] = (float(n_fa.sum() / (total_h / 3600.0)) if total_h > 0
                                    else math.nan)
    d = delay[is_faulty & detected]
    if d.size:
        out["delay_mean_s"] = float(d.mean())
        out["delay_median_s"] = float(np.median(d))
        out["delay_p90_s"] = float(np.percentile(d, 90))
    else:
        out["delay_mean_s"] = out["delay_median_s"] = out["delay_p90_s"] = math.nan
    neg = max_h[~is_faulty]
    pos = max_f[is_faulty]
    out["auc"] = roc_auc(neg, pos)
    out["fa_rate_target"] = float(fa_rate_target)
    records = []
    have_records = True
    for e, f in zip(eps, is_faulty, strict=False):
        if not f:
            continue
        try:
            r = _get(e, "score_records")
        except (KeyError, AttributeError):
            have_records = False
            break
        records.append(r if isinstance(r, (list, tuple)) else [])
    fa_pop = max_h[has_healthy]  # the false_alarm_rate population
    if have_records and n_faulty and non_nan_scores(fa_pop).size:
        _, med, rate = delay_vs_fa_curve(fa_pop, records, [fa_rate_target])
        out["delay_median_at_test_fa_s"] = float(med[0])
        out["detection_rate_at_fa"] = float(rate[0])
    else:
        out["delay_median_at_test_fa_s"] = out["detection_rate_at_fa"] = math.nan
    for name, prof in profiles.items():
        out[f"nab_{name}"] = nab_score(detected[is_faulty], delay[is_faulty],
                                       int(n_fa.sum()), n_faulty, prof)
    return out


def speed_band_label(speed_hz: float, edges_hz: Sequence[float]) -> str:
    """Label ``"lo-hi Hz"`` of the band ``[lo, hi)`` containing ``speed_hz``.

    Speeds below the first edge or at/above the last fall in open bands
    ``"<lo Hz"`` / ``">=hi Hz"``; NaN gives ``"unknown"``.
    """
    edges = [float(e) for e in edges_hz]
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
        raise ValueError(f"speed_bands_hz must be >= 2 increasing edges, got {edges_hz!r}")
    if speed_hz is None or math.isnan(speed_hz):
        return "unknown"
    if speed_hz < edges[0]:
        return f"<{edges[0]:g} Hz"
    for lo, hi in zip(edges, edges[1:], strict=False):
        if lo <= speed_hz < hi:
            return f"{lo:g}-{hi:g} Hz"
    return f">={edges[-1]:g} Hz"


def breakdown_by_speed_band(episodes: Sequence[Mapping], edges_hz: Sequence[float], *,
                            speed_key: str = "speed_hz", **kwargs) -> list[dict]:
    """:func:`aggregate` per speed band (band of each episode's ``speed_key`` in Hz).

    Returns one dict per non-empty band, in band order, with a ``speed_band`` key.
    """
    groups: dict[str, list] = {}
    order: list[str] = []
    inner = [f"{float(a):g}-{float(b):g} Hz"
             for a, b in zip(edges_hz, edges_hz[1:], strict=False)]
    labels = ([f"<{float(edges_hz[0]):g} Hz"] + inner
              + [f">={float(edges_hz[-1]):g} Hz", "unknown"])
    for e in episodes:
        lab = speed_band_label(float(_get(e, speed_key)), edges_hz)
        groups.setdefault(lab, []).append(e)
    for lab in labels:
        if lab in groups:
            order.append(lab)
    return [{"speed_band": lab, **aggregate(groups[lab], **kwargs)} for lab in order]


def breakdown_by_fault_type(episodes: Sequence[Mapping], **kwargs) -> list[dict]:
    """:func:`aggregate` per fault type.

    Each faulty type's row aggregates that type's episodes *together with all
    fault-free episodes* (so its AUC and false-alarm columns use the same
    negatives as the overall table); the ``none`` row has the fault-free ones alone.
    """
    eps = list(episodes)
    free = [e for e in eps if not bool(_get(e, "is_faulty"))]
    types = sorted({str(_get(e, "fault_type")) for e in eps if bool(_get(e, "is_faulty"))})
    rows = []
    for ft in types:
        sel = [e for e in eps if bool(_get(e, "is_faulty")) and str(_get(e, "fault_type")) == ft]
        rows.append({"fault_type": ft, **aggregate(sel + free, **kwargs)})
    if free:
        rows.append({"fault_type": "none", **aggregate(free, **kwargs)})
    return rows
