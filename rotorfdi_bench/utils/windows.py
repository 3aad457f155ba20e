"""Trailing-window sums by dyadic partial sums (the residual evaluator's RMS windows)."""

from __future__ import annotations

import numpy as np

__all__ = ["dyadic_window_sums"]


def dyadic_window_sums(
    ext: np.ndarray, window_n: int, k: int, scratch: np.ndarray | None = None
) -> np.ndarray:
    """Sums of the ``window_n`` samples of ``ext`` ending at each of its last ``k`` samples.

    ``ext`` holds the ``window_n - 1`` samples before the block, then the block's ``k``.
    Dyadic partial sums d_j(i) = ext(i) + ... + ext(i + 2^j - 1) by pairwise doubling;
    the window sum is the sum of one d_j per binary digit 2^j of ``window_n``, in a fixed
    order. Every window sum is so the same expression of its own samples whatever the
    block boundaries (bit for bit); for non-negative terms the relative rounding error is
    at most (log2 W + 1) eps (no cancellation). O(log W) passes over the block.

    ``scratch``: optional float64 work array of at least ``2 * ext.size`` elements for
    the partial sums (reused by the caller: no new memory per level). The result is
    always a new array.
    """
    if window_n == 1:
        return ext[-k:].copy() if k else ext[:0].copy()
    # the window ending at sample (window_n - 1) + i of ext starts at index i
    sums = None
    level = ext
    size = ext.size
    if scratch is None or scratch.size < 2 * size:
        scratch = np.empty(2 * size)
    bufs = (scratch[:size], scratch[size : 2 * size])
    offset = 0  # start (relative to i) of the part of the window not yet summed
    j = 0
    while True:
        if (window_n >> j) & 1:  # digit 2^j: the piece ext[i + offset : i + offset + 2^j]
            piece = level[offset : offset + k]
            sums = piece.copy() if sums is None else np.add(sums, piece, out=sums)
            offset += 1 << j
        if (window_n >> (j + 1)) == 0:
            break
        span = 1 << j
        # sums of 2^(j+1) consecutive samples, into the scratch half not holding `level`
        nxt = bufs[j & 1][: level.size - span]
        np.add(level[:-span], level[span:], out=nxt)
        level = nxt
        j += 1
    return sums
