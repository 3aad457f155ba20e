r"""Block-lifted evaluation of discrete linear state-space recursions.

The recursion of a discrete LTI system

.. math::

    x_{j+1} = F x_j + B u_j, \qquad y_j = C x_j + D u_j, \qquad j = 0, \dots, N-1,

costs two matrix-vector products per sample; evaluated sample by sample in Python it
runs at about 0.1 M samples/s whatever the size. :class:`LiftedStateSpace` evaluates
it with a few matrix-matrix products (BLAS-3) instead. The samples are cut into output
blocks of K (``output_block``); with :math:`s_b = x_{bK}` the state at the start of
block b and :math:`u_b = [u_{bK}; \dots; u_{bK+K-1}]` its stacked inputs,

.. math::

    y_b = O s_b + T u_b, \qquad s_{b+1} = F^K s_b + W u_b,

with :math:`O = [C; C F; \dots; C F^{K-1}]`, the block lower-triangular Toeplitz matrix
T of the Markov parameters (D on its diagonal, :math:`C F^{i-1-j} B` below) and
:math:`W = [F^{K-1} B, \dots, F B, B]`. Because the samples are stored sample-major,
the stacked inputs of all blocks are a reshape of U (no copy), and
:math:`[W u_b, T u_b]` of all blocks is one product of (N/K, K m) by (K m, n + K p);
the outputs need one more, :math:`O s_b`. The block-start recursion (transition
:math:`F^K`) is lifted again with blocks of L (``block_length``): the local responses of
all blocks advance together (L - 1 products with the whole set of blocks at once), the
block starts of that level form the same problem with :math:`F^{K L}`, and so on, so a
signal of N samples needs about :math:`L \log_L (N / K)` Python-level steps instead of
N. About :math:`2 (m n + n p + K m p) + 4 n^2 / K` flops per sample (n = 16, m = p = 8,
K = 4: 1280; 1152 with T's zero blocks left out, :mod:`~rotorfdi_bench.utils.toeplitz`;
at the 25-39 Gflop/s of single-threaded dgemm for these shapes a 0.4 ms floor for
10 000 samples, 0.6 ms measured: the small products of the levels, numpy's per-call
cost). ``simulate(..., work=...)`` takes reused work memory (page faults of fresh
memory once doubled the oracle's time).

Rounding: every term is a sum of the same products as in the sample recursion, but
grouped differently, so results agree with it to a few ulps times the transient
growth :math:`\max_i \lVert F^i \rVert` (see :meth:`LiftedStateSpace.growth`); they are
not bit-identical, and different block boundaries (streaming) give results equal to
that accuracy, not bit for bit. The powers of F are bounded (stable F), so long signals
do not drift: every block start comes from the exact block recursion, not from an
accumulated product. For strongly non-normal F use coordinates in which F is normal
(:func:`real_modal_basis`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dgemm as _dgemm

from .modal import real_modal_basis
from .scratch import check_out_array, copy_rows
from .toeplitz import toeplitz_groups, toeplitz_product

__all__ = [
    "LiftedStateSpace",
    "real_modal_basis",
    "lifted_realization",
]

#: Entries of the powers of F below this are set to 0: their products with states
#: underflow into subnormal numbers, whose arithmetic is up to 100 times slower, and they
#: contribute less than 1e-150 of the state they multiply (an absolute error far below
#: any rounding error of the outputs).
_FLUSH_BELOW = 1e-150


def _flush(M: np.ndarray) -> np.ndarray:
    M[np.abs(M) < _FLUSH_BELOW] = 0.0
    return M


class _Bump:
    """Consecutive views of one flat float64 work array (the levels of a recursion)."""

    __slots__ = ("buf", "pos")

    def __init__(self, buf: np.ndarray) -> None:
        self.buf, self.pos = buf, 0

    def take(self, size: int) -> np.ndarray:
        view = self.buf[self.pos : self.pos + size]
        if view.size != size:
            raise RuntimeError("lifted work memory too small (internal error)")
        self.pos += size
        return view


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
        Blocks L of the block-start recursions (>= 2).
    output_block : int
        Samples per output block K (>= 1): the Toeplitz product costs 2 K m p flops per
        sample, the block-start recursion about 4 n^2 / K; 4 suits n = 16, m = 10,
        p = 8. Signals shorter than ``4 K`` samples are evaluated by the plain sample
        recursion (lifting would not pay off).
    """

    def __init__(self, F, B, C, D, block_length: int = 8, output_block: int = 4):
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
        if int(block_length) != block_length or int(block_length) < 2:
            raise ValueError(f"block_length must be an integer >= 2, got {block_length!r}")
        if int(output_block) != output_block or int(output_block) < 1:
            raise ValueError(f"output_block must be an integer >= 1, got {output_block!r}")
        self.F, self.B, self.C, self.D = F, B, C, D
        self.block_length = int(block_length)
        self.output_block = int(output_block)
        self.n_states, self.n_inputs, self.n_outputs = n, B.shape[1], C.shape[0]
        self._FT = np.ascontiguousarray(F.T)
        self._BT = np.ascontiguousarray(B.T)
        self._CT = np.ascontiguousarray(C.T)
        self._DT = np.ascontiguousarray(D.T)
        self._levels: list[dict] = []  # block-start recursions: F^K, F^(K L), ...
        self._P = None
        self._block: dict[int, dict] = {}  # by the first input used (the rest are zero)

    # ---- cached matrices ----------------------------------------------------------------
    def _powers(self) -> np.ndarray:
        """F^0 .. F^K, (K + 1, n, n)."""
        if self._P is None:
            K, n = self.output_block, self.n_states
            P = np.empty((K + 1, n, n))
            P[0] = np.eye(n)
            for i in range(1, K + 1):
                P[i] = _flush(P[i - 1] @ self.F)
            self._P = P
        return self._P

    def _block_matrices(self, first_input: int = 0) -> dict:
        """Lifted matrices of the output blocks for the inputs ``first_input`` .. m - 1
        (transposed for row-vector states): ``WTT = [W^T, T^T]`` (K m', n + K p),
        ``OT = O^T`` (n, K p)."""
        if first_input not in self._block:
            K, n, p = self.output_block, self.n_states, self.n_outputs
            B, D = self.B[:, first_input:], self.D[:, first_input:]
            m = B.shape[1]
            P = self._powers()
            PB = P[:K] @ B  # F^j B, j = 0..K-1
            WTT = np.zeros((K * m, n + K * p))
            for j in range(K):  # input j of a block
                WTT[j * m : (j + 1) * m, :n] = PB[K - 1 - j].T
                WTT[j * m : (j + 1) * m, n + j * p : n + (j + 1) * p] = D.T
                for i in range(j + 1, K):  # its effect on output i of the block
                    WTT[j * m : (j + 1) * m, n + i * p : n + (i + 1) * p] = (
                        self.C @ PB[i - 1 - j]
                    ).T
            OT = np.concatenate([(self.C @ P[i]).T for i in range(K)], axis=1)
            TT = np.ascontiguousarray(WTT[:, n:])
            self._block[first_input] = {
                "WTT": WTT,
                "WT": np.ascontiguousarray(WTT[:, :n]),
                "TT": TT,
                "TTg": toeplitz_groups(TT, K, m, p),  # without its zero blocks
                "OT": np.ascontiguousarray(OT),
            }
        return self._block[first_input]

    def _level(self, level: int) -> dict:
        """Level l >= 1 of the block-start recursion, transition F_l = F^(K L^(l-1)):
        ``P[i] = F_l^(i+1)``, i = 0..L-1, and ``PT = [P_0^T, ..., P_{L-1}^T]`` (n, L n)."""
        L, n = self.block_length, self.n_states
        while len(self._levels) < level:
            if self._levels:
                base = self._levels[-1]["P"][-1]
            else:
                base = self._powers()[-1]
            P = np.empty((L, n, n))
            P[0] = base
            for i in range(1, L):
                P[i] = P[i - 1] @ base
            _flush(P)
            self._levels.append(
                {
                    "P": P,
                    "FT": np.ascontiguousarray(P[0].T),
                    "F": np.asfortranarray(P[0]),
                    "PT": np.ascontiguousarray(P.transpose(2, 0, 1).reshape(n, L * n)),
                }
            )
        return self._levels[level - 1]

    def transient_powers(self, levels: int = 2, block: int = 16) -> list[np.ndarray]:
        """The powers F^1 .. F^(``block`` ** ``levels``) that :meth:`growth` and
        :meth:`growth_bounds` measure: per level l a (``block``, n, n) stack of
        B_l^1 .. B_l^block, B_1 = F and B_(l+1) = B_l^block."""
        n = self.n_states
        stacks, base = [], self.F
        for _ in range(levels):
            P = np.empty((block, n, n))
            P[0] = base
            for i in range(1, block):
                P[i] = P[i - 1] @ base
            stacks.append(P)
            base = P[-1]
        return stacks

    def growth(self, levels: int = 2, block: int = 16, powers=None) -> float:
        """Largest spectral norm of the powers F^i, i = 1 .. ``block`` ** ``levels``
        (by default up to F^256); ``powers``: those of :meth:`transient_powers` (same
        ``levels`` and ``block``) when already computed.

        The extra rounding error of lifting, relative to the sample recursion, is of the
        order of this number times the machine epsilon: the lifted matrices are built
        from powers in this range (and, for a stable F, smaller powers beyond it).
        """
        best = 0.0
        for P in self.transient_powers(levels, block) if powers is None else powers:
            best = max(best, float(np.linalg.norm(P, ord=2, axis=(1, 2)).max()))
        return best

    def growth_bounds(self, levels: int = 2, block: int = 16,
                      powers=None) -> tuple[float, float]:
        """Bounds ``(lower, upper)`` of :meth:`growth` without its singular value
        decompositions (the same powers, ``powers`` as there): the largest column norm
        and the largest Frobenius norm of the powers (||P e_j|| <= ||P||_2 <= ||P||_F)."""
        lower = upper = 0.0
        for P in self.transient_powers(levels, block) if powers is None else powers:
            col2 = np.einsum("kij,kij->kj", P, P)  # squared column norms of every power
            lower = max(lower, float(np.sqrt(col2.max())))
            upper = max(upper, float(np.sqrt(col2.sum(axis=1).max())))
        return lower, upper

    # ---- evaluation --------------------------------------------------------------------
    def _work_size(self, N: int) -> int:
        """Float64 elements of work memory for the block-start recursion of N steps
        (:meth:`_recursion`: at each level the position-major local responses and the
        states, the block ends one level up)."""
        L, n = self.block_length, self.n_states
        size = 0
        while N > 2 * L:
            nb = -(-N // L)
            size += L * nb * n + (nb * L + 1) * n
            N = nb
        return size + (N + 1) * n

    def _state_recursion(self, x0: np.ndarray, G: np.ndarray, level: int) -> np.ndarray:
        """All states x_1..x_N of x_j = F_l x_{j-1} + g_j (rows of G), F_l of ``level``
        (a view of a work array of its own; see :meth:`_recursion`)."""
        N = G.shape[0]
        mem = _Bump(np.empty(self._work_size(N)))
        return self._recursion(np.asarray(x0, dtype=float), G, level, mem)[1:]

    def _recursion(self, x0: np.ndarray, G: np.ndarray, level: int, mem: _Bump) -> np.ndarray:
        """``[x_0; x_1; ...; x_N]`` (N + 1, n), a view of ``mem``, of x_j = F_l x_{j-1} + g_j
        (rows of G), F_l of ``level``.

        Blocks of L: the local responses of all blocks advance together, position by
        position (the data stored position-major, so that every step is one in-place
        BLAS product-and-add, ``dgemm`` with beta = 1, on contiguous memory), the block
        ends form the same problem one level up, and the states follow from the block
        starts by one more product-and-add. Every operation and its operands' shapes are
        those of the time-major evaluation with separate products and additions (the
        same sums in the same order: with the same BLAS the results are the same bits;
        tested); the data movements between the two layouts copy rows of n doubles as
        single items (:func:`~rotorfdi_bench.utils.scratch.copy_rows`).
        """
        L, n = self.block_length, self.n_states
        N = G.shape[0]
        if N <= 2 * L:
            FT = self._level(level)["FT"]
            S = mem.take((N + 1) * n).reshape(N + 1, n)
            S[0] = x = x0
            for j in range(N):
                x = S[j + 1] = x @ FT + G[j]
            return S
        nb = -(-N // L)
        full = N // L
        Hp = mem.take(L * nb * n).reshape(L, nb, n)  # Hp[i, b]: block b, position i
        S = mem.take((nb * L + 1) * n).reshape(nb * L + 1, n)
        copy_rows(Hp.transpose(1, 0, 2)[:full], G[: full * L].reshape(full, L, n))
        if full < nb:
            rest = N - full * L
            Hp[:rest, full] = G[full * L :]
            Hp[rest:, full] = 0.0
        self._advance_blocks(x0, Hp, level, S, mem)
        return S[: N + 1]

    def _advance_blocks(self, x0: np.ndarray, Hp: np.ndarray, level: int, S: np.ndarray,
                        mem: _Bump) -> None:
        """``S`` (nb L + 1, n) = [x0; the states of all blocks, sample-major] from the local
        responses ``Hp`` (L, nb, n) position-major at ``level``: Hp advanced position by
        position in place, the block ends one level up, then F_l^(i+1) s_b + Hp."""
        L, (_, nb, n) = self.block_length, Hp.shape
        lev = self._level(level)
        Fl = lev["F"]  # F_l, Fortran order: Hp[i] <- Hp[i - 1] F_l^T + Hp[i] in place
        prev, *rest = Hp.transpose(0, 2, 1)  # the Hp[i].T
        for cur in rest:  # (beta, c, trans_a, trans_b, overwrite_c) by position: faster
            _dgemm(1.0, Fl, prev, 1.0, cur, 0, 0, 1)
            prev = cur
        E = self._recursion(x0, Hp[L - 1], level + 1, mem)  # [x0; block ends]
        S[0] = x0
        X = S[1:].reshape(nb, L * n)
        copy_rows(X.reshape(nb, L, n), Hp.transpose(1, 0, 2))
        # X <- starts PT + Hp (F_l^(i+1) s_b side by side), the product added in place
        _dgemm(1.0, lev["PT"].T, E[:-1].T, 1.0, X.T, 0, 0, 1)

    def _block_ends(self, x0: np.ndarray, Ub: np.ndarray, WT: np.ndarray, work) -> np.ndarray:
        """``[x0; s_1; ...; s_nf]`` (nf + 1, n): the output-block starts of
        s_{b+1} = F^K s_b + W u_b, from the stacked inputs ``Ub`` (nf, K m') and W^T.

        Level 1 of :meth:`_recursion` in (reused) work memory, the local responses
        G = U_b W^T written straight into their position-major places (one product per
        block position, no copy of G); the result starts with x0 (the outputs O s_b of
        all blocks are one product). A view of ``work`` (a ScratchBuffer) when given.
        """
        L, n = self.block_length, self.n_states
        N, Km = Ub.shape
        size = self._work_size(N)
        mem = _Bump(np.empty(size) if work is None else work.get(size))
        if N <= 2 * L:
            G = np.matmul(Ub, WT)
            return self._recursion(x0, G, 1, mem)
        nb = -(-N // L)
        full = N // L
        rest = N - full * L
        Hp = mem.take(L * nb * n).reshape(L, nb, n)  # Hp[i, b]: block b, position i
        S = mem.take((nb * L + 1) * n).reshape(nb * L + 1, n)
        np.matmul(Ub[: full * L].reshape(full, L, Km).transpose(1, 0, 2), WT, out=Hp[:, :full])
        if rest:
            np.matmul(Ub[full * L :], WT, out=Hp[:rest, full])
            Hp[rest:, full] = 0.0
        self._advance_blocks(x0, Hp, 1, S, mem)
        return S[: N + 1]

    def simulate(
        self, x0, U, samplewise: bool = False, first_input: int = 0, out=None, work=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y_0..y_{N-1} and the final state x_N from x_0 and inputs u_0..u_{N-1}.

        The whole output blocks are lifted (module docstring); the last N mod K samples
        continue by the sample recursion from the last block start.

        Parameters
        ----------
        x0 : (n,) array_like
        U : (N, m - first_input) array_like
            Inputs ``first_input`` .. m - 1; the first ``first_input`` inputs are zero
            (e.g. an absent control input: no copy with zero columns, fewer flops).
        samplewise : bool
            Evaluate the plain sample recursion instead (reference; slow).
        first_input : int
            In [0, m].
        out : (N, p) C-contiguous float64 ndarray, optional
            Written with Y and returned (e.g. a block of a larger output: no copy).
        work : ScratchBuffer, optional
            Reused work memory for the block-start recursion
            (:class:`~rotorfdi_bench.utils.scratch.ScratchBuffer`, e.g. one per filter):
            no fresh memory, so no page faults, per call. The same results with or
            without it.

        Returns
        -------
        Y : (N, p) ndarray
            ``out`` when given.
        x_N : (n,) ndarray
        """
        x0 = np.asarray(x0, dtype=float).reshape(self.n_states)
        U = np.asarray(U, dtype=float)
        first = int(first_input)
        if not 0 <= first <= self.n_inputs:
            raise ValueError(f"first_input must lie in [0, {self.n_inputs}], got {first_input!r}")
        m = self.n_inputs - first
        if U.ndim != 2 or U.shape[1] != m:
            raise ValueError(f"U must have shape (N, {m}), got {U.shape}")
        if out is not None:
            check_out_array(out, (U.shape[0], self.n_outputs))
        return self.simulate_unchecked(x0, U, samplewise, first, out, work)

    def simulate_unchecked(self, x0: np.ndarray, U: np.ndarray, samplewise: bool = False,
                           first_input: int = 0, out=None, work=None) -> tuple:
        """:meth:`simulate` (the same results; signals shorter than 4 K samples, or
        ``samplewise``, by the sample recursion) without the argument checks, for a caller
        that made them (the scheduled filter: a run per ~12 samples on a run-up)."""
        N, K, p, first = U.shape[0], self.output_block, self.n_outputs, first_input
        m = self.n_inputs - first
        if samplewise or N < 4 * K:
            return self._simulate_samplewise(x0, U, first, out=out)
        blk = self._block_matrices(first)
        nf = N // K  # whole output blocks
        Ub = U[: nf * K].reshape(nf, K * m)  # u_b of every block (a view)
        Y = np.empty((N, p)) if out is None else out
        Ym = Y[: nf * K].reshape(nf, K * p)
        toeplitz_product(Ub, blk["TT"], blk.get("TTg"), K, Ym)  # T u_b of every block
        S = self._block_ends(x0, Ub, blk["WT"], work)  # s_0 = x0, s_1 .. s_nf
        # + O s_b in place (Fortran views of the row-major arrays)
        _dgemm(1.0, blk["OT"].T, S[:-1].T, 1.0, Ym.T, 0, 0, 1)
        x_end = S[-1].copy()
        if nf * K < N:
            _, x_end = self._simulate_samplewise(x_end, U[nf * K :], first, out=Y[nf * K :])
        return Y, x_end

    def _simulate_samplewise(self, x0: np.ndarray, U: np.ndarray, first_input: int = 0,
                             out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The sample recursion (short signals, the rest after the last whole block, and
        the reference), written into ``out`` when given. ``np.dot`` of a vector and a
        matrix is the BLAS product of ``@`` (the same bits; tested) at less overhead per
        call, which is what a loop over samples pays for: the speed-scheduled oracle runs
        here on a run-up, where the table entry changes every ~12 samples."""
        Y = np.matmul(U, self._DT[first_input:], out=out)
        FT, BT, CT = self._FT, self._BT[first_input:], self._CT
        dot, add = np.dot, np.add
        x = x0
        for j, u in enumerate(U):
            row = Y[j]
            add(row, dot(x, CT), out=row)
            x = dot(x, FT) + dot(u, BT)
        return Y, x


def lifted_realization(
    F,
    B,
    C,
    D,
    max_growth: float = 2.0,
    max_modal_condition: float = 1e8,
    max_growth_fallback: float = 100.0,
    exact_growth: bool = True,
):
    """Coordinates in which to lift x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j.

    The given coordinates when the transient growth max_i ||F^i|| is <= ``max_growth``;
    else real modal coordinates (:func:`real_modal_basis`, F normal there) when their
    basis has a condition number <= ``max_modal_condition``; else the given coordinates
    when the growth is <= ``max_growth_fallback``; else the plain sample recursion.

    With ``exact_growth=False`` the comparisons with ``max_growth`` use the bounds of
    :meth:`LiftedStateSpace.growth_bounds` when they decide with a relative margin of
    1e-9 (the growth's singular value decompositions are most of the cost of a new
    realisation: 0.8 of 1.2 ms for the oracle's 16 states), else the growth itself: the
    same choice, always; ``growth`` is then the deciding bound (the lower one when the
    growth is above ``max_growth``, the upper one when below) unless the fallback needs
    the value itself.

    Returns
    -------
    system : LiftedStateSpace
        In the chosen coordinates z = T^{-1} x.
    T, T_inv : ndarrays or None
        Modal basis and its inverse (None: the given coordinates).
    method : {"lifted", "lifted_modal", "loop"}
    growth : float
        max_i ||F^i|| in the given coordinates (or a bound, see ``exact_growth``).
    """
    system = LiftedStateSpace(F, B, C, D)
    powers = system.transient_powers()  # for the bounds and the growth alike
    exact = True
    if exact_growth:
        growth = system.growth(powers=powers)
    else:
        lower, upper = system.growth_bounds(powers=powers)
        if upper <= max_growth * (1.0 - 1e-9):
            growth, exact = upper, False
        elif lower > max_growth * (1.0 + 1e-9):
            growth, exact = lower, False
        else:
            growth = system.growth(powers=powers)
    if growth <= max_growth:
        return system, None, None, "lifted", growth
    modal = real_modal_basis(F)
    cond = np.inf if modal is None else float(np.linalg.cond(modal[0]))
    if cond <= max_modal_condition:
        T, Fm = modal
        T_inv = np.linalg.inv(T)
        return LiftedStateSpace(Fm, T_inv @ B, C @ T, D), T, T_inv, "lifted_modal", growth
    if not exact:  # a lower bound above max_growth: the fallback needs the value
        growth = system.growth(powers=powers)
    method = "lifted" if growth <= max_growth_fallback else "loop"
    return system, None, None, method, growth


def __getattr__(name: str):
    # LiftedFilterBank moved to lifted_bank (it builds on LiftedStateSpace): still found
    # here, e.g. by pickles of fitted detectors that name this module
    if name == "LiftedFilterBank":
        from .lifted_bank import LiftedFilterBank

        return LiftedFilterBank
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
