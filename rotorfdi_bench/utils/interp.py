"""Piecewise-linear interpolation of a table with several columns at once, and the test
for a constant-speed block (whose rows all interpolate at one point)."""

from __future__ import annotations

import numpy as np

from .scratch import kept

__all__ = ["interp_columns", "interp_row_cached", "is_constant"]


def interp_columns(x, xp, table) -> np.ndarray:
    """``np.interp(x, xp, table[:, c])`` for every column c, with one bin search.

    Same formula as :func:`numpy.interp` (slope * (x - xp_j) + table_j, the values
    clamped to the edge rows outside [xp[0], xp[-1]]), bit for bit; ``xp`` increasing,
    at least two points. Returns (len(x), n_columns).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    xp = np.asarray(xp, dtype=float)
    table = np.asarray(table, dtype=float)
    if xp.ndim != 1 or xp.size < 2 or table.shape[0] != xp.size:
        raise ValueError(
            f"xp must be 1-D with >= 2 points and table have one row per point, got xp "
            f"{xp.shape}, table {table.shape}"
        )
    xc = np.clip(x, xp[0], xp[-1])
    j = np.clip(np.searchsorted(xp, xc, side="right") - 1, 0, xp.size - 2)
    slope = np.diff(table, axis=0) / np.diff(xp)[:, None]
    return slope[j] * (xc - xp[j])[:, None] + table[j]


def interp_row_cached(owner: object, name: str, x: float, xp, table) -> np.ndarray:
    """``interp_columns([x], xp, table)[0]``, the same bits, kept in ``owner``'s attribute
    ``name`` for the next call at the same ``x`` with the same ``xp`` and ``table`` objects:
    the one row of a constant-speed block (:func:`is_constant`), interpolated once for
    every block at that speed. A hit returns the same array object (callers key their
    own derived values on it)."""
    return kept(owner, name, (float(x), xp, table),
                lambda: interp_columns(np.array([x]), xp, table)[0])


def is_constant(values: np.ndarray) -> bool:
    """Whether a non-empty 1-D array is constant (False with a NaN); one pass."""
    return bool(values.size) and values[0] == values[-1] and bool((values == values[0]).all())
