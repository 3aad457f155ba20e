"""Real modal coordinates of a discrete transition matrix (used by the lifted filters)."""

from __future__ import annotations

import numpy as np

__all__ = ["real_modal_basis"]


def real_modal_basis(F, max_condition: float = 1e10):
    """Real modal coordinates in which F is block diagonal with normal 2 x 2 blocks.

    ``T`` has the real and imaginary parts of the eigenvectors as columns (each complex
    eigenvector rotated so that they are orthogonal, and normalised), so that
    ``T^{-1} F T = blockdiag([[a, b], [-b, a]], ..., [lambda_r], ...)`` for eigenvalues
    a + i b. Returns ``(T, F_modal)`` with F_modal built from the eigenvalues (exactly
    block diagonal), or None when F is (nearly) defective, i.e. cond(T) >
    ``max_condition``.
    """
    F = np.asarray(F, dtype=float)
    lam, V = np.linalg.eig(F)
    n = lam.size
    cols, blocks = [], []
    j = 0
    while j < n:
        if lam[j].imag != 0.0:
            if j + 1 >= n or lam[j + 1] != np.conj(lam[j]):
                return None  # LAPACK returns conjugate pairs next to each other
            v = V[:, j] / np.linalg.norm(V[:, j])
            a, b = v.real, v.imag
            theta = 0.5 * np.arctan2(2.0 * (a @ b), a @ a - b @ b)
            w = v * np.exp(-1j * theta)
            cols += [w.real, w.imag]
            re, im = lam[j].real, lam[j].imag
            # F Re w = re Re w - im Im w, F Im w = im Re w + re Im w
            blocks.append(np.array([[re, im], [-im, re]]))
            j += 2
        else:
            v = V[:, j].real
            cols.append(v / np.linalg.norm(v))
            blocks.append(np.array([[lam[j].real]]))
            j += 1
    T = np.column_stack(cols)
    if not np.isfinite(T).all() or np.linalg.cond(T) > max_condition:
        return None
    Fm = np.zeros((n, n))
    k = 0
    for blk in blocks:
        s = blk.shape[0]
        Fm[k : k + s, k : k + s] = blk
        k += s
    return T, Fm
