"""Linear time-invariant helpers shared by the detectors.

* :func:`foh_discretize` - exact triangle-hold (first-order-hold) discretisation of
  a continuous residual generator, so that sampled sinusoidal inputs are handled
  with an error of order (Omega T)^2 instead of the (Omega T) of a zero-order hold.
* :class:`DiscreteFilter` - a streaming state-space filter evaluated with
  matrix-matrix products (block lifting); block-wise processing equals processing the
  whole signal at once to rounding (not bit for bit).
* :func:`hinf_norm_sweep` - H-infinity norm by a frequency sweep with local
  refinement around the peak (independent check of LMI bounds).
* :func:`steady_state_gain` - complex gain C (i w I - A)^-1 B + D.
* :func:`modal_scaling` - diagonal state scaling (similarity) that balances modal
  positions and velocities, used by every design for numerics.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame

from ..utils.lifted import lifted_realization
from ..utils.scratch import scratch_of

__all__ = [
    "modal_scaling",
    "foh_discretize",
    "zoh_input_matrix",
    "DiscreteFilter",
    "hinf_norm_sweep",
    "steady_state_gain",
    "frequency_response",
    "LinearResidualGenerator",
    "balance_realization",
    "LinearInitialState",
]


def modal_scaling(A: np.ndarray) -> np.ndarray:
    """Diagonal state scaling that multiplies modal positions by their natural frequency.

    For x = [eta; eta'] with a diagonal stiffness block it balances positions and
    velocities (a similarity transform: it changes no input-output behaviour).
    """
    n = A.shape[0]
    half = n // 2
    scale = np.ones(n)
    K = -A[half:, :half]
    kd = np.diag(K)
    off = K - np.diag(kd)
    if (
        n % 2 == 0
        and np.all(kd > 0)
        and np.abs(off).max() <= 1e-8 * kd.max()
        and np.allclose(A[:half, half:], np.eye(half))
    ):
        scale[:half] = np.sqrt(np.diag(K))
    return scale


def zoh_input_matrix(A: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(Phi, Gamma)`` with Phi = e^{A T} and Gamma = int_0^T e^{A t} dt (n, n)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A
    M[:n, n:] = np.eye(n)
    Md = sla.expm(M * dt_s)
    return Md[:n, :n], Md[:n, n:]


def foh_discretize(
    A: ArrayLike, B: ArrayLike, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangle-hold discretisation of x' = A x + B v.

    For an input that is linear between samples the state obeys exactly

    .. math::

        x_{k+1} = \\Phi x_k + \\Gamma_a v_k + \\Gamma_b v_{k+1},

    with :math:`\\Phi = e^{AT}`, :math:`\\Gamma_b = \\frac1T\\int_0^T e^{A(T-s)} s\\,ds\\,B`
    and :math:`\\Gamma_a = \\int_0^T e^{As}ds\\,B - \\Gamma_b`.

    Parameters
    ----------
    A : (n, n) ndarray, 1/s
    B : (n, m) ndarray
    dt_s : float
        Sample period T in s, > 0.

    Returns
    -------
    Phi, Gamma_a, Gamma_b : ndarrays
    """
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0 s, got {dt_s!r}")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    # exp of [[A T, B T, 0], [0, 0, I], [0, 0, 0]] gives Phi, Gamma0 and the ramp integral
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * dt_s
    M[:n, n : n + m] = B * dt_s
    M[n : n + m, n + m :] = np.eye(m)
    Md = sla.expm(M)
    Phi = Md[:n, :n]
    gamma0 = Md[:n, n : n + m]  # int_0^T e^{As} ds B
    # Md[:n, n+m:] = int_0^T e^{A(T-tau)} B (tau/T) dtau: the weight of the ramp v_{k+1} - v_k
    gamma_b = Md[:n, n + m :]
    gamma_a = gamma0 - gamma_b
    return Phi, gamma_a, gamma_b


class DiscreteFilter:
    """Streaming triangle-hold realisation of r = C_r x + D_r v, x' = A_r x + B_r v.

    ``process(v)`` accepts a block (k, m) and returns (k, p). The triangle-hold recursion
    x_j = Phi x_{j-1} + Gamma_a v_{j-1} + Gamma_b v_j, r_j = C x_j + D v_j is evaluated in
    the equivalent standard form of the shifted state xt_j = x_j - Gamma_b v_j,

    .. math::

        \\tilde x_{j+1} = \\Phi \\tilde x_j + (\\Phi \\Gamma_b + \\Gamma_a) v_j, \\qquad
        r_j = C \\tilde x_j + (D + C \\Gamma_b) v_j,

    with matrix-matrix products (:class:`~rotorfdi_bench.utils.lifted.LiftedStateSpace`,
    about 100 times faster than a sample loop). Results equal the sample-by-sample
    recursion to rounding (relative differences of order 1e-14 for a well-conditioned
    generator; they grow with the generator's own condition, see ``method_``), and
    consecutive blocks equal one call on the concatenated signal to the same accuracy:
    **not bit for bit**, because the lifting groups the sums by block.

    Coordinates (``method_``): ``"lifted"`` in the given state coordinates when the powers
    of Phi stay bounded (transient growth max_i ||Phi^i|| <= ``MAX_GROWTH``, see
    :meth:`~rotorfdi_bench.utils.lifted.LiftedStateSpace.growth`); else ``"lifted_modal"``
    in real modal coordinates, where Phi is normal, when the eigenvector matrix has a
    condition number <= ``MAX_MODAL_CONDITION``; else ``"lifted"`` again when the growth
    is <= ``MAX_GROWTH_FALLBACK``; else ``"loop"`` (the sample recursion in Python).
    In modal coordinates the system is exact for a Phi perturbed by about cond(T) eps
    (relative; T the eigenvector basis), not eps as in the sample recursion, so results
    differ from it by up to cond(T) eps times the generator's sensitivity; streaming and
    whole-signal results share T and agree to eps. A generator with a large growth is
    ill-conditioned itself: its float64 sample
    recursion then also differs from an exact (extended precision) evaluation by more
    than 1e-12 (the UIO of ``paper-8sensor``: 1.5e-6 of a channel's RMS, and 1e-4 between
    two exactly similar realisations; the MMP of ``quick``: 1.3e-11), and the lifted
    result is exact only to that accuracy; streaming and whole-signal results, which share
    the coordinates, agree much better (1e-14 to 2e-12 of a channel's RMS, measured).

    Parameters
    ----------
    A, B, C, D : ndarrays
        Continuous-time generator.
    dt_s : float
        Sample period in s.
    x0_from_first : callable or None
        Optional ``f(v0) -> x0`` giving the state to start from at the first sample
        (e.g. an estimate consistent with the first measurement).
    """

    #: Largest transient growth max_i ||Phi^i|| accepted for lifting in the given coordinates
    #: (above it, modal coordinates round better: there Phi is normal).
    MAX_GROWTH = 2.0
    #: Largest condition number of the real modal basis accepted instead.
    MAX_MODAL_CONDITION = 1e8
    #: Largest growth accepted for lifting in the given coordinates without a modal basis.
    MAX_GROWTH_FALLBACK = 100.0

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        D: ArrayLike,
        dt_s: float,
        x0_from_first: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        self.Phi, self.Ga, self.Gb = foh_discretize(A, B, dt_s)
        self.C = np.asarray(C, dtype=float)
        self.D = np.asarray(D, dtype=float)
        self.dt_s = float(dt_s)
        self.x0_from_first = x0_from_first
        self.n_states = self.Phi.shape[0]
        self.n_inputs = self.Ga.shape[1]
        self.n_outputs = self.C.shape[0]
        self._choose_realization()
        self.reset()

    def _choose_realization(self) -> None:
        B_std = self.Phi @ self.Gb + self.Ga
        D_std = self.D + self.C @ self.Gb
        self._system, self._T, self._T_inv, self.method_, self.growth_ = lifted_realization(
            self.Phi,
            B_std,
            self.C,
            D_std,
            max_growth=self.MAX_GROWTH,
            max_modal_condition=self.MAX_MODAL_CONDITION,
            max_growth_fallback=self.MAX_GROWTH_FALLBACK,
        )

    def reset(self) -> None:
        self._z = None  # shifted state x_j - Gamma_b v_j in the chosen coordinates

    @property
    def poles_discrete(self) -> np.ndarray:
        return np.linalg.eigvals(self.Phi)

    def process(self, v: np.ndarray, first_input: int = 0) -> np.ndarray:
        """Filter a block of inputs (k, m) -> outputs (k, p) (streaming: the state carries
        over to the next call; equal to whole-signal processing to rounding, not bit for
        bit).

        With ``first_input`` = j > 0, ``v`` holds the inputs j .. m - 1 only, (k, m - j):
        the first j inputs are zero in this block (no zero columns to copy, fewer flops).
        """
        v = np.asarray(v, dtype=float)
        first = int(first_input)
        if not 0 <= first <= self.n_inputs:
            raise ValueError(f"first_input must lie in [0, {self.n_inputs}], got {first_input!r}")
        m = self.n_inputs - first
        if v.ndim != 2 or v.shape[1] != m:
            raise ValueError(f"input block must have shape (k, {m}), got {v.shape}")
        if v.shape[0] == 0:
            return np.empty((0, self.n_outputs))
        if self._z is None:
            v0 = np.concatenate([np.zeros(first), v[0]])
            x0 = (
                np.zeros(self.n_states)
                if self.x0_from_first is None
                else np.asarray(self.x0_from_first(v0), dtype=float)
            )
            z = x0 - self.Gb @ v0
            self._z = z if self._T_inv is None else self._T_inv @ z
        out, self._z = self._system.simulate(
            self._z, v, samplewise=self.method_ == "loop", first_input=first,
            work=scratch_of(self),
        )
        return out


def frequency_response(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, omegas_rad_s: ArrayLike
) -> np.ndarray:
    """G(i w) for every w, shape (len(w), p, m), via an eigendecomposition of A when it is
    well conditioned, else by direct solves."""
    return _FrequencyResponse(A, B, C, D)(omegas_rad_s)


class _FrequencyResponse:
    """G(i w) = C (i w I - A)^-1 B + D with A's eigendecomposition done once (a sweep
    and its refinement evaluate one system at hundreds of frequencies)."""

    def __init__(self, A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike) -> None:
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B)
        self.C = np.asarray(C)
        self.D = np.zeros((self.C.shape[0], self.B.shape[1])) if D is None else np.asarray(D)
        self.lam, Vr = np.linalg.eig(self.A)
        self.modal = bool(np.linalg.cond(Vr) < 1e8)
        self._paths: dict = {}
        if self.modal:
            self.CV = self.C @ Vr
            self.VB = np.linalg.solve(Vr, self.B)

    def __call__(self, omegas_rad_s: ArrayLike) -> np.ndarray:
        w = np.atleast_1d(np.asarray(omegas_rad_s, dtype=float))
        if self.modal:
            inv = 1.0 / (1j * w[:, None] - self.lam[None, :])  # (nw, n)
            # the contraction order einsum's optimizer picks, found once per length
            path = self._paths.get(w.size)
            if path is None:
                path = self._paths[w.size] = np.einsum_path(
                    "pn,wn,nm->wpm", self.CV, inv, self.VB, optimize=True)[0]
            G = np.einsum("pn,wn,nm->wpm", self.CV, inv, self.VB, optimize=path)
        else:
            n = self.A.shape[0]
            G = np.stack([self.C @ np.linalg.solve(1j * wi * np.eye(n) - self.A, self.B)
                          for wi in w])
        return G + self.D[None]


