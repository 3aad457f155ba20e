"""Observation space of the environments: per-column bounds, a compact repr, normalisation.

One frame holds ``frame_samples`` consecutive samples of ``n_columns`` signals
(sensors in m, tachometer speed in rad/s, optionally the angle in rad). The
Box keeps one bound per column (repeated over the samples), which prints as
hundreds of numbers with Gymnasium's default repr; :class:`FrameBox` prints the
bounds per column instead.

Normalisation (``normalize=True``) divides the columns by fixed, documented
scales so that an RL library sees numbers of order one and not metres next to
rad/s:

* displacement / :data:`DISPLACEMENT_SCALE_M` (10 um; the unbalance response of
  the paper rig is 5-20 um peak, the sensor noise 0.1 um),
* speed / :data:`SPEED_SCALE_RAD_S` (1000 rad/s, the model's validated limit),
* angle / (2 pi) (so in [0, 1]).

The scales are constants (not fitted statistics), so normalised observations are
identical between environments, runs and the vector twin.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

__all__ = [
    "DISPLACEMENT_LIMIT_M",
    "SPEED_LIMIT_RAD_S",
    "DISPLACEMENT_SCALE_M",
    "SPEED_SCALE_RAD_S",
    "OBSERVATION_DTYPES",
    "FrameBox",
    "column_bounds",
    "column_scales",
]

#: Observation bounds: abs(displacement) <= 1 m, abs(speed) <= 1e4 rad/s, angle in [0, 2 pi].
DISPLACEMENT_LIMIT_M = 1.0
SPEED_LIMIT_RAD_S = 1e4
#: Normalisation scales (``normalize=True``): 10 um and 1000 rad/s (angle: 2 pi rad).
DISPLACEMENT_SCALE_M = 1e-5
SPEED_SCALE_RAD_S = 1000.0
#: Allowed ``dtype`` values of the observations.
OBSERVATION_DTYPES = ("float64", "float32")


def column_scales(n_sensors: int, include_angle: bool, normalize: bool) -> np.ndarray:
    """(n_columns,) divisors of the columns: ones, or the normalisation scales."""
    if not normalize:
        return np.ones(n_sensors + 1 + int(include_angle))
    scales = [DISPLACEMENT_SCALE_M] * n_sensors + [SPEED_SCALE_RAD_S]
    if include_angle:
        scales.append(2.0 * np.pi)
    return np.array(scales)


def column_bounds(n_sensors: int, include_angle: bool) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) per column in physical units (m, rad/s, rad)."""
    low = [-DISPLACEMENT_LIMIT_M] * n_sensors + [-SPEED_LIMIT_RAD_S]
    high = [DISPLACEMENT_LIMIT_M] * n_sensors + [SPEED_LIMIT_RAD_S]
    if include_angle:
        low.append(0.0)
        high.append(2.0 * np.pi)
    return np.array(low), np.array(high)


class FrameBox(spaces.Box):
    """A :class:`gymnasium.spaces.Box` whose repr names the bounds per column.

    Behaves exactly as the Box with the same ``low``, ``high`` and ``dtype``
    (equality, ``contains``, ``sample``, flattening and batching use the Box code);
    only :meth:`__repr__` differs: ``FrameBox(shape=(100, 9), float32, columns:
    s1..s8 in [-1e+05, 1e+05], speed in [-10, 10])`` instead of all bounds.

    Parameters
    ----------
    low, high : ndarray
        Bounds, shape of the space (columns along the last axis, or flattened
        sample-major when ``flat``).
    dtype : numpy dtype
    column_names : sequence of str
        One name per column (for the repr).
    """

    def __init__(self, low, high, dtype, column_names, seed=None):
        super().__init__(low=low, high=high, dtype=dtype, seed=seed)
        self.column_names = tuple(column_names)

    def _column_text(self) -> str:
        n = len(self.column_names)
        lo = np.asarray(self.low).reshape(-1, n)[0]
        hi = np.asarray(self.high).reshape(-1, n)[0]
        parts: list[str] = []
        j = 0
        while j < n:  # runs of columns with equal bounds print once
            k = j
            while k + 1 < n and lo[k + 1] == lo[j] and hi[k + 1] == hi[j]:
                k += 1
            names = self.column_names[j] if k == j else (
                f"{self.column_names[j]}..{self.column_names[k]}")
            parts.append(f"{names} in [{lo[j]:.4g}, {hi[j]:.4g}]")
            j = k + 1
        return ", ".join(parts)

    def __repr__(self) -> str:
        return f"FrameBox(shape={self.shape}, {self.dtype}, columns: {self._column_text()})"

    def __eq__(self, other) -> bool:  # a plain Box with the same bounds is the same space
        return spaces.Box.__eq__(self, other)

    __hash__ = None  # like Box (mutable bounds)
