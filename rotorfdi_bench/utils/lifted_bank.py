"""Block-lifted SISO filter applied to many channels at once (:class:`LiftedFilterBank`).

The lifting of :mod:`rotorfdi_bench.utils.lifted` for one filter and c channels with
their own states: channel-major data, the block-start recursion of all channels
together.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dgemm as _dgemm

from .lifted import LiftedStateSpace, _flush
from .scratch import check_out_array

__all__ = ["LiftedFilterBank"]


class LiftedFilterBank:
    r"""One SISO filter x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j applied to many
    channels at once, each with its own state, evaluated by lifting.

    Channel-major data (c, N). With output blocks of K samples (module docstring) every
    channel's block outputs are :math:`y_b = O s_b + T u_b` with the K x K Toeplitz
    matrix T of the impulse response, so the filter costs one product of (c N / K, K) by
    (K, K) plus the block-start recursion, which runs for all channels together with the
    block-diagonal transition :math:`I_c \otimes F^K` (about 2 K + 4 n (1 + n c / K)
    flops per channel sample). Equal to the sample recursion to rounding (not bit for
    bit); use a realisation whose F is normal (e.g. :func:`real_modal_basis`).

    Parameters
    ----------
    F : (n, n) array_like
        Float64 or extended precision (numpy.longdouble; the lifted matrices are then
        computed in it and rounded once).
    B : (n,) array_like
    C : (n,) array_like
    D : float
    output_block : int
        K (>= 1).
    """

    def __init__(self, F, B, C, D, output_block: int = 16):
        # the lifted matrices are computed in the precision of the arguments (e.g.
        # numpy.longdouble: rounded once to float64, for poles close to 1 whose powers
        # and Markov parameters are sensitive to the rounding of F), then used in float64
        F = np.asarray(F)
        dtype = np.result_type(F, np.float64)
        F = F.astype(dtype)
        n = F.shape[0]
        if F.shape != (n, n):
            raise ValueError(f"F must be square, got {F.shape}")
        B = np.asarray(B).astype(dtype).reshape(n)
        C = np.asarray(C).astype(dtype).reshape(n)
        D = np.asarray(D).astype(dtype).reshape(())
        if int(output_block) != output_block or int(output_block) < 1:
            raise ValueError(f"output_block must be an integer >= 1, got {output_block!r}")
        K = self.output_block = int(output_block)
        self.n_states = n
        P = np.empty((K + 1, n, n), dtype=dtype)
        P[0] = np.eye(n)
        for i in range(1, K + 1):
            P[i] = _flush(P[i - 1] @ F)
        h = np.array([C @ P[i] @ B for i in range(K)])  # Markov parameters
        T = np.zeros((K, K), dtype=dtype)  # y_i = sum_j T[i, j] u_j within a block
        for i in range(K):
            T[i, i] = D
            T[i, :i] = h[:i][::-1]
        self._TT = np.ascontiguousarray(T.T, dtype=float)
        self._WT = np.ascontiguousarray(np.stack([P[K - 1 - j] @ B for j in range(K)]), float)
        self._OT = np.ascontiguousarray(np.stack([C @ P[i] for i in range(K)]).T, float)
        self._FK = P[K].astype(float)
        self.F, self.B, self.C, self.D = F.astype(float), B.astype(float), C.astype(float), float(D)
        self._recursions: dict[int, LiftedStateSpace] = {}

    def _recursion(self, c: int) -> LiftedStateSpace:
        """Block-start recursion of c channels: states side by side, c n wide."""
        if c not in self._recursions:
            Fc = np.kron(np.eye(c), self._FK)
            z = np.zeros((Fc.shape[0], 1))
            self._recursions[c] = LiftedStateSpace(Fc, z, z.T, np.zeros((1, 1)), output_block=1)
        return self._recursions[c]

    def process(
        self, U: np.ndarray, x0: np.ndarray, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Outputs (c, N) and final states (c, n) for inputs U (c, N) from states x0 (c, n).

        ``out``: an optional C-contiguous float64 (c, N) array written with the outputs
        and returned (a reused work array: no new memory per call).
        """
        U = np.asarray(U, dtype=float)
        c, N = U.shape
        n, K = self.n_states, self.output_block
        x = np.array(x0, dtype=float).reshape(c, n)
        Y = np.empty((c, N)) if out is None else check_out_array(out, (c, N))
        nf = N // K if N >= 4 * K else 0
        if nf:
            # every channel's blocks as rows of one 2-D array (c nf, K): one product each
            Ub = U[:, : nf * K].reshape(c * nf, K)  # a view when U holds whole blocks
            whole = nf * K == N
            Yb = Y.reshape(c * nf, K) if whole else np.empty((c * nf, K))
            np.matmul(Ub, self._TT, out=Yb)
            # W u_b by block: (c, nf, n) -> (nf, c n)
            G = (Ub @ self._WT).reshape(c, nf, n).transpose(1, 0, 2).reshape(nf, c * n)
            ends = self._recursion(c)._state_recursion(x.reshape(c * n), G, 1)
            starts = np.empty((c, nf, n))  # channel-major block starts
            starts[:, 0] = x
            starts[:, 1:] = ends[:-1].reshape(nf - 1, c, n).transpose(1, 0, 2)
            # Yb += starts O^T in place (Fortran views of the row-major arrays)
            _dgemm(1.0, self._OT.T, starts.reshape(c * nf, n).T, beta=1.0, c=Yb.T,
                   overwrite_c=1)
            if not whole:
                Y[:, : nf * K] = Yb.reshape(c, nf * K)
            x = ends[-1].reshape(c, n)
        FT = self.F.T
        for j in range(nf * K, N):  # the rest, sample by sample (all channels at once)
            u = U[:, j]
            Y[:, j] = x @ self.C + self.D * u
            x = x @ FT + u[:, None] * self.B[None, :]
        return Y, x
