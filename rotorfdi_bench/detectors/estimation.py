"""Estimation of the unknown-input distribution matrix E from fault-free data (paper Sec. 3.1).

Model (8): x' = A x + E d + B u, y = C x, with A the design model (A_G(0) when the
gyroscopic effect is lumped into the unknown inputs, A_G(Omega) of the recording
when it is modelled). The unknown input is estimated as a history of state
increments d1(k) restricted to a basis S of admissible directions, then
compressed by an SVD (15)-(16).

Admissible directions ``basis``:

* ``"position"`` (default for decoupling): d1 enters the modal position rows of the
  first m modes, x = [eta; eta'], S = [I_m; 0]. For m = rank(C) this is the
  minimum-norm least-squares choice of (13) (d1 in the row space of C), and it makes
  C E full rank, as the UIO existence condition rank(CE) = rank(E) requires.
* ``"force"``: d1 enters the modal force (velocity) rows, S = [0; I_m]. This is the
  physical entry point of unbalance forces (C E = 0 then: fine for model matching,
  impossible for a UIO).

m defaults to min(rank C, n/2): with fewer sensors only the first modes are assumed
excited (the paper's restriction "only part of the eigenforms are excited").

Two estimators of the d1 history (both end in :func:`select_directions`):

* :func:`deconvolution_history` - (9)-(14): discrete model x(k+1) = Phi x(k) + d1(k),
  x(0) = 0, d1(k-1) = S f(k-1) solving C d1(k-1) = y(k) - C Phi x(k-1) in the least
  squares sense, i.e. exactly (13) written recursively. The resulting E_disc is a
  discrete-time input matrix; :func:`discrete_to_continuous_input` converts it with
  E = (int_0^T e^{A t} dt)^-1 E_disc (zero-order-hold equivalence).
* :func:`augmented_observer_history` - (17)-(18): the disturbance is modelled as a
  sinusoid at the recording's (tachometer) speed, x_d' = A_d x_d with
  A_d = [[0, Omega I], [-Omega I, 0]], d1 = [S, 0] x_d, and a steady-state Kalman
  predictor on the exactly discretised autonomous augmented model estimates x_d.
  d1 is then the continuous-time input directly (no conversion needed).

SVD selection (15)-(16): M = [d1(1) ... d1(k)] = U diag(sigma) V^T,
E = U[:, :q] diag(sigma_1..sigma_q) / sqrt(k), i.e. scaled so that the unknown
input d has unit RMS per direction. The number q of significant directions is
either given or ``"auto"``: the largest relative singular-value drop
sigma_q / sigma_{q+1} among the sigma_q >= rel_threshold * sigma_1 (default 0.05), see
:func:`count_significant`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from .lti import modal_scaling, zoh_input_matrix
from .numerics import assign_observer_poles, modal_pairs, pole_target_matrix

if TYPE_CHECKING:  # annotations only
    from .kit import DesignKit

__all__ = [
    "default_estimation_speeds",
    "estimation_speeds_rad_s",
    "input_basis",
    "deconvolution_history",
    "augmented_observer_history",
    "select_directions",
    "rotating_average",
    "count_significant",
    "discrete_to_continuous_input",
    "combine_estimates",
    "UnknownInputEstimate",
    "estimate_unknown_input_matrix",
    "DEFAULT_REL_THRESHOLD",
]

#: Default relative singular-value threshold for "significant" directions.
DEFAULT_REL_THRESHOLD = 0.05


def input_basis(n_states: int, kind: str = "position", n_modes: int | None = None) -> np.ndarray:
    """Basis S (n, m) of admissible unknown-input directions in x = [eta; eta'].

    Parameters
    ----------
    n_states : int
        Even model order n.
    kind : {"position", "force"}
    n_modes : int or None
        Number m of (lowest) modes assumed excited, 1 <= m <= n/2; None = n/2.
    """
    if n_states % 2:
        raise ValueError(f"n_states must be even ([positions; velocities]), got {n_states}")
    half = n_states // 2
    m = half if n_modes is None else int(n_modes)
    if not 1 <= m <= half:
        raise ValueError(f"n_modes must be in [1, {half}], got {n_modes!r}")
    S = np.zeros((n_states, m))
    if kind == "position":
        S[:m, :] = np.eye(m)
    elif kind == "force":
        S[half : half + m, :] = np.eye(m)
    else:
        raise ValueError(f"basis must be 'position' or 'force', got {kind!r}")
    return S


def deconvolution_history(
    A: ArrayLike, C: ArrayLike, y: ArrayLike, dt_s: float, S: np.ndarray
) -> np.ndarray:
    """Deconvolution (11)-(14): d1(k) history (k_max, n) of a recording with u = 0.

    Parameters
    ----------
    A : (n, n) continuous design matrix (1/s)
    C : (p, n) output matrix
    y : (k_max + 1, p) measured outputs (m)
    dt_s : float, sample period (s)
    S : (n, m) admissible directions of d1

    Returns
    -------
    d1 : (k_max, n) ndarray
        Discrete-time state increments, d1(k-1) = E_disc d(k-1).
    """
    Phi, _ = zoh_input_matrix(A, dt_s)
    CS = np.asarray(C) @ S
    pinv = np.linalg.pinv(CS)
    C = np.asarray(C)
    y = np.asarray(y, dtype=float)
    n = Phi.shape[0]
    x = np.zeros(n)  # x(0) = 0: its error decays with the stable recursion
    out = np.empty((y.shape[0] - 1, n))
    CPhi = C @ Phi
    for k in range(1, y.shape[0]):
        f = pinv @ (y[k] - CPhi @ x)
        d1 = S @ f
        x = Phi @ x + d1
        out[k - 1] = d1
    return out


def augmented_observer_history(
    A: ArrayLike,
    C: ArrayLike,
    y: ArrayLike,
    dt_s: float,
    omega_rad_s: float,
    S: np.ndarray,
    pole_shift: float = 10.0,
    disturbance_damping: float = 0.1,
) -> np.ndarray:
    """Augmented observer (17)-(18): d1(t_k) history (k, n) at one constant speed.

    The augmented state [x; x_d] (n + 2m) obeys the autonomous model
    ``[x; x_d]' = [[A, [S, 0]], [0, A_d]] [x; x_d]`` with the oscillator
    A_d = [[0, Omega I_m], [-Omega I_m, 0]] (x_d = [c; s], d1 = S c). A Luenberger
    observer is placed by pole placement on the (modally scaled) augmented pair:
    plant poles with ``pole_shift`` times their real part, oscillator poles at
    -max(disturbance_damping Omega, 30/s) (1 + 0.03 j) +- i Omega, j = 0..m-1.
    The placement is canonical and smooth in the data
    (:func:`~rotorfdi_bench.detectors.numerics.assign_observer_poles`: target blocks on
    the modal pairs of the plant and the (c_j, s_j) pairs of the oscillator); the
    repeated plant poles of the isotropic rotor made ``scipy.signal.place_poles`` pick
    its eigenvectors by round-off. It is run with a triangle hold on y.

    Returns
    -------
    d1 : (k, n) ndarray
        Continuous-time unknown-input signal S c(t_k).
    """
    from .lti import DiscreteFilter

    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    y = np.asarray(y, dtype=float)
    n = A.shape[0]
    m = S.shape[1]
    om = float(omega_rad_s)
    Ad = np.kron(np.array([[0.0, om], [-om, 0.0]]), np.eye(m))
    Aa = np.block([[A, np.hstack([S, np.zeros((n, m))])], [np.zeros((2 * m, n)), Ad]])
    Ca = np.hstack([C, np.zeros((C.shape[0], 2 * m))])
    plant_scale = modal_scaling(A)
    scale = np.concatenate([plant_scale, np.ones(2 * m)])
    As = (scale[:, None] * Aa) / scale[None, :]
    Cs = Ca / scale[None, :]
    lam = np.linalg.eigvals(A)
    beta = max(disturbance_damping * om, 30.0)
    plant_target = pole_shift * lam.real + 1j * lam.imag
    osc_target = [-beta * (1.0 + 0.03 * j) + sgn * 1j * om for j in range(m) for sgn in (1.0, -1.0)]
    modal = n % 2 == 0 and not np.all(plant_scale == 1.0)
    Lam = sla.block_diag(
        pole_target_matrix(plant_target, n, modal_pairs(n) if modal else None),
        pole_target_matrix(osc_target, 2 * m, [(j, m + j) for j in range(m)]),
    )
    L = assign_observer_poles(As, Cs, Lam).K
    achieved = np.linalg.eigvals(As - L @ Cs)
    if np.max(achieved.real) >= 0:
        raise ValueError(
            "augmented observer pole placement failed (unstable result); "
            "the disturbance model is not observable at this speed"
        )
    filt = DiscreteFilter(
        As - L @ Cs, L, np.eye(n + 2 * m)[n : n + m], np.zeros((m, C.shape[0])), dt_s
    )
    c = filt.process(y)  # estimated cosine states c(t_k)
    return c @ S.T


def rotating_average(d1: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Two real vectors [Re W, Im W] / sqrt(2) (n, 2) of a synchronous history d1.

    W is the complex amplitude of d1 at the rotation angle phi, from the least-squares
    fit d1(k) ~ Re(W e^{i phi_k}) = a cos phi_k + b sin phi_k, W = a - i b (exact for a
    synchronous sinusoid of any length). For a noise-free synchronous sinusoid the SVD
    of the history (normalised by sqrt(k)) and of these two vectors coincide over whole
    revolutions (M M^T / k = Re W Re W^T / 2 + Im W Im W^T / 2); the fit only removes
    noise and the leakage of incomplete revolutions.
    """
    phi = np.asarray(angle_rad, dtype=float)
    basis = np.column_stack([np.cos(phi), np.sin(phi)])
    coef, *_ = np.linalg.lstsq(basis, np.asarray(d1, dtype=float), rcond=None)
    W = coef[0] - 1j * coef[1]
    return np.column_stack([W.real, W.imag]) / np.sqrt(2.0)


def count_significant(
    sigma: np.ndarray, rel_threshold: float = DEFAULT_REL_THRESHOLD, floor: float = 1e-3
) -> int:
    """Number of significant singular values: the largest relative drop.

    Among the sigma_i >= rel_threshold sigma_1, q is the index with the largest ratio
    sigma_q / sigma_{q+1} (sigma_{q+1} floored at ``floor`` sigma_1, so numerically zero
    values do not create spurious gaps).
    """
    s = np.asarray(sigma, dtype=float)
    if s.size == 0 or s[0] <= 0:
        return 0
    cand = int(np.sum(s >= rel_threshold * s[0]))
    nxt = np.concatenate([s[1:], [0.0]])
    ratios = s[:cand] / np.maximum(nxt[:cand], floor * s[0])
    return int(np.argmax(ratios)) + 1


def select_directions(
    M: ArrayLike,
    n_directions: int | str = "auto",
    rel_threshold: float = DEFAULT_REL_THRESHOLD,
    n_samples: int | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """SVD selection (15)-(16) of a vector set M (n, k).

    Returns
    -------
    E : (n, q) ndarray
        U[:, :q] diag(sigma_1..q) / sqrt(k).
    sigma : (min(n, k),) ndarray
        All singular values of M / sqrt(k), descending.
    q : int
    """
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[1] == 0:
        raise ValueError(f"M must be a non-empty (n, k) array, got shape {M.shape}")
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    s = s / np.sqrt(M.shape[1] if n_samples is None else n_samples)
    if isinstance(n_directions, str):
        if n_directions != "auto":
            raise ValueError(
                f"n_directions must be 'auto' or an integer >= 1, got {n_directions!r}"
            )
        q = count_significant(s, rel_threshold)
    else:
        q = int(n_directions)
        if not 1 <= q <= s.size:
            raise ValueError(f"n_directions must be in [1, {s.size}], got {n_directions!r}")
    # deterministic signs: the first entry (in state order) of at least half the largest
    # magnitude is positive. Not simply the largest entry: the isotropic rotor gives
    # x/y entries of equal magnitude, and a round-off-level tie must not flip a column
    U = U[:, :q]
    big = np.abs(U) >= 0.5 * np.abs(U).max(axis=0)
    sign = np.sign(U[np.argmax(big, axis=0), np.arange(q)])
    U = U * np.where(sign == 0, 1.0, sign)
    return U * s[:q], s, q


def discrete_to_continuous_input(A: ArrayLike, E_disc: ArrayLike, dt_s: float) -> np.ndarray:
    """Continuous input matrix E with ZOH equivalence: E_disc = (int_0^T e^{At} dt) E."""
    _, Gamma = zoh_input_matrix(A, dt_s)
    return np.linalg.solve(Gamma, np.asarray(E_disc, dtype=float))


def combine_estimates(
    estimates: Sequence[np.ndarray],
    n_directions: int | str = "auto",
    rel_threshold: float = DEFAULT_REL_THRESHOLD,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Stack per-speed matrices E_M = [E_1 ... E_N] (40) and select directions again.

    The singular values are divided by sqrt(N), N the number of estimates, so that
    E E^T approximates the average per-speed E_i E_i^T on the kept directions.
    """
    EM = np.hstack([np.asarray(E, dtype=float) for E in estimates])
    # scale so that E E^T approximates the average per-speed E_i E_i^T
    return select_directions(EM, n_directions, rel_threshold, n_samples=len(estimates))


def min_or(value: int | str, cap: int) -> int | str:
    """``min(value, cap)`` for an integer, ``cap`` for "auto"."""
    return cap if isinstance(value, str) else min(int(value), cap)


@dataclass
class UnknownInputEstimate:
    """Result of :func:`estimate_unknown_input_matrix`.

    Attributes
    ----------
    E : (n, q) ndarray
        Continuous-time unknown-input distribution matrix.
    singular_values : ndarray
        Singular values of the stacked per-speed estimates (descending).
    n_directions : int
    per_speed_singular_values : list of ndarray
    speeds_rad_s : ndarray
    method, basis : str
    far_left_hint : dict
    """

    E: np.ndarray
    singular_values: np.ndarray
    n_directions: int
    per_speed_singular_values: list = field(default_factory=list)
    speeds_rad_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    method: str = "observer"
    basis: str = "position"

    def info(self) -> dict:
        return {
            "estimation_method": self.method,
            "estimation_basis": self.basis,
            "estimation_speeds_hz": [float(s / (2 * np.pi)) for s in self.speeds_rad_s],
            "n_directions": int(self.n_directions),
            "singular_values_rel": [
                float(v / self.singular_values[0]) for v in self.singular_values
            ]
            if self.singular_values.size and self.singular_values[0] > 0
            else [],
        }


def estimate_unknown_input_matrix(
    kit: DesignKit,
    speeds_rad_s: ArrayLike,
    *,
    method: str = "observer",
    design_model: str = "zero_speed",
    basis: str = "position",
    n_modes: int | None = None,
    per_speed_directions: int | str = 6,
    n_directions: int | str = "auto",
    rel_threshold: float = DEFAULT_REL_THRESHOLD,
    duration_s: float = 0.5,
    settle_s: float = 0.2,
    seed: int = 0,
    average: bool = True,
) -> UnknownInputEstimate:
    """Estimate E from the kit's fault-free constant-speed recordings (Section 4.1).

    Parameters
    ----------
    kit : DesignKit
        Uses ``fault_free_recording``, ``zero_speed_model``, ``nominal_model``,
        ``noise_std_m`` and ``sample_rate_hz`` only.
    speeds_rad_s : sequence of float
        Constant speeds (rad/s) of the estimation recordings.
    method : {"observer", "deconvolution"}
    design_model : {"zero_speed", "physical"}
        A = A_G(0) (gyroscopic effect lumped into d) or A_G(Omega) of each recording
        from the nominal physical model (gyroscopic effect modelled; d = unbalances).
    basis : {"position", "force"}
        Admissible directions (see module docstring).
    n_modes : int or None
        Modes assumed excited; default min(n_sensors, n/2).
    per_speed_directions : int or "auto"
        Columns kept per speed (the paper keeps 6).
    n_directions : int or "auto"
        Columns of the final E; "auto" = largest singular-value drop
        (:func:`count_significant`).
    duration_s, settle_s : float
        Recording length and the initial part discarded (observer / deconvolution
        transient), s.
    seed : int
        Seed of the first recording (speed i uses seed + i).
    average : bool
        Observer method only: compress each speed's d1 history by
        :func:`rotating_average` before the SVD (same directions, less noise).
    """
    speeds = np.atleast_1d(np.asarray(speeds_rad_s, dtype=float))
    if speeds.size == 0 or np.any(speeds <= 0):
        raise ValueError(f"speeds_rad_s must be non-empty and > 0 rad/s, got {speeds_rad_s!r}")
    if method not in ("observer", "deconvolution"):
        raise ValueError(f"method must be 'observer' or 'deconvolution', got {method!r}")
    if design_model not in ("zero_speed", "physical"):
        raise ValueError(f"design_model must be 'zero_speed' or 'physical', got {design_model!r}")
    if not duration_s > settle_s >= 0:
        raise ValueError(f"need duration_s > settle_s >= 0, got {duration_s!r}, {settle_s!r}")
    A0, _, C = kit.zero_speed_model()
    A0 = np.asarray(A0, dtype=float)
    C = np.asarray(C, dtype=float)
    n = A0.shape[0]
    if n_modes is None:
        n_modes = min(np.linalg.matrix_rank(C), n // 2)
    S = input_basis(n, basis, n_modes)
    dt = 1.0 / float(kit.sample_rate_hz)
    nominal = kit.nominal_model() if design_model == "physical" else None
    per_speed = []
    per_speed_sv = []
    for i, om in enumerate(speeds):
        rec = kit.fault_free_recording(float(om), duration_s=duration_s, seed=seed + i)
        om_meas = float(np.mean(rec.speed_rad_s))
        A = A0 if nominal is None else nominal.A(om_meas)
        k0 = int(round(settle_s / dt))
        if method == "observer":
            d1 = augmented_observer_history(A, C, rec.y, dt, om_meas, S)
            if average:
                M = rotating_average(d1[k0:], rec.angle_rad[k0:])
                Ei, sv, _ = select_directions(
                    M, min_or(per_speed_directions, 2), rel_threshold, n_samples=1
                )
            else:
                Ei, sv, _ = select_directions(d1[k0:].T, per_speed_directions, rel_threshold)
        else:
            d1 = deconvolution_history(A, C, rec.y, dt, S)
            M = d1[k0:].T
            Ed, sv, _ = select_directions(M, per_speed_directions, rel_threshold)
            Ei = discrete_to_continuous_input(A, Ed, dt)
        per_speed.append(Ei)
        per_speed_sv.append(sv)
    E, s, q = combine_estimates(per_speed, n_directions, rel_threshold)
    return UnknownInputEstimate(E, s, q, per_speed_sv, speeds, method, basis)


def default_estimation_speeds(kit: DesignKit, n: int = 5) -> np.ndarray:
    """n constant speeds (rad/s) covering the kit's speed range (lowest at 10 % of max)."""
    lo, hi = (float(v) for v in kit.speed_range_rad_s)
    lo = max(lo, 0.1 * hi)
    return np.linspace(lo, hi, n)


def estimation_speeds_rad_s(kit: DesignKit, speeds_hz: Sequence[float] | None = None) -> np.ndarray:
    """Speeds (rad/s) of the fault-free estimation recordings: ``speeds_hz`` given in Hz,
    or :func:`default_estimation_speeds` when None."""
    if speeds_hz is None:
        return default_estimation_speeds(kit)
    return 2 * np.pi * np.asarray(speeds_hz, dtype=float)
