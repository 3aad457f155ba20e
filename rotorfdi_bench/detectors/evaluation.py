"""Residual evaluation shared by all detectors.

A residual generator turns measurements into residual channels r_c(k). The
evaluation maps them to one score per sample and an alarm flag:

1. normalisation by fault-free statistics: ``q(k) = mean_c (r_c(k) / s_c)^2`` with
   s_c the RMS of channel c over the fault-free calibration episodes (after the
   warm-up), so a healthy score is about 1 whatever the residual units;
2. windowed RMS over a rectangular window of ``window_s`` seconds,
   ``score(k) = sqrt(mean_{j = k-W+1..k} q(j))`` (the window starts zero-padded);
3. optionally a one-sided CUSUM on the windowed RMS,
   ``g(k) = max(0, g(k-1) + score(k) - 1 - drift)``, reported as the score instead;
4. alarm when the score exceeds ``threshold_``; no alarm during the first
   ``warmup_s`` seconds of an episode (observer transient).

The threshold is calibrated on fault-free calibration episodes only (never on test
labels) to a target per-episode false-alarm probability p (default 1 %): each
calibration episode contributes its maximum post-warm-up score m_i. If there are at
least 1/p episodes the threshold is the empirical (1 - p) quantile of the m_i;
otherwise a Gumbel law is fitted to the m_i by moments
(beta = s sqrt(6) / pi, mu = mean - 0.5772 beta) and its (1 - p) quantile
``mu - beta ln(-ln(1 - p))`` is used, never below the largest observed m_i.

Block-wise processing gives bit-identical scores to processing a whole episode at
once (every window sum is taken over the same samples in the same order).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["ResidualEvaluator", "calibrate_threshold"]

_EULER_GAMMA = 0.5772156649015329


def calibrate_threshold(episode_maxima, target_false_alarm: float) -> tuple[float, str]:
    """Threshold with per-episode false-alarm probability ``target_false_alarm``.

    Parameters
    ----------
    episode_maxima : array_like
        Maximum score of each fault-free calibration episode.
    target_false_alarm : float
        Probability in (0, 1).

    Returns
    -------
    threshold, method : float, str
        ``method`` is ``"empirical"`` or ``"gumbel"``.
    """
    m = np.asarray(episode_maxima, dtype=float)
    m = m[np.isfinite(m)]
    if m.size == 0:
        raise ValueError("episode_maxima must contain at least one finite value")
    p = float(target_false_alarm)
    if not 0.0 < p < 1.0:
        raise ValueError(f"target_false_alarm must lie in (0, 1), got {target_false_alarm!r}")
    if m.size >= int(np.ceil(1.0 / p)):
        return float(np.quantile(m, 1.0 - p, method="higher")), "empirical"
    s = float(np.std(m, ddof=1)) if m.size > 1 else 0.1 * abs(float(m[0]))
    beta = s * np.sqrt(6.0) / np.pi
    mu = float(np.mean(m)) - _EULER_GAMMA * beta
    thr = mu - beta * np.log(-np.log(1.0 - p))
    return float(max(thr, m.max())), "gumbel"


class ResidualEvaluator:
    """Normalised windowed-RMS (optionally CUSUM) evaluation with a calibrated threshold.

    Parameters
    ----------
    window_s : float
        Rectangular RMS window in s (> 0).
    warmup_s : float
        Samples before this time (s from the episode start) never alarm (>= 0).
    target_false_alarm : float
        Per-episode false-alarm probability for the threshold, in (0, 1).
    method : {"rms", "cusum"}
    cusum_drift : float
        Allowed drift of the normalised RMS above 1 before the CUSUM grows (>= 0).
    """

    def __init__(
        self, window_s=0.05, warmup_s=0.2, target_false_alarm=0.01, method="rms", cusum_drift=0.5
    ):
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0 s, got {window_s!r}")
        if not warmup_s >= 0:
            raise ValueError(f"warmup_s must be >= 0 s, got {warmup_s!r}")
        if method not in ("rms", "cusum"):
            raise ValueError(f"method must be 'rms' or 'cusum', got {method!r}")
        if not cusum_drift >= 0:
            raise ValueError(f"cusum_drift must be >= 0, got {cusum_drift!r}")
        if not 0.0 < target_false_alarm < 1.0:
            raise ValueError(f"target_false_alarm must lie in (0, 1), got {target_false_alarm!r}")
        self.window_s = float(window_s)
        self.warmup_s = float(warmup_s)
        self.target_false_alarm = float(target_false_alarm)
        self.method = method
        self.cusum_drift = float(cusum_drift)
        self.scale_ = None
        self.threshold_ = np.inf
        self.sample_rate_hz = None

    # -- configuration ------------------------------------------------------------------
    def _setup(self, sample_rate_hz: float) -> None:
        self.sample_rate_hz = float(sample_rate_hz)
        self.window_n_ = max(1, int(round(self.window_s * self.sample_rate_hz)))
        self.warmup_n_ = int(round(self.warmup_s * self.sample_rate_hz))

    def fit(self, calibration_residuals, sample_rate_hz: float) -> "ResidualEvaluator":
        """Fit channel scales and the threshold from fault-free residuals.

        Parameters
        ----------
        calibration_residuals : list of (n_i, k) ndarrays
            Residuals of the fault-free calibration episodes.
        sample_rate_hz : float
        """
        self._setup(sample_rate_hz)
        if len(calibration_residuals) == 0:
            raise ValueError("calibration_residuals must hold at least one episode")
        tails = [np.asarray(r, dtype=float)[self.warmup_n_ :] for r in calibration_residuals]
        tails = [t for t in tails if t.shape[0] > 0]
        if not tails:
            raise ValueError(
                "calibration episodes are shorter than the warm-up "
                f"({self.warmup_s} s); use longer episodes or a shorter warmup_s"
            )
        stacked = np.vstack(tails)
        scale = np.sqrt(np.mean(stacked**2, axis=0))
        # a channel that is identically zero (e.g. perfectly decoupled) must not divide by 0
        floor = max(float(scale.max()) * 1e-12, np.finfo(float).tiny)
        self.scale_ = np.maximum(scale, floor)
        self.threshold_ = np.inf
        maxima = []
        for r in calibration_residuals:
            self.reset()
            s, _ = self.process(np.asarray(r, dtype=float))
            post = s[self.warmup_n_ :]
            maxima.append(float(post.max()) if post.size else np.nan)
        self.calibration_maxima_ = np.asarray(maxima)
        self.threshold_, self.threshold_method_ = calibrate_threshold(
            self.calibration_maxima_, self.target_false_alarm
        )
        self.reset()
        return self

    # -- streaming ------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode."""
        self._buffer = np.zeros(self.window_n_ - 1) if self.sample_rate_hz else None
        self._count = 0
        self._cusum = 0.0

    def process(self, residuals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scores and alarms of a block of residuals (k, n_channels)."""
        if self.scale_ is None:
            raise RuntimeError("ResidualEvaluator is not fitted")
        r = np.asarray(residuals, dtype=float)
        k = r.shape[0]
        q = np.mean((r / self.scale_) ** 2, axis=1)
        ext = np.concatenate([self._buffer, q])
        wn = self.window_n_
        rms = np.sqrt(sliding_window_view(ext, wn).sum(axis=1) / wn) if k else np.empty(0)
        self._buffer = ext[len(ext) - (wn - 1) :] if wn > 1 else np.empty(0)
        if self.method == "cusum":
            scores = np.empty(k)
            g = self._cusum
            inc = rms - 1.0 - self.cusum_drift
            for j in range(k):
                g = g + inc[j]
                if g < 0.0:
                    g = 0.0
                scores[j] = g
            self._cusum = g
        else:
            scores = rms
        idx = self._count + np.arange(k)
        alarms = (scores > self.threshold_) & (idx >= self.warmup_n_)
        self._count += k
        return scores, alarms

    def info(self) -> dict:
        return {
            "evaluation": self.method,
            "window_s": self.window_s,
            "warmup_s": self.warmup_s,
            "target_false_alarm": self.target_false_alarm,
            "threshold": float(self.threshold_),
            "threshold_method": getattr(self, "threshold_method_", None),
            "channel_scale": None if self.scale_ is None else [float(s) for s in self.scale_],
        }