def steady_state_gain(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, omega_rad_s: float
) -> np.ndarray:
    """Complex gain C (i w I - A)^-1 B + D at one frequency w (rad/s)."""
    n = np.asarray(A).shape[0]
    G = np.asarray(C) @ np.linalg.solve(1j * omega_rad_s * np.eye(n) - np.asarray(A), np.asarray(B))
    return G if D is None else G + np.asarray(D)


def hinf_norm_sweep(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
    w_min: float = 1e-1,
    w_max: float | None = None,
    n_grid: int = 400,
    refine: bool = True,
) -> tuple[float, float]:
    """H-infinity norm of a stable system by a log frequency sweep plus golden refinement.

    Returns ``(norm, omega_peak_rad_s)``. Independent of any LMI: used to verify bounds.
    """
    A = np.asarray(A, dtype=float)
    lam = np.linalg.eigvals(A)
    if np.any(lam.real >= 0):
        return float("inf"), float("nan")
    if w_max is None:
        w_max = 10.0 * max(np.abs(lam).max(), 1.0)
    w = np.concatenate([[0.0], np.geomspace(w_min, w_max, n_grid), np.abs(lam.imag)])
    w = np.unique(w)
    response = _FrequencyResponse(A, B, C, D)
    G = response(w)
    s = np.linalg.norm(G, ord=2, axis=(1, 2))
    i = int(np.argmax(s))
    best, w_best = float(s[i]), float(w[i])
    if refine and 0 < i < len(w) - 1:
        lo, hi = w[i - 1], w[i + 1]
        for _ in range(40):
            m1 = hi - 0.618 * (hi - lo)
            m2 = lo + 0.618 * (hi - lo)
            g1, g2 = (np.linalg.norm(response([m])[0], 2) for m in (m1, m2))
            if g1 > g2:
                hi = m2
            else:
                lo = m1
            for gm, m in ((g1, m1), (g2, m2)):
                if gm > best:
                    best, w_best = float(gm), float(m)
    return best, w_best


