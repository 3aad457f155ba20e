"""Block-lifted evaluation of discrete linear state-space recursions.

The recursion of a discrete LTI system

.. math::

    x_{j+1} = F x_j + B u_j, \\qquad y_j = C x_j + D u_j, \\qquad j = 0, \\dots, N-1,

costs two matrix-vector products per sample; evaluated sample by sample in Python it
runs at about 0.1 M samples/s whatever the size. :class:`LiftedStateSpace` evaluates
it with matrix-matrix products instead. The samples are cut into blocks of L; with
:math:`s_b = x_{bL}` the state at the start of block b and :math:`z_{b,i}` the
response of block b to its own inputs from a zero state,

.. math::

    x_{bL+i} = F^i s_b + z_{b,i}, \\qquad
    z_{b,i} = F z_{b,i-1} + B u_{bL+i-1}, \\; z_{b,0} = 0, \\qquad
    s_{b+1} = F^L s_b + z_{b,L}.

The local responses of all blocks advance together (L matrix-matrix products of
(n_blocks, n) by (n, n)); the block-start recursion is the same problem with
:math:`F^L` and is lifted again (``block_length`` levels of L), so a signal of N
samples needs about :math:`L \\log_L N` Python-level steps instead of N, and the
outputs need two matrix products, :math:`C z` and :math:`[C, C F, \\dots, C F^{L-1}] s_b`.

Rounding: every term is a sum of the same products as in the sample recursion, but
grouped differently, so results agree with it to a few ulps times the transient
growth :math:`\\max_i \\lVert F^i \\rVert` (see :meth:`LiftedStateSpace.growth`); they are
not bit-identical, and different block boundaries (streaming) give results equal to
that accuracy, not bit for bit. For strongly non-normal F use coordinates in which F is
normal (:func:`real_modal_basis`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LiftedStateSpace", "real_modal_basis", "lifted_realization"]

#: Entries of the powers of F below this are set to 0: their products with states
#: underflow into subnormal numbers, whose arithmetic is up to 100 times slower, and they
#: contribute less than 1e-150 of the state they multiply (an absolute error far below
#: any rounding error of the outputs).
_FLUSH_BELOW = 1e-150


class LiftedStateSpace:
    """Discrete state space x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j evaluated by lifting.

    Parameters
    ----------
    F : (n, n) array_like
        State transition matrix (dimensionless).
    B : (n, m) array_like
    C : (p, n) array_like
    D : (p, m) array_like
    block_length : int
        Samples per lifted block L (>= 2). Signals shorter than ``4 L`` samples are
        evaluated by the plain sample recursion (lifting would not pay off).
    """

    def __init__(self, F, B, C, D, block_length: int = 16):
        F = np.asarray(F, dtype=float)
        B = np.asarray(B, dtype=float)
        C = np.asarray(C, dtype=float)
        D = np.asarray(D, dtype=float)
        n = F.shape[0]
        if F.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
            raise ValueError(
                f"inconsistent shapes F {F.shape}, B {B.shape}, C {C.shape} (F must be n x n, "
                "B n x m, C p x n)"
            )
        if D.shape != (C.shape[0], B.shape[1]):
            raise ValueError(f"D must have shape {(C.shape[0], B.shape[1])}, got {D.shape}")
        if int(block_length) < 2:
            raise ValueError(f"block_length must be an integer >= 2, got {block_length!r}")
        self.F, self.B, self.C, self.D = F, B, C, D
        self.block_length = int(block_length)
        self.n_states, self.n_inputs, self.n_outputs = n, B.shape[1], C.shape[0]
        self._FT = np.ascontiguousarray(F.T)
        self._BT = np.ascontiguousarray(B.T)
        self._CT = np.ascontiguousarray(C.T)
        self._DT = np.ascontiguousarray(D.T)
        self._levels: list[dict] = []
        self._OT = None

    # ---- cached powers -----------------------------------------------------------------
    def _level(self, level: int) -> dict:
        """Powers of F_l = F^(L^l): ``P[i] = F_l^(i+1)``, i = 0..L-1, and their transposes
        side by side ``PT = [P_0^T, ..., P_{L-1}^T]`` (n, L n) for row-vector states."""
        L, n = self.block_length, self.n_states
        while len(self._levels) <= level:
            base = self.F if not self._levels else self._levels[-1]["P"][-1]
            P = np.empty((L, n, n))
            P[0] = base
            for i in range(1, L):
                P[i] = P[i - 1] @ base
            P[np.abs(P) < _FLUSH_BELOW] = 0.0
            self._levels.append(
                {
                    "P": P,
                    "FT": np.ascontiguousarray(P[0].T),
                    "PT": np.ascontiguousarray(P.transpose(2, 0, 1).reshape(n, L * n)),
                }
            )
        return self._levels[level]

    def _output_powers(self) -> np.ndarray:
        """``[C, C F, ..., C F^{L-1}]`` transposed side by side, (n, L p)."""
        if self._OT is None:
            P = self._level(0)["P"]
            L, n, p = self.block_length, self.n_states, self.n_outputs
            CP = np.empty((L, p, n))  # C F^i, i = 0..L-1
            CP[0] = self.C
            CP[1:] = np.einsum("pk,ikn->ipn", self.C, P[: L - 1])
            self._OT = np.ascontiguousarray(CP.transpose(2, 0, 1).reshape(n, L * p))
        return self._OT

    def growth(self, levels: int = 2) -> float:
        """Largest spectral norm of the powers F^i used by the first ``levels`` levels.

        The extra rounding error of lifting, relative to the sample recursion, is of the
        order of this number times the machine epsilon.
        """
        return float(
            max(
                np.linalg.norm(self._level(k)["P"], ord=2, axis=(1, 2)).max() for k in range(levels)
            )
        )

    # ---- evaluation --------------------------------------------------------------------
    def _state_recursion(self, x0: np.ndarray, G: np.ndarray, level: int) -> np.ndarray:
        """All states x_1..x_N of x_j = F_l x_{j-1} + g_j (rows of G), F_l = F^(L^level)."""
        L, n = self.block_length, self.n_states
        N = G.shape[0]
        lev = self._level(level)
        if N <= 2 * L:
            X = np.empty((N, n))
            x, FT = x0, lev["FT"]
            for j in range(N):
                x = X[j] = x @ FT + G[j]
            return X
        nb = -(-N // L)
        H = _block_major(G, L, nb)
        self._local(H, lev["FT"])
        ends = self._state_recursion(x0, H[L - 1], level + 1)
        starts = np.vstack([x0[None, :], ends[:-1]])
        X = (starts @ lev["PT"]).reshape(nb, L, n)
        X += H.transpose(1, 0, 2)
        return X.reshape(nb * L, n)[:N]

    @staticmethod
    def _local(H: np.ndarray, FT: np.ndarray) -> None:
        """In place: H[i] <- H[i-1] F^T + H[i] (every block's response from a zero state)."""
        for i in range(1, H.shape[0]):
            H[i] += H[i - 1] @ FT

    def simulate(self, x0, U, samplewise: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y_0..y_{N-1} and the final state x_N from x_0 and inputs u_0..u_{N-1}.

        Parameters
        ----------
        x0 : (n,) array_like
        U : (N, m) array_like
        samplewise : bool
            Evaluate the plain sample recursion instead (reference; slow).

        Returns
        -------
        Y : (N, p) ndarray
        x_N : (n,) ndarray
        """
        x0 = np.asarray(x0, dtype=float).reshape(self.n_states)
        U = np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != self.n_inputs:
            raise ValueError(f"U must have shape (N, {self.n_inputs}), got {U.shape}")
        N, L = U.shape[0], self.block_length
        if samplewise or N < 4 * L:
            return self._simulate_samplewise(x0, U)
        n, p = self.n_states, self.n_outputs
        nb = -(-N // L)
        # sample-major within blocks: row i * nb + b holds sample b L + i, zero-padded at
        # the end (2-D products only: numpy's stacked 3-D matmul is slower for these shapes)
        U2 = _block_major(U, L, nb).reshape(L * nb, -1)
        H = (U2 @ self._BT).reshape(L, nb, n)  # B u, then the local states z_{b, i+1} in place
        Y3 = (U2 @ self._DT).reshape(L, nb, p)
        lev = self._level(0)
        self._local(H, lev["FT"])
        Y3[1:] += (H[: L - 1].reshape((L - 1) * nb, n) @ self._CT).reshape(L - 1, nb, p)
        ends = self._state_recursion(x0, H[L - 1], 1)  # s_1 .. s_nb
        starts = np.vstack([x0[None, :], ends])  # s_0 .. s_nb
        Y = (starts[:nb] @ self._output_powers()).reshape(nb, L, p)
        Y += Y3.transpose(1, 0, 2)
        b, i = divmod(N, L)
        x_end = starts[b] if i == 0 else lev["P"][i - 1] @ starts[b] + H[i - 1, b]
        return Y.reshape(nb * L, p)[:N], x_end

    def _simulate_samplewise(self, x0: np.ndarray, U: np.ndarray):
        Y = U @ self._DT
        FT, BT, CT = self._FT, self._BT, self._CT
        x = x0
        for j in range(U.shape[0]):
            Y[j] += x @ CT
            x = x @ FT + U[j] @ BT
        return Y, x


def _block_major(X: np.ndarray, L: int, nb: int) -> np.ndarray:
    """(L, nb, k) array with ``out[i, b] = X[b L + i]`` (zeros past the end of X)."""
    N, k = X.shape
    out = np.empty((L, nb, k))
    full = N // L
    out[:, :full] = X[: full * L].reshape(full, L, k).transpose(1, 0, 2)
    if full < nb:
        rest = N - full * L
        out[:rest, full] = X[full * L :]
        out[rest:, full] = 0.0
    return out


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


def lifted_realization(
    F,
    B,
    C,
    D,
    max_growth: float = 2.0,
    max_modal_condition: float = 1e8,
    max_growth_fallback: float = 100.0,
):
    """Coordinates in which to lift x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j.

    The given coordinates when the transient growth max_i ||F^i|| is <= ``max_growth``;
    else real modal coordinates (:func:`real_modal_basis`, F normal there) when their
    basis has a condition number <= ``max_modal_condition``; else the given coordinates
    when the growth is <= ``max_growth_fallback``; else the plain sample recursion.

    Returns
    -------
    system : LiftedStateSpace
        In the chosen coordinates z = T^{-1} x.
    T, T_inv : ndarrays or None
        Modal basis and its inverse (None: the given coordinates).
    method : {"lifted", "lifted_modal", "loop"}
    growth : float
        max_i ||F^i|| in the given coordinates.
    """
    system = LiftedStateSpace(F, B, C, D)
    growth = system.growth()
    if growth <= max_growth:
        return system, None, None, "lifted", growth
    modal = real_modal_basis(F)
    cond = np.inf if modal is None else float(np.linalg.cond(modal[0]))
    if cond <= max_modal_condition:
        T, Fm = modal
        T_inv = np.linalg.inv(T)
        return LiftedStateSpace(Fm, T_inv @ B, C @ T, D), T, T_inv, "lifted_modal", growth
    method = "lifted" if growth <= max_growth_fallback else "loop"
    return system, None, None, method, growth
