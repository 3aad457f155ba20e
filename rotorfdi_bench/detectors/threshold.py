"""Threshold of a per-episode false-alarm probability from fault-free episode maxima.

Each fault-free calibration episode contributes its maximum post-warm-up score m_i. If
there are at least 1/p episodes the threshold is the empirical (1 - p) quantile of the
m_i; otherwise a Gumbel law is fitted to the m_i by moments
(beta = s sqrt(6) / pi, mu = mean - 0.5772 beta) and its (1 - p) quantile
``mu - beta ln(-ln(1 - p))`` is used, never below the largest observed m_i.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["calibrate_threshold"]

_EULER_GAMMA = 0.5772156649015329


def calibrate_threshold(episode_maxima: ArrayLike, target_false_alarm: float) -> tuple[float, str]:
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