def balance_realization(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, sweeps: int = 60
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Diagonal similarity x_b = f * x equalising row norms of [A, B] and column norms of
    [A; C] (Osborne-type iteration, diagonal of A excluded). Returns (A_b, B_b, C_b, f)."""
    A = np.array(A, dtype=float)
    B = np.array(B, dtype=float)
    C = np.array(C, dtype=float)
    n = A.shape[0]
    total = np.ones(n)
    for _ in range(sweeps):
        off = A - np.diag(np.diag(A))
        r = np.sqrt(np.sum(off**2, axis=1) + np.sum(B**2, axis=1))
        c = np.sqrt(np.sum(off**2, axis=0) + np.sum(C**2, axis=0))
        ok = (r > 0) & (c > 0)
        f = np.ones(n)
        f[ok] = np.clip(np.sqrt(c[ok] / r[ok]), 1e-3, 1e3)
        # powers of two keep the scaling exact in floating point
        f = 2.0 ** np.round(np.log2(f))
        if np.all(f == 1.0):
            break
        A = f[:, None] * A / f[None, :]
        B = f[:, None] * B
        C = C / f[None, :]
        total *= f
    return A, B, C, total


class _ScaledInitial:
    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], scale: np.ndarray, offset: int):
        self.fn, self.scale, self.offset = fn, scale, offset

    def __call__(self, v: np.ndarray) -> np.ndarray:
        return self.scale * self.fn(np.asarray(v)[self.offset :])


class LinearInitialState:
    """Picklable initial-state map ``x0 = scale * (M @ y0)`` (M (n, p), scale (n,))."""

    def __init__(self, M: ArrayLike, scale: np.ndarray | None = None, offset: int = 0):
        self.M = np.asarray(M, dtype=float)
        self.scale = None if scale is None else np.asarray(scale, dtype=float)
        self.offset = int(offset)

    def __call__(self, v: np.ndarray) -> np.ndarray:
        x = self.M @ np.asarray(v, dtype=float)[self.offset :]
        return x if self.scale is None else self.scale * x


class LinearResidualGenerator:
    """LTI residual generator driven by v = [u; y] (continuous design, triangle hold).

    ``xi' = A xi + B_u u + B_y y``, ``r = C xi + D_u u + D_y y``. The initial state is
    ``x0_of_y(y_0)`` at the first sample of an episode (e.g. the state estimate that
    matches the first measurement), else 0.
    """

    def __init__(
        self,
        A: ArrayLike,
        B_u: ArrayLike,
        B_y: ArrayLike,
        C: ArrayLike,
        D_u: ArrayLike,
        D_y: ArrayLike,
        dt_s: float,
        x0_of_y: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        B = np.hstack([np.asarray(B_u, dtype=float), np.asarray(B_y, dtype=float)])
        D = np.hstack([np.asarray(D_u, dtype=float), np.asarray(D_y, dtype=float)])
        self.n_u = np.asarray(B_u).shape[1]
        self.n_y = np.asarray(B_y).shape[1]
        n_u = self.n_u
        # diagonal state balancing (a similarity: r is unchanged) - high-gain observers
        # such as the UIO otherwise span many decades between gains and output matrix
        A, B, C, self.state_scale = balance_realization(A, B, C)
        self.A = A
        self.B_y = B[:, n_u:]
        self.C_r = C
        self.D_y = np.asarray(D_y, dtype=float)
        sc = self.state_scale
        if x0_of_y is None:
            first = None
        elif isinstance(x0_of_y, LinearInitialState):
            # picklable: fold the balancing scale and the input offset into the map
            first = LinearInitialState(
                x0_of_y.M, sc if x0_of_y.scale is None else sc * x0_of_y.scale, n_u
            )
        else:
            first = _ScaledInitial(x0_of_y, sc, n_u)
        self.filter = DiscreteFilter(self.A, B, C, D, dt_s, first)

    def reset(self) -> None:
        self.filter.reset()

    def process(self, frame: Frame) -> np.ndarray:
        y = np.asarray(frame.y, dtype=float)
        u = np.asarray(frame.u, dtype=float).reshape(len(y), -1)
        if u.shape[1] != self.n_u and u.shape[1] != 0 and np.any(u):
            raise ValueError(f"frame.u must have {self.n_u} columns, got {u.shape[1]}")
        if u.shape[1] != self.n_u or not np.any(u):
            # no (or a zero) control input: filter y alone, its inputs being zero
            return self.filter.process(y, first_input=self.n_u)
        return self.filter.process(np.hstack([u, y]))

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def gain_from_y(self, omega_rad_s: float) -> np.ndarray:
        """Continuous steady-state gain R(i w) from y to r (u = 0): r = R(i w) y."""
        return steady_state_gain(self.A, self.B_y, self.C_r, self.D_y, omega_rad_s)
