"""Truth system of one episode, fault timing, simulation result and shared numerics.

The truth dynamics of one episode are

.. math::

    \\dot x = \\bigl(A_0 + r_b(t)\\,\\Delta A + \\Omega(t) A_g\\bigr) x + B u
              + E_D\\, w(t) + r(t)\\, E_F\\, w(t), \\qquad y = C x,

    w = \\begin{bmatrix} \\dot\\phi^2 \\cos\\phi + \\ddot\\phi \\sin\\phi \\\\
                         \\dot\\phi^2 \\sin\\phi - \\ddot\\phi \\cos\\phi \\end{bmatrix},

with phi the rotation angle (rad), Omega = phi' (rad/s), E_D the input of the
rig's initial unbalance layout, E_F the input of an added-unbalance fault with
fault level r(t) in [0, 1], and Delta A the change of the system matrix caused
by a bearing-stiffness fault with level r_b(t) (see :class:`TruthSystem`).
Samples are taken at t_k = k h, h = 1 / sample_rate_hz; u is held constant
over each sample interval (zero-order hold).

The two simulation paths (:mod:`rotorfdi_bench.sim.exact` at constant speed,
:mod:`rotorfdi_bench.sim.variable` at variable speed) share the types here and
:func:`expm_balanced`; :mod:`rotorfdi_bench.sim.integrators` is the public entry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack as _lapack

from ..physics.statespace import StateSpaceSizes
from ..utils.validation import check_positive

__all__ = [
    "TruthSystem",
    "FaultTiming",
    "SimulationResult",
    "highest_mode_hz",
    "check_sample_rate",
    "steady_state",
    "steady_states",
    "expm_balanced",
    "expm_balanced_each",
]


_DGEBAL = _lapack.get_lapack_funcs("gebal", dtype=np.float64)


def expm_balanced(M: np.ndarray) -> np.ndarray:
    """expm of one (m, m) or a stack (k, m, m) of matrices, with diagonal balancing.

    Rotor matrices mix positions and velocities (||h A|| ~ h omega_max^2), which
    makes scaling-and-squaring slow; the similarity D^-1 M D (D a power-of-two
    diagonal of LAPACK xGEBAL, as :func:`scipy.linalg.matrix_balance` computes it;
    exact in floating point)
    brings the norm to ~ h omega_max without changing the result.
    """
    ref = M if M.ndim == 2 else M[0]
    # LAPACK's balancing (xGEBAL, scaling only) called directly: the same D as
    # scipy.linalg.matrix_balance(permute=False), without its ~50 us of wrapper checks
    scale = _gebal_scaling(np.asarray(ref, dtype=float))
    inv = 1.0 / scale
    Mb = M * inv[:, None] * scale[None, :]
    ex = sla.expm(Mb)
    return ex * scale[:, None] * inv[None, :]


def expm_balanced_each(M: np.ndarray) -> np.ndarray:
    """:func:`expm_balanced` of every matrix of a stack (k, m, m), each with its own balancing.

    The same bits as ``np.stack([expm_balanced(Mi) for Mi in M])`` (the scalings are
    exact, ``scipy.linalg.expm`` treats the slices of a stack one by one), with one call
    of scipy's expm for the stack instead of k.
    """
    M = np.asarray(M, dtype=float)
    _check_finite(M)  # once for the stack (the per-matrix check of _gebal_scaling, hoisted)
    scale = np.empty(M.shape[:2])
    for i, Mi in enumerate(M):
        scale[i] = _gebal(Mi)
    inv = 1.0 / scale
    Mb = M * inv[:, :, None] * scale[:, None, :]
    ex = sla.expm(Mb)
    return ex * scale[:, :, None] * inv[:, None, :]


def _check_finite(A: np.ndarray) -> None:
    if not np.isfinite(A).all():
        raise ValueError("expm_balanced: the matrix has non-finite entries")


def _gebal_scaling(A: np.ndarray) -> np.ndarray:
    """Diagonal D (powers of two) of LAPACK xGEBAL with job 'S' for a finite real A."""
    _check_finite(A)
    return _gebal(A)


def _gebal(A: np.ndarray) -> np.ndarray:
    """:func:`_gebal_scaling` of an A already checked to be finite."""
    _, _, _, scale, info = _DGEBAL(A, scale=1, permute=0, overwrite_a=0)
    if info != 0:
        raise RuntimeError(f"LAPACK dgebal failed (info={info})")
    return scale


@dataclass
class TruthSystem(StateSpaceSizes):
    """Matrices of one episode's truth model (see the module docstring).

    Attributes
    ----------
    A0, Ag : (n, n) ndarray
        Healthy non-rotating system matrix (1/s) and gyroscopic part (per rad/s).
    B : (n, n_u) ndarray
        Actuator input per V.
    C : (n_y, n) ndarray
        Sensor displacement rows (m).
    E_unbalance : (n, 2) ndarray
        Input E_D of the initial unbalance layout (driven by w).
    E_fault : (n, 2) ndarray or None
        Input of an added unbalance (fault), driven by r(t) w(t).
    dA_fault : (n, n) ndarray or None
        Change of A0 at full fault level (bearing-stiffness loss), scaled by r_b(t).
    """

    A0: np.ndarray
    Ag: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E_unbalance: np.ndarray
    E_fault: np.ndarray | None = None
    dA_fault: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.A0 = np.asarray(self.A0, dtype=float)
        n = self.A0.shape[0]
        self.Ag = np.asarray(self.Ag, dtype=float)
        self.B = np.asarray(self.B, dtype=float).reshape(n, -1)
        self.C = np.asarray(self.C, dtype=float)
        self.E_unbalance = np.asarray(self.E_unbalance, dtype=float).reshape(n, 2)
        if self.E_fault is not None:
            self.E_fault = np.asarray(self.E_fault, dtype=float).reshape(n, 2)
        if self.dA_fault is not None:
            self.dA_fault = np.asarray(self.dA_fault, dtype=float).reshape(n, n)

    def key(self) -> tuple:
        """Identity key (object ids) used to share tabulated matrices within a batch."""
        return (
            id(self.A0),
            id(self.Ag),
            id(self.B),
            id(self.C),
            id(self.E_unbalance),
            id(self.E_fault),
            id(self.dA_fault),
        )


@dataclass(frozen=True)
class FaultTiming:
    """When a fault acts: level 0 before ``onset_index``, then a linear ramp to 1.

    Attributes
    ----------
    onset_index : int
        First sample with the fault active (>= n_samples: never).
    ramp_samples : int
        Samples of the incipient ramp (0: abrupt).
    """

    onset_index: int = 2**62
    ramp_samples: int = 0

    def level(self, t_s: np.ndarray, h: float, out: np.ndarray | None = None) -> np.ndarray:
        """Fault level r(t) in [0, 1] at times t_s (abrupt: right-continuous step), written
        into ``out`` (float64, the shape of ``t_s``; a new array when None) without
        temporaries: ``t >= t_on - 1e-12 h`` as 1.0 / 0.0, or
        ``clip((t - t_on) / (ramp_samples h), 0, 1)``."""
        t = np.asarray(t_s, dtype=float)
        t_on = self.onset_index * h
        if out is None:
            out = np.empty(t.shape)
        if self.ramp_samples == 0:
            return np.greater_equal(t, t_on - 1e-12 * h, out=out)  # 1.0 / 0.0, as astype
        np.subtract(t, t_on, out=out)
        out /= self.ramp_samples * h
        return np.clip(out, 0.0, 1.0, out=out)

    def level_at(self, t_s: float, h: float) -> float:
        """:meth:`level` at one time: the same float64 operations on a scalar."""
        t_on = self.onset_index * h
        if self.ramp_samples == 0:
            return 1.0 if t_s >= t_on - 1e-12 * h else 0.0
        x = (t_s - t_on) / (self.ramp_samples * h)
        return 0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)


@dataclass
class SimulationResult:
    """Noise-free sampled response.

    Attributes
    ----------
    y : (n_samples, n_y) ndarray
        Sensor displacements, m.
    angle_rad, speed_rad_s : (n_samples,) ndarray
        Exact rotation angle and speed at the samples.
    x_final : (n,) ndarray
        State at t = n_samples h.
    fault_level : (n_samples,) ndarray
        r(t_k) in [0, 1].
    """

    y: np.ndarray
    angle_rad: np.ndarray
    speed_rad_s: np.ndarray
    x_final: np.ndarray
    fault_level: np.ndarray


def highest_mode_hz(system: TruthSystem, omega_rad_s: float = 0.0) -> float:
    """Largest damped natural frequency abs(Im lambda) / (2 pi) of A(Omega), Hz."""
    ev = np.linalg.eigvals(system.A0 + omega_rad_s * system.Ag)
    return float(np.abs(ev.imag).max() / (2.0 * np.pi))


def check_sample_rate(sample_rate_hz: float, highest_hz: float) -> None:
    """ValueError unless the highest mode lies below the Nyquist frequency."""
    check_positive("sample_rate_hz", sample_rate_hz, "Hz")
    if highest_hz >= 0.5 * sample_rate_hz:
        raise ValueError(
            f"sample_rate_hz={sample_rate_hz:g} is too low: the truth model's highest mode "
            f"({highest_hz:.1f} Hz) must lie below the Nyquist frequency; use sample_rate_hz > "
            f"{2.0 * highest_hz:.0f} Hz (or a smaller truth model)"
        )


def steady_state(
    system: TruthSystem,
    omega_rad_s: float,
    phi_rad: float,
    alpha_rad_s2: float = 0.0,
    fault_level: float = 0.0,
    bearing_level: float = 0.0,
) -> np.ndarray:
    """Periodic (synchronous) steady state at constant Omega, evaluated at angle phi.

    ``X = (i Omega I - A)^-1 (E_D + r E_F) (Omega^2 - i alpha) [1, -i]^T``,
    ``x = Re(X e^{i phi})``; with alpha != 0 this is the quasi-steady state.
    """
    M, rhs = _steady_problem(system, omega_rad_s, alpha_rad_s2, fault_level, bearing_level)
    X = np.linalg.solve(M, rhs)
    return np.real(X * np.exp(1j * phi_rad))


def steady_states(requests: list[tuple]) -> list[np.ndarray]:
    """:func:`steady_state` of many ``(system, omega, phi, alpha, fault_level, bearing_level)``.

    One stacked solve per state dimension instead of one call each (LAPACK solves the
    slices of a stack one by one, so the states are the same bits as one by one).
    """
    out: list = [None] * len(requests)
    by_size: dict[int, list[int]] = {}
    for k, req in enumerate(requests):
        by_size.setdefault(req[0].n_states, []).append(k)
    for n, ks in by_size.items():
        if len(ks) == 1:
            X = np.linalg.solve(*_steady_problem(*requests[ks[0]][:2], *requests[ks[0]][3:]))[None]
        else:  # the problems written into one stack (the same entries, no per-problem arrays)
            M = np.zeros((len(ks), n, n), dtype=complex)
            rhs = np.empty((len(ks), n), dtype=complex)
            for j, k in enumerate(ks):
                _steady_problem(*requests[k][:2], *requests[k][3:], out=(M[j], rhs[j]))
            X = np.linalg.solve(M, rhs[..., None])[..., 0]
        for j, k in enumerate(ks):
            out[k] = np.real(X[j] * np.exp(1j * requests[k][2]))
    return out


def _steady_problem(system, omega_rad_s, alpha_rad_s2, fault_level, bearing_level, out=None):
    """Matrix ``i Omega I - A`` and right-hand side of :func:`steady_state`.

    The matrix is written in place: real part ``0 - A``, imaginary part ``Omega`` on the
    diagonal and 0 elsewhere, exactly the entries of ``1j Omega I - A`` (every operation
    there is exact: products with 0 and 1, ``0 - a``, ``Omega - 0``), without its complex
    identity, product and difference temporaries. ``out``: ``(M, rhs)`` to write them
    into, M complex (n, n) zeros and rhs complex (n,) (e.g. slices of a batch's stacks).
    """
    A = system.A0 + omega_rad_s * system.Ag
    if system.dA_fault is not None and bearing_level:
        A = A + bearing_level * system.dA_fault
    E = np.ascontiguousarray(system.E_unbalance)
    if system.E_fault is not None and fault_level:
        E = E + fault_level * system.E_fault
    rhs = E @ _ONE_MINUS_I * (omega_rad_s**2 - 1j * alpha_rad_s2)
    n = A.shape[0]
    if out is None:
        M = np.zeros((n, n), dtype=complex)
    else:
        M, rhs_out = out
        rhs_out[...] = rhs
        rhs = rhs_out
    np.subtract(0.0, A, out=M.real)
    M.imag.flat[:: n + 1] = float(omega_rad_s) - 0.0
    return M, rhs


_ONE_MINUS_I = np.array([1.0, -1.0j])
_ONE_MINUS_I.flags.writeable = False
