"""The lifted recursion's block Toeplitz product without its zero blocks, bit for bit.

The outputs of an output block of K samples, ``T u_b`` in
:class:`~rotorfdi_bench.utils.lifted.LiftedStateSpace`, are one product of the stacked
inputs (nf, K m) by T^T (K m, K p). T is block lower triangular (input j of a block
does not reach its outputs i < j), so the columns of outputs i < K/2 only need the
first (K/2) m rows of T^T: the rest are exact zeros. :func:`toeplitz_product` computes
the columns of the first half of the K outputs from the inputs' leading columns (a
view) and the second half from all of them, each product written into its columns of
the output (a view): for K = 4, m = p = 8 a quarter of the product's flops (128 of
512 per sample) left out.

Bits: leaving out terms that are exact zeros at the end of a BLAS's inner sums leaves
the sums unchanged where the BLAS adds the kept terms the same way; whether it does
depends on the shapes (OpenBLAS's kernels for a single remaining output row split a
short inner sum differently, and its threads split the rows by the problem size) but
not on the values. So the grouped form is used for a shape only where a probe on
random data (zero rows, negative entries) gives the bytes of the whole product for
every output row count up to 40 (every remainder of the row tiles) and some large
ones, under the BLAS thread counts of the call (probed once per shape and thread
count; a group may keep a few zero rows where that makes it exact); elsewhere the
whole product is computed, as before.
"""

from __future__ import annotations

import numpy as np

from .blas import blas_thread_counts

__all__ = ["toeplitz_groups", "toeplitz_product", "grouping_rows"]

#: Output row counts (output blocks nf) of the probes: every remainder of the BLAS's
#: row tiles, and sizes past its blocking (prefixes of one random input).
_PROBE_ROWS = (*range(1, 41), 257, 2500, 5003)
_PLANS: dict[tuple, tuple | None] = {}


def toeplitz_groups(TT: np.ndarray, K: int, m: int, p: int) -> tuple | None:
    """Column groups of T^T (K m, K p): ``((c0, c1, k_need, TT[:, c0:c1]), ...)``.

    The first and the second half of the K outputs; below row ``k_need`` of its columns
    a group holds exact zeros (checked here). None where nothing could be left out
    (K = 1, or a T^T without those zeros).
    """
    if K < 2 or m == 0 or p == 0:
        return None
    half = K // 2
    groups = []
    for b0, b1 in ((0, half), (half, K)):
        c0, c1, k_need = b0 * p, b1 * p, b1 * m
        if np.any(TT[k_need:, c0:c1]):
            return None
        groups.append((c0, c1, k_need, np.ascontiguousarray(TT[:, c0:c1])))
    return tuple(groups)


def _probe_matrix(K: int, m: int, p: int, rng: np.random.Generator) -> np.ndarray:
    TT = rng.standard_normal((K * m, K * p))
    for j in range(K):  # the zero blocks of T^T: input j, outputs i < j
        TT[j * m : (j + 1) * m, : j * p] = 0.0
    TT[:m, :p] = -np.abs(TT[:m, :p])  # negative products of zero inputs: -0
    return TT


def _exact(TT: np.ndarray, c0: int, c1: int, k_end: int, full: list) -> bool:
    M = np.ascontiguousarray(TT[:k_end, c0:c1])
    for Ub, Y in full:
        part = np.empty((Ub.shape[0], c1 - c0))
        np.matmul(Ub[:, :k_end], M, out=part)
        if not np.array_equal(part.view(np.int64), Y[:, c0:c1].view(np.int64)):
            return False
    return True


def grouping_rows(K: int, m: int, p: int) -> tuple | None:
    """Rows ``k_end`` of every group (:func:`toeplitz_groups`) that give the whole
    product's bytes on this BLAS at its present thread counts, or None (probed once per
    shape and thread counts: the smallest multiple of 8 at or above the rows a group
    needs that passes every probe, else all rows)."""
    key = (int(K), int(m), int(p), blas_thread_counts())
    if key not in _PLANS:
        rng = np.random.default_rng(0)
        TT = _probe_matrix(K, m, p, rng)
        groups = toeplitz_groups(TT, K, m, p)
        plan = None
        if groups is not None:
            U = rng.standard_normal((max(_PROBE_ROWS), K * m))
            U[::3] = 0.0  # rows of exact zeros (a sign of zero must not change either)
            full = [(U[:nf], U[:nf] @ TT) for nf in _PROBE_ROWS]
            rows = []
            for c0, c1, k_need, _ in groups:
                candidates = [*range(-(-k_need // 8) * 8, K * m, 8), K * m]
                rows.append(next((k for k in candidates if _exact(TT, c0, c1, k, full)), None))
            plan = tuple(rows) if None not in rows and rows[0] < K * m else None
        _PLANS[key] = plan
    return _PLANS[key]


def toeplitz_product(Ub: np.ndarray, TT: np.ndarray, groups: tuple | None, K: int,
                     out: np.ndarray) -> np.ndarray:
    """``out[...] = Ub @ TT`` (nf, K p), the same bytes: by ``groups``
    (:func:`toeplitz_groups`) without their zero rows where :func:`grouping_rows`
    allows, else the whole product."""
    rows = None
    if groups is not None:
        rows = grouping_rows(K, Ub.shape[1] // K, TT.shape[1] // K)
    if rows is None:
        return np.matmul(Ub, TT, out=out)
    for (c0, c1, _, M), k_end in zip(groups, rows, strict=True):
        np.matmul(Ub[:, :k_end], M[:k_end], out=out[:, c0:c1])
    return out
