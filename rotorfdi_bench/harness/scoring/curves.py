"""Threshold sweeps over episodes: ROC, AUC, the threshold at a false-alarm rate, delay curves."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .episode import delay_at_threshold

__all__ = ["roc_auc", "roc_curve", "threshold_at_fa_rate", "delay_vs_fa_curve",
           "non_nan_scores"]


def non_nan_scores(x) -> np.ndarray:
    """``x`` as a flat float array without its NaN entries."""
    x = np.asarray(x, dtype=float).ravel()
    return x[~np.isnan(x)]


def roc_auc(neg_scores, pos_scores) -> float:
    """Area under the ROC curve, ``P(pos > neg) + P(pos == neg) / 2`` (NaN scores dropped).

    Computed from mid-ranks (Mann-Whitney U); NaN if a class is empty.
    """
    neg, pos = non_nan_scores(neg_scores), non_nan_scores(pos_scores)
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
    neg, pos = non_nan_scores(neg_scores), non_nan_scores(pos_scores)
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
    neg = np.sort(non_nan_scores(neg_scores))[::-1]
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
    neg = non_nan_scores(neg_scores)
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

