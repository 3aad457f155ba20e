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

    ``scratch``: optional float64 work array of at least ``3 * ext.size`` elements for
    the partial sums (reused by the caller: no new memory per level). The result is
    always a new array: the sum of the first two pieces (no copy of the first one; the
    same additions in the same order).
    """
    if window_n == 1:
        return ext[-k:].copy() if k else ext[:0].copy()
    # the window ending at sample (window_n - 1) + i of ext starts at index i
    sums = first = None
    level = ext
    size = ext.size
    if scratch is None or scratch.size < 3 * size:
        scratch = np.empty(3 * size)
    bufs = (scratch[:size], scratch[size : 2 * size], scratch[2 * size : 3 * size])
    at = pinned = -1  # the buffers holding `level` and the first piece (-1: none, ext)
    offset = 0  # start (relative to i) of the part of the window not yet summed
    j = 0
    while True:
        if (window_n >> j) & 1:  # digit 2^j: the piece ext[i + offset : i + offset + 2^j]
            piece = level[offset : offset + k]
            if sums is not None:
                np.add(sums, piece, out=sums)
            elif first is None:  # kept (its buffer pinned) until the next piece
                first, pinned = piece, at
            else:
                sums = np.add(first, piece)
            offset += 1 << j
        if (window_n >> (j + 1)) == 0:
            break
        span = 1 << j
        # sums of 2^(j+1) consecutive samples, into a buffer holding neither `level` nor
        # the first piece
        at = next(b for b in range(3) if b != at and b != pinned)
        nxt = bufs[at][: level.size - span]
        np.add(level[:-span], level[span:], out=nxt)
        level = nxt
        j += 1
    return first.copy() if sums is None else sums
