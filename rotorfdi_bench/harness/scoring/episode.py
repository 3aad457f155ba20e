"""Per-episode scoring: profiles, :class:`EpisodeScore`, :func:`score_episode` (contract in
:mod:`rotorfdi_bench.harness.scoring`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["EpisodeScore", "ScoringProfile", "SCORING_PROFILES", "MAX_SCORE_RECORDS",
           "score_episode", "score_records", "delay_at_threshold"]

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
        """The fields as a dict, like ``dataclasses.asdict`` (which recursed through every
        record pair: 2.3 ms a row, measured); the records list is copied."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["score_records"] = [tuple(r) if isinstance(r, tuple) else list(r)
                                for r in self.score_records]
        return out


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


def _checked_inputs(alarms, sample_rate_hz: float, onset_s: float, fault_type: str | None,
                    scores, warmup_s: float):
    """Validated ``(alarms, scores or None, onset_s, is_faulty, fault_type)`` of an episode."""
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
    return a, s, onset_s, is_faulty, fault_type


def _alarm_events(alarms: np.ndarray, idx: np.ndarray) -> int:
    """Alarm events (rising edges; a run on at the start counts once) over ``idx``.

    ``idx`` is a contiguous, increasing range of sample indices.
    """
    if not idx.size:
        return 0
    seg = alarms[idx[0]:idx[-1] + 1]
    rising = seg.copy()
    rising[1:] &= ~seg[:-1]
    return int(rising.sum())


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
    a, s, onset_s, is_faulty, fault_type = _checked_inputs(
        alarms, sample_rate_hz, onset_s, fault_type, scores, warmup_s)
    n = a.size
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
    n_false = _alarm_events(a, h_idx)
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

