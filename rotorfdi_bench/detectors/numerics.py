"""Deterministic, well-conditioned building blocks for observer designs.

Why this module exists (issue 8): two steps of the UIO design amplified round-off so
much that its threshold changed with the BLAS thread count.

1. **Pole placement with repeated poles.** The rotor is isotropic at zero speed, so
   every target pole of the paper's rule appears twice (x and y planes). With several
   outputs the poles do not determine the gain; ``scipy.signal.place_poles``
   (Yang-Tits) starts from one eigenvector per pole built from the same kernel for
   both copies, i.e. from a *singular* eigenvector matrix, and round-off decides how
   the degeneracy is resolved: the poles stay exact, the eigenvectors (and the
   residual) do not. :func:`assign_observer_poles` replaces it by a smooth, canonical
   choice.
2. **An ill-conditioned realisation.** A UIO that moves weakly observable modes of TA
   has very large gains, and its error dynamics F are highly non-normal in the design
   coordinates: the sample recursion z' = F z + K y then loses most significant
   digits to cancellation. The input-output map itself is well conditioned (Hankel
   singular values of similar size): realised in the eigenvector coordinates of the
   placement (F = Lambda exactly, the large gains never cancel) and balanced
   (:func:`balanced_realization`), the residual keeps its accuracy.

Pole assignment (:func:`assign_observer_poles`). For the observer gain K of
F = A - K C with prescribed eigenvalues, work on the dual: every
closed-loop eigenvector matrix X and gain G = K^T obey the Sylvester equation

.. math::

    A^T X - X \\Lambda^T = C^T W, \\qquad G = W X^{-1}, \\qquad
    F = X^{-T} \\Lambda X^{T},

for a real ``target_matrix`` Lambda with the target eigenvalues and any W (p, n)
that makes X invertible. X depends linearly on W, so the admissible eigenvector
matrices form a linear subspace. The choice: the X of that subspace closest (Frobenius)
to the identity - F as close as possible to Lambda in the design coordinates - then
``n_refine`` steps that replace the reference by the orthogonal polar factor of X and
project again (alternating projections between the subspace and the orthogonal
matrices; they lower cond(X), i.e. make the placement robust). Every step is a smooth
function of (A, C): a least-squares projection and a polar factor, no eigenvector
choice, no iteration count that depends on the data. Repeated targets need no special
case: repeated 2 x 2 blocks in Lambda.

:func:`pole_target_matrix` builds Lambda in modal coordinates: a target pair
sigma +- i omega_d on the state pair (i, n/2 + i) (modal position i scaled by its
natural frequency, modal velocity i) as ``[[0, w], [-w, 2 sigma]]`` with
w = abs(sigma + i omega_d), the form of the scaled plant's own modal block
``[[0, omega], [-omega, -2 zeta omega]]``. X = I would mean F = Lambda: with the target
rule "plant poles with 10 times the real part" the error dynamics would be the plant's
own modal blocks with 10 times the damping.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

__all__ = [
    "PoleAssignment",
    "pole_target_matrix",
    "modal_pairs",
    "assign_observer_poles",
    "balanced_realization",
    "place_free_modes",
    "ErrorCoordinates",
    "DEFAULT_REFINE_STEPS",
]

#: Refinement steps of :func:`assign_observer_poles`: a fixed count (a data-dependent
#: stopping rule would make the result jump); enough to bring cond(X) of the 8-sensor
#: UIO within a factor of about 10 of what Yang-Tits reaches, and to compute its poles
#: to the accuracy the tests require.
DEFAULT_REFINE_STEPS = 6


def modal_pairs(n_states: int) -> list[tuple[int, int]]:
    """State index pairs (i, n/2 + i) of x = [eta; eta'] (modal position, velocity)."""
    if n_states % 2:
        raise ValueError(f"n_states must be even for modal pairs, got {n_states}")
    half = n_states // 2
    return [(i, half + i) for i in range(half)]


def _target_blocks(target: ArrayLike) -> tuple[list[tuple[complex, complex]], list[float]]:
    """Conjugate pairs (sorted by modulus) and real targets (descending) of ``target``."""
    t = np.asarray(target, dtype=complex).ravel()
    upper = t[t.imag > 0]
    lower = t[t.imag < 0]
    if not np.allclose(np.sort_complex(upper), np.sort_complex(np.conj(lower)), rtol=1e-12):
        raise ValueError("target poles must come in complete complex-conjugate pairs")
    pairs = [(z, np.conj(z)) for z in sorted(upper, key=lambda z: (abs(z), z.imag))]
    reals = sorted(t[t.imag == 0].real.tolist(), reverse=True)
    return pairs, reals


def pole_target_matrix(target: ArrayLike, n_states: int,
                       pairs: list[tuple[int, int]] | None = None) -> np.ndarray:
    """Real (n, n) matrix whose eigenvalues are ``target``, block by block.

    Parameters
    ----------
    target : (n,) array_like of complex
        Target eigenvalues (1/s); complex ones in conjugate pairs.
    n_states : int
    pairs : list of (int, int) or None
        State index pairs that receive the 2 x 2 blocks, in order of increasing target
        modulus (e.g. :func:`modal_pairs`). None: consecutive pairs (0, 1), (2, 3), ...
        and a trailing 1 x 1 block for an odd number of real targets.

    Returns
    -------
    Lambda : (n, n) ndarray
        Complex pair sigma +- i omega_d -> ``[[0, w], [-w, 2 sigma]]``, w the modulus;
        two real targets a, b < 0 -> ``[[0, w], [-w, a + b]]``, w = sqrt(a b) (the same
        companion-like form); otherwise a diagonal block.
    """
    t = np.asarray(target, dtype=complex).ravel()
    if t.size != n_states:
        raise ValueError(f"{t.size} target poles given for {n_states} states")
    conj_pairs, reals = _target_blocks(t)
    blocks: list[tuple[complex, complex] | tuple[float]] = list(conj_pairs)
    reals = list(reals)
    while len(reals) >= 2:
        blocks.append((reals.pop(0) + 0j, reals.pop(0) + 0j))
    single = reals[0] if reals else None
    blocks.sort(key=lambda zz: abs(zz[0] * zz[1]))
    if pairs is None:
        pairs = [(2 * k, 2 * k + 1) for k in range(len(blocks))]
    elif single is not None:
        raise ValueError("an odd number of real target poles cannot fill state pairs")
    if len(pairs) != len(blocks):
        raise ValueError(f"{len(blocks)} target blocks for {len(pairs)} state pairs")
    Lam = np.zeros((n_states, n_states))
    for (i, j), (z1, z2) in zip(pairs, blocks, strict=True):
        trace, det = float((z1 + z2).real), float((z1 * z2).real)
        if det > 0 and (z1.imag != 0 or trace < 0):
            w = np.sqrt(det)
            Lam[i, j], Lam[j, i], Lam[j, j] = w, -w, trace
        else:  # two real targets of which one is >= 0: diagonal block
            Lam[i, i], Lam[j, j] = z1.real, z2.real
    if single is not None:
        Lam[n_states - 1, n_states - 1] = single
    return Lam


class PoleAssignment(NamedTuple):
    """Result of :func:`assign_observer_poles`: F = A - K C = X^-T Lambda X^T, K^T X = W."""

    K: np.ndarray
    X: np.ndarray
    W: np.ndarray
    target_matrix: np.ndarray
    eigenvector_condition: float


def assign_observer_poles(
    A: np.ndarray, C: np.ndarray, target_matrix: np.ndarray, n_refine: int = DEFAULT_REFINE_STEPS
) -> PoleAssignment:
    """Observer gain K with eig(A - K C) = eig(``target_matrix``), canonical and robust.

    See the module docstring for the parametrisation and the choice of eigenvectors.

    Parameters
    ----------
    A : (n, n) ndarray
        System matrix (1/s), in the coordinates whose identity is the reference.
    C : (p, n) ndarray
        Output matrix (full row rank).
    target_matrix : (n, n) ndarray
        Real Lambda with the target eigenvalues, none of them an eigenvalue of A.
    n_refine : int
        Alternating-projection steps towards an orthogonal eigenvector matrix (>= 0).

    Returns
    -------
    PoleAssignment
        K (n, p); X, W (n, n), (p, n) with A^T X - X Lambda^T = C^T W and K^T X = W; so
        xi = X^T e obeys xi' = Lambda xi + W^T (C e) for e' = (A - K C) e; cond(X).

    Raises
    ------
    ValueError
        A target is (numerically) an eigenvalue of A - such a mode must be kept, not
        placed - or no invertible eigenvector matrix exists (pair not observable).
    """
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    Lam = np.asarray(target_matrix, dtype=float)
    n, p = A.shape[0], C.shape[0]
    if Lam.shape != (n, n) or C.shape[1] != n:
        raise ValueError(f"shapes A {A.shape}, C {C.shape}, target_matrix {Lam.shape} differ")
    if int(n_refine) != n_refine or n_refine < 0:
        raise ValueError(f"n_refine must be an integer >= 0, got {n_refine!r}")
    # column-major vec: (I kron A^T - Lambda kron I) vec X = (I kron C^T) vec W
    lam_a, mu = np.linalg.eigvals(A), np.linalg.eigvals(Lam)
    gap = np.abs(lam_a[:, None] - mu[None, :]) / np.maximum(np.abs(mu), 1.0)[None, :]
    if gap.min() <= 1e-9:
        raise ValueError("a target pole coincides with an eigenvalue of A (keep that mode)")
    # the columns of X couple only within the blocks of Lambda: one small Sylvester
    # system per block, (I kron A^T - Lambda_bb kron I) vec X_b = (I kron C^T) vec W_b
    blocks = _diagonal_blocks(Lam)
    bases = []
    for idx in blocks:
        m = idx.size
        sylvester = np.kron(np.eye(m), A.T) - np.kron(Lam[np.ix_(idx, idx)], np.eye(n))
        basis = np.linalg.solve(sylvester, np.kron(np.eye(m), C.T))  # vec X_b = basis vec W_b
        Q, R = np.linalg.qr(basis)
        bases.append((idx, basis, Q, R))
    X = np.empty((n, n))
    W = np.empty((p, n))
    reference = np.eye(n)
    for step in range(int(n_refine) + 1):
        for idx, basis, Q, R in bases:
            # least-squares projection of the reference columns onto the admissible ones
            w = sla.solve_triangular(R, Q.T @ reference[:, idx].ravel(order="F"))
            X[:, idx] = (basis @ w).reshape(n, idx.size, order="F")
            W[:, idx] = w.reshape(p, idx.size, order="F")
        if step < n_refine:
            U, _, Vt = np.linalg.svd(X)
            reference = U @ Vt  # orthogonal polar factor of X
    cond = float(np.linalg.cond(X))
    if not cond < 1e14:
        raise ValueError(
            f"pole assignment failed: eigenvector matrix singular (cond {cond:.3g}); "
            "the pair (A, C) is not observable enough for these targets"
        )
    G = np.linalg.solve(X.T, W.T).T  # G = W X^-1
    return PoleAssignment(G.T, X, W, Lam, cond)


def _diagonal_blocks(M: np.ndarray) -> list[np.ndarray]:
    """Index sets of the diagonal blocks of M (connected components of its pattern)."""
    n = M.shape[0]
    coupled = (M != 0) | (M.T != 0)
    label = -np.ones(n, dtype=int)
    for start in range(n):
        if label[start] >= 0:
            continue
        label[start] = start
        stack = [start]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(coupled[i]):
                if label[j] < 0:
                    label[j] = start
                    stack.append(j)
    return [np.flatnonzero(label == root) for root in np.unique(label)]


def _psd_factor(P: np.ndarray) -> np.ndarray:
    """L with L L^T = P for a symmetric positive semidefinite P (eigenvalues clipped at 0)."""
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def balanced_realization(A: np.ndarray, B: np.ndarray, C: np.ndarray, rtol: float = 1e-10
                         ) -> tuple[np.ndarray, ...] | None:
    """Gramian-balanced realisation of a stable (A, B, C) (square-root method).

    With P, Q the controllability and observability Gramians
    (A P + P A^T + B B^T = 0, A^T Q + Q A + C^T C = 0), P = L_c L_c^T, Q = L_o L_o^T and
    L_o^T L_c = U Sigma V^T, the state transform x_b = T x, T = Sigma^-1/2 U^T L_o^T,
    makes both Gramians equal to Sigma (the Hankel singular values). It is a
    similarity: the input-output map is unchanged; round-off in a simulation is then
    governed by the system, not by its coordinates.

    Returns
    -------
    (A_b, B_b, C_b, T, T_inv) or None
        None when A is not stable or the smallest Hankel singular value is below
        ``rtol`` times the largest (a nearly non-minimal system: the transform would
        be singular); keep the given realisation then.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return None
    P = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Qo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    Lc, Lo = _psd_factor(P), _psd_factor(Qo)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    if not hsv[-1] > rtol * hsv[0]:
        return None
    T = (U.T @ Lo.T) / np.sqrt(hsv)[:, None]
    T_inv = np.linalg.inv(T)
    return T @ A @ T_inv, T @ B, C @ T_inv, T, T_inv


def place_free_modes(
    Acl: np.ndarray,
    C: np.ndarray,
    keep_mask_fn: Callable[[float, float], bool],
    target: np.ndarray,
    pairs: list[tuple[int, int]] | None = None,
) -> tuple[np.ndarray, ErrorCoordinates]:
    """Observer gain K1 with eig(Acl - K1 C) = kept eigenvalues + ``target``, and the
    coordinates in which the error dynamics are exact (:class:`ErrorCoordinates`).

    Works on the dual (Acl^T, C^T): an ordered real Schur form gives the invariant
    subspace of the kept eigenvalues (orthonormal basis Q_k), and only the dual's
    compression to its orthogonal complement is placed, by
    :func:`~rotorfdi_bench.detectors.numerics.assign_observer_poles` (canonical
    eigenvectors: the result is a smooth function of Acl and C). In any orthonormal
    basis Z = [Q_k, Z_r] the dual is block upper triangular, so a gain acting through
    Z_r only leaves the kept eigenvalues in place, whatever Z_r. ``pairs`` are the
    state pairs of the target blocks
    (:func:`~rotorfdi_bench.detectors.numerics.modal_pairs` in modal coordinates).

    With kept modes Z_r must be canonical too: the Schur basis of the trailing block is
    not (the isotropic rotor repeats every eigenvalue, and round-off then rotates the
    basis inside each repeated pair: a 1e-12 change of the model moved K_1 by 100 % and
    the 8-sensor UIO threshold of one paper-8sensor rig by 20 %, issue 8). With modal
    ``pairs``, Z_r is the orthogonal polar factor of the projections (I - Q_k Q_k^T) e_j
    of the modal coordinate vectors of the state pairs that Q_k occupies least (one pair
    dropped per kept pair): a smooth function of the kept subspace, and the retained
    pairs keep their meaning for the targets. Without modal pairs (or with an odd number
    of kept modes) the Schur basis is used, with consecutive pairs.
    """
    n = Acl.shape[0]
    At = Acl.T
    Ct = C.T
    Ts, Z, sdim = sla.schur(At, output="real", sort=keep_mask_fn)
    if sdim == 0:
        Ar, Br = At, Ct
        Zr = np.eye(n)
    else:
        Zr, pairs = _free_basis(Z[:, :sdim], pairs)
        if Zr is None:
            Zr = Z[:, sdim:]
        Ar = Zr.T @ At @ Zr
        Br = Zr.T @ Ct
    if Ar.shape[0] != target.size:
        raise ValueError(f"{target.size} target poles given for {Ar.shape[0]} free poles")
    try:
        Lam = pole_target_matrix(target, Ar.shape[0], pairs)
    except ValueError:  # e.g. an odd number of real targets: consecutive pairs
        Lam = pole_target_matrix(target, Ar.shape[0], None)
    # observer form of the reduced dual pair: A_r^T - Kr^T B_r^T has the targets
    placed = assign_observer_poles(Ar.T, Br.T, Lam)
    K1 = Zr @ placed.K  # acts on the original state
    return K1, _error_coordinates(At, Ct, Z[:, :sdim], Zr, placed)


class ErrorCoordinates(NamedTuple):
    """Coordinates w = S z of the UIO in which its error dynamics are exact (no gains).

    With Z = [Q_k, Z_r] (kept invariant subspace of the dual, its complement) and the
    placement X, W, Lambda of the free part (:class:`~.numerics.PoleAssignment`):
    S = blockdiag(I, X^T) Z^T and

    .. math::

        S F S^{-1} = \begin{bmatrix} T_{11}^T & 0 \\ X^T T_{12}^T - W^T B_k^T & \\Lambda
        \\end{bmatrix}, \\qquad S K_1 = \begin{bmatrix} 0 \\ W^T \\end{bmatrix},

    T_11 = Q_k^T A^T Q_k, T_12 = Q_k^T A^T Z_r, B_k = Q_k^T C^T (A = T A of the design).
    Nothing is formed from F = T A - K_1 C, whose entries cancel the ~1e12-1e13 gains of
    the 8-sensor UIO (with F so formed, its eigenvalues were off by 6e-8 relative and a
    1e-12 change of the model moved a threshold by 4e-7). Without kept modes Z = I and
    this is F = X^-T Lambda X^T.
    """

    S: np.ndarray
    S_inv: np.ndarray
    F: np.ndarray
    SK1: np.ndarray
    eigenvector_condition: float


def _error_coordinates(At: np.ndarray, Ct: np.ndarray, Qk: np.ndarray, Zr: np.ndarray,
                       placed: PoleAssignment) -> ErrorCoordinates:
    """:class:`ErrorCoordinates` of a placement on the compression of the dual (At, Ct)."""
    n, s = At.shape[0], Qk.shape[1]
    X, W, Lam = placed.X, placed.W, placed.target_matrix
    Fw = np.zeros((n, n))
    Fw[s:, s:] = Lam
    SK1 = np.zeros((n, Ct.shape[1]))
    SK1[s:] = W.T
    if s:
        T11, T12, Bk = Qk.T @ At @ Qk, Qk.T @ At @ Zr, Qk.T @ Ct
        Fw[:s, :s] = T11.T
        Fw[s:, :s] = X.T @ T12.T - W.T @ Bk.T
    S = np.vstack([Qk.T, X.T @ Zr.T])
    S_inv = np.hstack([Qk, np.linalg.solve(X, Zr.T).T])
    return ErrorCoordinates(S, S_inv, Fw, SK1, placed.eigenvector_condition)


def _free_basis(Qk: np.ndarray, pairs: list[tuple[int, int]] | None
                ) -> tuple[np.ndarray | None, list[tuple[int, int]] | None]:
    """Canonical orthonormal basis of the complement of span(``Qk``) and its state pairs.

    ``(Z_r, pairs_r)``: Z_r = polar factor of (I - Q_k Q_k^T)[:, J], J = the position and
    velocity coordinates of the modal ``pairs`` least occupied by Q_k (weight
    ||Q_k[i]||^2 + ||Q_k[n/2 + i]||^2), one pair dropped per two kept modes, ordered
    positions first so that ``modal_pairs`` of the reduced size names the retained pairs.
    ``(None, None)`` without modal pairs, for an odd number of kept modes, or when the
    projected coordinates are nearly dependent (then the caller uses the Schur basis).
    """
    n, s = Qk.shape
    if pairs is None or s % 2:
        return None, None
    weight = np.array([np.sum(Qk[i] ** 2) + np.sum(Qk[j] ** 2) for i, j in pairs])
    # stable order: equal weights keep the pair order (the choice is discrete; it is
    # robust when the kept modes sit clearly in some pairs, as the far-left modes do)
    order = np.argsort(weight, kind="stable")
    retained = sorted(order[: len(pairs) - s // 2].tolist())
    cols = [pairs[k][0] for k in retained] + [pairs[k][1] for k in retained]
    M = np.eye(n)[:, cols] - Qk @ Qk[cols].T
    U, sv, Vt = np.linalg.svd(M, full_matrices=False)
    if not sv[-1] > 1e-6:
        return None, None
    return U @ Vt, modal_pairs(len(cols))
