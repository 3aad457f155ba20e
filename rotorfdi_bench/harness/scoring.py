"""Benchmark scoring: pure functions on alarm sequences, scores and labels.

The definitions here are the benchmark's contract; ``docs/SCORING.md`` quotes
them with examples. Times are in s from the episode start, sample ``i`` is at
``t_i = i / f_s`` (``f_s`` the sample rate in Hz), the horizon is
``T = n / f_s``.

Per episode (:func:`score_episode`)
-----------------------------------
* Only samples with ``t_i >= warmup_s`` are evaluated (the *evaluated* samples);
  alarms and scores during the warm-up are ignored (observer start transients
  are an artefact of cutting episodes, not of the monitored machine).
* The *healthy segment* is the evaluated samples with ``t_i < onset_s``
  (all evaluated samples of a fault-free episode); its length is
  ``healthy_duration_s`` = number of its samples / ``f_s``.
* The *fault segment* is the evaluated samples with ``t_i >= onset_s``.
* ``first_alarm_s``: time of the first evaluated sample with an alarm (NaN if none).
* ``false_alarm``: True when any sample of the healthy segment has an alarm
  (an alarm before the onset, or any alarm in a fault-free episode).
  ``n_false_alarms`` counts alarm *events* in the healthy segment: maximal runs
  of consecutive alarm samples (rising edges; a run already on at the segment
  start counts once).
* ``detection_time_s``: time of the first fault-segment sample with an alarm;
  ``detection_delay_s = detection_time_s - onset_s`` (NaN if none). An alarm
  that is on before the onset and stays on counts as a detection at the onset
  sample *and* as a false alarm.
* ``detected`` = faulty and a detection time exists; ``missed`` = faulty and no
  alarm in the fault segment up to the horizon.
* ``max_score_healthy`` / ``max_score_fault``: maximum detector score over the
  healthy / fault segment (NaN for an empty segment); these are the episode
  scores of the ROC analysis.
* ``score_records``: the running maximum of the score over the fault segment as
  its record points ``(delay_s, value)`` (times where a new maximum is reached),
  so that the delay for *any* threshold ``tau`` is the first record with
  ``value >= tau``. Exact when there are at most :data:`MAX_SCORE_RECORDS`
  records, otherwise thinned (see :func:`score_records`).

Aggregates (:func:`aggregate`), over the episodes that were scored without error
------------------------------------------------------------------------------
* ``detection_rate`` = detected / faulty episodes, ``missed_rate`` = missed / faulty
  (they add to 1); NaN without faulty episodes.
* ``false_alarm_rate`` = episodes with a false alarm / episodes with a non-empty
  healthy segment (fault-free episodes and faulty episodes with onset after the warm-up).
* ``false_alarm_rate_fault_free`` = the same over fault-free episodes only.
* ``false_alarms_per_hour`` = total false-alarm events / total healthy duration in hours.
* ``delay_mean_s``, ``delay_median_s``, ``delay_p90_s`` over detected episodes
  (p90: linear interpolation between order statistics, ``numpy.percentile`` default).
* ``auc``: episode-level, threshold-free ROC AUC. Positives: faulty episodes,
  scored by ``max_score_fault``; negatives: fault-free episodes, scored by
  ``max_score_healthy``. ``auc = P(pos > neg) + P(pos == neg) / 2`` over all
  positive/negative pairs (Mann-Whitney U / (n_pos n_neg)). Thresholding the
  per-sample score at ``tau`` (alarm when ``score >= tau``) gives an episode
  alarm exactly when its maximum is ``>= tau``, so this ROC is the one of the
  detector's alarm rule swept over all thresholds. NaN without positives or
  negatives.
* ``delay_median_at_fa_s`` and ``detection_rate_at_fa``: delay and detection rate
  when the detector's threshold is replaced by ``tau_alpha``, the smallest
  threshold at which the ``false_alarm_rate`` would be at most ``alpha``
  (``alpha`` = ``fa_rate_target``, default 5 %): at most ``floor(alpha n_h)`` of the
  ``n_h`` episodes with a non-empty healthy segment have ``max_score_healthy >= tau_alpha``.
  This compares detectors at the same false-alarm rate; it is an evaluation
  device computed on test data and never feeds back into a detector.
* ``nab_<profile>``: a NAB-like normalised score for each :class:`ScoringProfile`.
  Raw ``S = sum_faulty [detected] A_tp 2^(-delay / t_half) - [missed] A_fn
  - A_fp * sum_all n_false_alarms``; normalised ``100 (S - S_null) / (S_perfect - S_null)``
  with the null detector (never alarms, ``S_null = -A_fn n_faulty``) at 0 and the
  perfect detector (delay 0, no false alarm, ``S_perfect = A_tp n_faulty``) at 100.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = [
    "EpisodeScore",
    "ScoringProfile",
    "SCORING_PROFILES",
    "MAX_SCORE_RECORDS",
    "score_episode",
    "score_records",
    "delay_at_threshold",
    "roc_auc",
    "roc_curve",
    "threshold_at_fa_rate",
    "delay_vs_fa_curve",
    "nab_score",
    "aggregate",
    "speed_band_label",
    "breakdown_by_speed_band",
    "breakdown_by_fault_type",
    "AGGREGATE_COLUMNS",
]

#: Maximum number of running-maximum record points kept per episode.
MAX_SCORE_RECORDS = 256


@dataclass(frozen=True)
class ScoringProfile:
    """Weights of the NAB-like application score (see module docstring).

    Attributes
    ----------
    name : str
    tp_weight : float
        ``A_tp``: reward of a detection at zero delay.
    fp_weight : float
        ``A_fp``: penalty per false-alarm event.
    fn_weight : float
        ``A_fn``: penalty per missed fault.
    delay_half_life_s : float
        ``t_half`` in s: a detection ``t_half`` after the onset earns half the reward.
    """

    name: str
    tp_weight: float = 1.0
    fp_weight: float = 0.11
    fn_weight: float = 1.0
    delay_half_life_s: float = 0.1

    def __post_init__(self) -> None:
        for attr in ("tp_weight", "fp_weight", "fn_weight"):
            if not getattr(self, attr) >= 0:
                raise ValueError(f"{attr} must be >= 0, got {getattr(self, attr)!r}")
        if not self.delay_half_life_s > 0:
            raise ValueError(f"delay_half_life_s must be > 0, got {self.delay_half_life_s!r}")
        if not self.tp_weight + self.fn_weight > 0:
            raise ValueError("tp_weight + fn_weight must be > 0")

    @classmethod
    def from_dict(cls, d: Mapping) -> "ScoringProfile":
        allowed = {"name", "tp_weight", "fp_weight", "fn_weight", "delay_half_life_s"}
        unknown = set(d) - allowed
        if unknown:
            raise ValueError(f"unknown scoring profile keys {sorted(unknown)}; "
                             f"allowed: {sorted(allowed)}")
        return cls(**dict(d))


#: Built-in profiles. The weight ratios follow the Numenta Anomaly Benchmark's
#: standard / reward-low-FP / reward-low-FN profiles (A_FP 0.11, 0.22, 0.11; A_FN 1, 1, 2).
SCORING_PROFILES: dict[str, ScoringProfile] = {
    "standard": ScoringProfile("standard", 1.0, 0.11, 1.0),
    "low_fp": ScoringProfile("low_fp", 1.0, 0.22, 1.0),
    "low_fn": ScoringProfile("low_fn", 1.0, 0.11, 2.0),
}


@dataclass
class EpisodeScore:
    """Outcome of one episode for one detector (definitions in the module docstring)."""

    is_faulty: bool
    fault_type: str
    onset_s: float
    horizon_s: float
    first_alarm_s: float
    detection_time_s: float
    detection_delay_s: float
    detected: bool
    missed: bool
    false_alarm: bool
    n_false_alarms: int
    healthy_duration_s: float
    max_score_healthy: float
    max_score_fault: float
    score_records: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def _as_bool(alarms) -> np.ndarray:
    a = np.asarray(alarms)
    if a.ndim != 1:
        raise ValueError(f"alarms must be 1-D (n_samples,), got shape {a.shape}")
    return a.astype(bool)


def score_records(scores: np.ndarray, t0_s: float, sample_rate_hz: float,
                  max_records: int = MAX_SCORE_RECORDS) -> list[tuple[float, float]]:
    """Record points of the running maximum of ``scores`` (fault segment).

    Parameters
    ----------
    scores : (m,) ndarray
        Scores of the fault segment; ``scores[0]`` is at delay ``t0_s`` after the onset.
    t0_s : float
        Delay (s) of the first fault-segment sample after the onset (>= 0).
    sample_rate_hz : float
    max_records : int
        When there are more records, they are thinned: a record is kept only when
        it exceeds the last kept one by a factor ``(max/min)^(1/max_records)``
        (all positive) or by ``(max - min) / max_records`` (otherwise). The first
        and the overall maximum are always kept and every kept point is exact, so
        a delay computed from the thinned list is never shorter than the true one
        and exact for thresholds equal to kept values.

    Returns
    -------
    list of (delay_s, value)
        Strictly increasing values at increasing delays; NaN scores are ignored.
    """
    s = np.asarray(scores, dtype=float)
    if s.size == 0:
        return []
    finite = np.where(np.isnan(s), -np.inf, s)
    run = np.maximum.accumulate(finite)
    new = np.empty(s.size, dtype=bool)
    new[0] = np.isfinite(run[0])
    new[1:] = run[1:] > run[:-1]
    idx = np.flatnonzero(new)
    if idx.size == 0:
        return []
    vals = finite[idx]
    if idx.size > max_records:
        lo, hi = vals[0], vals[-1]
        keep = [0]
        if lo > 0:
            ratio = (hi / lo) ** (1.0 / max_records)
            for j in range(1, idx.size):
                if vals[j] >= vals[keep[-1]] * ratio:
                    keep.append(j)
        else:
            step = (hi - lo) / max_records
            for j in range(1, idx.size):
                if vals[j] >= vals[keep[-1]] + step:
                    keep.append(j)
        if keep[-1] != idx.size - 1:
            keep.append(idx.size - 1)
        idx, vals = idx[keep], vals[keep]
    delays = t0_s + idx / sample_rate_hz
    return [(float(d), float(v)) for d, v in zip(delays, vals, strict=False)]


def score_episode(alarms, sample_rate_hz: float, *, onset_s: float = math.nan,
                  fault_type: str | None = None, scores=None,
                  warmup_s: float = 0.0) -> EpisodeScore:
    """Score one episode (definitions in the module docstring).

    Parameters
    ----------
    alarms : (n,) array of bool
        Alarm flag per sample.
    sample_rate_hz : float
        Sample rate in Hz.
    onset_s : float
        Fault onset in s from the episode start; NaN for a fault-free episode.
    fault_type : str, optional
        Fault type; ``"none"`` (fault-free) when ``onset_s`` is NaN. Defaults to
        ``"fault"`` / ``"none"`` from ``onset_s``.
    scores : (n,) array of float, optional
        Detector score per sample (for the ROC analysis); without it the
        ``max_score_*`` fields are NaN.
    warmup_s : float
        Alarms and scores before this time are ignored (s, >= 0).
    """
    a = _as_bool(alarms)
    n = a.size
    if not sample_rate_hz > 0:
        raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz!r}")
    if not warmup_s >= 0:
        raise ValueError(f"warmup_s must be >= 0, got {warmup_s!r}")
    onset_s = float(onset_s)
    is_faulty = not math.isnan(onset_s)
    if is_faulty and onset_s < 0:
        raise ValueError(f"onset_s must be >= 0 or NaN, got {onset_s!r}")
    if fault_type is None:
        fault_type = "fault" if is_faulty else "none"
    if (fault_type == "none") == is_faulty:
        raise ValueError(f"fault_type {fault_type!r} inconsistent with onset_s {onset_s!r}")
    if scores is not None:
        s = np.asarray(scores, dtype=float)
        if s.shape != (n,):
            raise ValueError(f"scores must have shape ({n},) like alarms, got {s.shape}")
    else:
        s = None
    t = np.arange(n) / sample_rate_hz
    horizon_s = n / sample_rate_hz
    evaluated = t >= warmup_s
    if is_faulty:
        healthy = evaluated & (t < onset_s)
        faulty = evaluated & (t >= onset_s)
    else:
        healthy = evaluated
        faulty = np.zeros(n, dtype=bool)

    alarm_idx = np.flatnonzero(a & evaluated)
    first_alarm_s = float(t[alarm_idx[0]]) if alarm_idx.size else math.nan

    h_idx = np.flatnonzero(healthy)  # contiguous range
    if h_idx.size:
        ha = a[h_idx[0]:h_idx[-1] + 1]
        rising = ha.copy()
        rising[1:] &= ~ha[:-1]
        n_false = int(rising.sum())
    else:
        n_false = 0
    healthy_duration_s = h_idx.size / sample_rate_hz

    f_idx = np.flatnonzero(faulty)
    det_idx = np.flatnonzero(a & faulty)
    if det_idx.size:
        detection_time_s = float(t[det_idx[0]])
        detection_delay_s = detection_time_s - onset_s
    else:
        detection_time_s = detection_delay_s = math.nan
    detected = bool(is_faulty and det_idx.size > 0)

    max_h = max_f = math.nan
    records: list = []
    if s is not None:
        if h_idx.size and np.any(~np.isnan(s[h_idx])):
            max_h = float(np.nanmax(s[h_idx]))
        if f_idx.size:
            if np.any(~np.isnan(s[f_idx])):
                max_f = float(np.nanmax(s[f_idx]))
            records = score_records(s[f_idx], float(t[f_idx[0]] - onset_s), sample_rate_hz)

    return EpisodeScore(
        is_faulty=is_faulty,
        fault_type=str(fault_type),
        onset_s=onset_s,
        horizon_s=horizon_s,
        first_alarm_s=first_alarm_s,
        detection_time_s=detection_time_s,
        detection_delay_s=detection_delay_s,
        detected=detected,
        missed=bool(is_faulty and not detected),
        false_alarm=n_false > 0,
        n_false_alarms=n_false,
        healthy_duration_s=healthy_duration_s,
        max_score_healthy=max_h,
        max_score_fault=max_f,
        score_records=records,
    )


def delay_at_threshold(records: Sequence, threshold: float) -> float:
    """Delay (s) at which the fault-segment score first reaches ``threshold`` (NaN if never)."""
    for delay_s, value in records:
        if value >= threshold:
            return float(delay_s)
    return math.nan


def _clean(x) -> np.ndarray:
    x = np.asarray(x, dtype=float).ravel()
    return x[~np.isnan(x)]


def roc_auc(neg_scores, pos_scores) -> float:
    """Area under the ROC curve, ``P(pos > neg) + P(pos == neg) / 2`` (NaN scores dropped).

    Computed from mid-ranks (Mann-Whitney U); NaN if a class is empty.
    """
    neg, pos = _clean(neg_scores), _clean(pos_scores)
    if neg.size == 0 or pos.size == 0:
        return math.nan
    allv = np.concatenate([neg, pos])
    order = np.argsort(allv, kind="mergesort")
    sorted_v = allv[order]
    ranks = np.empty(allv.size)
    # mid-ranks of tied groups
    uniq, start, counts = np.unique(sorted_v, return_index=True, return_counts=True)
    mid = start + (counts + 1) / 2.0
    ranks[order] = np.repeat(mid, counts)
    u = ranks[neg.size:].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def roc_curve(neg_scores, pos_scores):
    """Episode-level ROC curve.

    Returns
    -------
    fpr, tpr, thresholds : ndarrays
        For each threshold ``tau`` (decreasing; the first is ``+inf``), the
        fraction of negatives / positives with score ``>= tau``. Starts at (0, 0)
        and ends at (1, 1). Empty arrays if a class is empty.
    """
    neg, pos = _clean(neg_scores), _clean(pos_scores)
    if neg.size == 0 or pos.size == 0:
        return np.array([]), np.array([]), np.array([])
    thr = np.unique(np.concatenate([neg, pos]))[::-1]
    neg_sorted, pos_sorted = np.sort(neg), np.sort(pos)
    fpr = (neg.size - np.searchsorted(neg_sorted, thr, side="left")) / neg.size
    tpr = (pos.size - np.searchsorted(pos_sorted, thr, side="left")) / pos.size
    return (np.concatenate([[0.0], fpr]), np.concatenate([[0.0], tpr]),
            np.concatenate([[np.inf], thr]))


def threshold_at_fa_rate(neg_scores, alpha: float) -> float:
    """Smallest threshold with at most ``floor(alpha n)`` negatives scoring ``>= tau``.

    ``-inf`` when ``floor(alpha n) >= n`` (every threshold qualifies); NaN without negatives.
    """
    if not 0 <= alpha <= 1:
        raise ValueError(f"alpha (false-alarm rate target) must be in [0, 1], got {alpha!r}")
    neg = np.sort(_clean(neg_scores))[::-1]
    if neg.size == 0:
        return math.nan
    m = int(math.floor(alpha * neg.size + 1e-12))
    if m >= neg.size:
        return -math.inf
    return float(np.nextafter(neg[m], np.inf))


def delay_vs_fa_curve(neg_scores, records_list: Sequence[Sequence], alphas=None):
    """Median delay and detection rate of the faulty episodes at fixed false-alarm rates.

    Parameters
    ----------
    neg_scores : array
        ``max_score_healthy`` of every episode with a non-empty healthy segment
        (the population of ``false_alarm_rate``).
    records_list : list of record lists
        ``score_records`` of each faulty episode.
    alphas : array, optional
        False-alarm rates (fraction of ``neg_scores`` at or above the threshold);
        default every achievable rate ``k / n_neg``.

    Returns
    -------
    alphas, median_delay_s, detection_rate : ndarrays
    """
    neg = _clean(neg_scores)
    if alphas is None:
        alphas = np.arange(neg.size + 1) / max(neg.size, 1)
    alphas = np.asarray(alphas, dtype=float)
    med = np.full(alphas.size, np.nan)
    rate = np.full(alphas.size, np.nan)
    if neg.size == 0 or len(records_list) == 0:
        return alphas, med, rate
    for k, alpha in enumerate(alphas):
        tau = threshold_at_fa_rate(neg, float(alpha))
        d = np.array([delay_at_threshold(r, tau) for r in records_list])
        ok = ~np.isnan(d)
        rate[k] = ok.mean()
        if ok.any():
            med[k] = float(np.median(d[ok]))
    return alphas, med, rate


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
    "delay_median_at_fa_s", "detection_rate_at_fa",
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
        (without it the ``*_at_fa`` columns are NaN).
    fa_rate_target : float
        ``alpha`` of ``delay_median_at_fa_s`` / ``detection_rate_at_fa``.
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
    if have_records and n_faulty and _clean(fa_pop).size:
        _, med, rate = delay_vs_fa_curve(fa_pop, records, [fa_rate_target])
        out["delay_median_at_fa_s"] = float(med[0])
        out["detection_rate_at_fa"] = float(rate[0])
    else:
        out["delay_median_at_fa_s"] = out["detection_rate_at_fa"] = math.nan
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
