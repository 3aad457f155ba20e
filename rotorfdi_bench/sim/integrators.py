"""Time simulation of the truth model: exact at constant speed, exponential steps at variable speed.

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

Constant speed (:func:`simulate`, path ``"exact"``)
    The unbalance oscillator is appended to the state, ``z = [x, cos phi,
    sin phi, r cos phi, r sin phi]``. With Omega constant and r(t) affine on
    each piece (abrupt: constant; incipient ramp: slope rho = 1/ramp_s),
    ``z' = M z`` with the constant matrix

    .. math::

        M = \\begin{bmatrix} A & \\Omega^2 E_D & \\Omega^2 E_F \\\\
                             0 & \\Omega J & 0 \\\\ 0 & \\rho I & \\Omega J \\end{bmatrix},
        \\quad J = \\begin{bmatrix} 0 & -1 \\\\ 1 & 0 \\end{bmatrix},

    so one matrix exponential ``expm(h M)`` propagates the sinusoidal (and
    ramped sinusoidal) forcing exactly. The samples of a piece are computed
    without a per-sample Python loop ("lifted" recursion): with block length
    K, ``y[jK + l] = (C Phi^l) (Phi^K)^j z_0``, both power sequences built by
    doubling, the outputs one matrix product. An incipient bearing fault
    (which changes A itself) is applied as a staircase of
    ``bearing_ramp_stages`` equal steps of the stiffness loss.

Variable speed (path ``"variable"``)
    One exponential step per sample with the system matrix frozen at the
    interval midpoint, A_k = A(Omega(t_k + h/2)) (exponential midpoint rule,
    second order in the speed variation), and the forcing integrated with
    A_k exactly for its cubic interpolant through the exact forcing at
    t_k + i h/3, i = 0..3 (exponential quadrature; phi, phi', phi'' come
    from the analytic speed profile, so the angle is integrated exactly and
    the angular acceleration enters w). The weights are matrix phi-functions
    ``phi_j(h A)``, obtained from one exponential of a block matrix; they are
    tabulated on a speed grid (spacing <= ``grid_step_rad_s``, default 1 rad/s)
    and linearly interpolated in Omega (error ~ grid step squared). Measured
    against :func:`scipy.integrate.solve_ivp` (rtol 1e-10) for a run-up 0 ->
    800 rad/s through both resonances at 10 kHz: relative error 8e-8 at the
    default grid step (5e-9 at 0.25 rad/s); the tests require < 1e-4.

Both paths exist for one episode (:func:`simulate`) and for a list of
episodes (:func:`simulate_batch`), which gives results identical to one by
one (it shares work, e.g. the tabulated matrices of identical systems).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

__all__ = [
    "SpeedProfile",
    "ConstantSpeed",
    "PiecewiseLinearSpeed",
    "FluctuatingSpeed",
    "TruthSystem",
    "FaultTiming",
    "SimulationResult",
    "simulate",
    "simulate_batch",
    "steady_state",
    "highest_mode_hz",
    "check_sample_rate",
]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _expm_balanced(M: np.ndarray) -> np.ndarray:
    """expm of one (m, m) or a stack (k, m, m) of matrices, with diagonal balancing.

    Rotor matrices mix positions and velocities (||h A|| ~ h omega_max^2), which
    makes scaling-and-squaring slow; the similarity D^-1 M D (D a power-of-two
    diagonal from :func:`scipy.linalg.matrix_balance`, exact in floating point)
    brings the norm to ~ h omega_max without changing the result.
    """
    ref = M if M.ndim == 2 else M[0]
    _, (scale, _) = sla.matrix_balance(ref, permute=False, separate=True)
    Mb = M * (1.0 / scale)[:, None] * scale[None, :]
    ex = sla.expm(Mb)
    return ex * scale[:, None] * (1.0 / scale)[None, :]


# ----------------------------------------------------------------------------------------
# speed profiles
# ----------------------------------------------------------------------------------------
class SpeedProfile:
    """Rotation angle phi(t) (rad), speed Omega(t) = phi' (rad/s), acceleration phi'' (rad/s^2).

    Subclasses give all three analytically, so the unbalance forcing and the
    tachometer angle are exact at any time.
    """

    #: True when Omega is the same at all times (enables the exact path).
    is_constant: bool = False

    def evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(phi_rad, omega_rad_s, alpha_rad_s2)`` at times ``t_s`` (s)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError

    def speed_range(self, duration_s: float) -> tuple[float, float]:
        """(min, max) of Omega over [0, duration_s], rad/s (sampled, for grids and checks)."""
        t = np.linspace(0.0, duration_s, 2001)
        om = self.evaluate(t)[1]
        return float(om.min()), float(om.max())


@dataclass(frozen=True)
class ConstantSpeed(SpeedProfile):
    """Omega(t) = omega_rad_s, phi(t) = phase_rad + Omega t."""

    omega_rad_s: float
    phase_rad: float = 0.0
    is_constant: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        if not np.isfinite(self.omega_rad_s) or self.omega_rad_s < 0.0:
            raise ValueError(
                f"omega_rad_s must be a finite number >= 0 rad/s, got {self.omega_rad_s!r}"
            )

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        return (
            self.phase_rad + self.omega_rad_s * t,
            np.full_like(t, self.omega_rad_s),
            np.zeros_like(t),
        )

    def to_dict(self) -> dict:
        return {"kind": "constant", "omega_rad_s": self.omega_rad_s, "phase_rad": self.phase_rad}


@dataclass(frozen=True)
class PiecewiseLinearSpeed(SpeedProfile):
    """Omega linear between knots ``(times_s[i], speeds_rad_s[i])``, constant outside.

    Covers run-up, coast-down and speed steps (steps with a finite transition
    time; a jump in speed would need an infinite torque). phi is the exact
    integral (piecewise quadratic), phi'' piecewise constant.
    """

    times_s: tuple[float, ...]
    speeds_rad_s: tuple[float, ...]
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        s = np.asarray(self.speeds_rad_s, dtype=float)
        if t.ndim != 1 or t.size < 1 or t.shape != s.shape:
            raise ValueError("times_s and speeds_rad_s must be 1-D sequences of equal length >= 1")
        if np.any(np.diff(t) <= 0.0) or not np.all(np.isfinite(t)):
            raise ValueError(
                f"times_s must be finite and strictly increasing, got {self.times_s!r}"
            )
        if np.any(s < 0.0) or not np.all(np.isfinite(s)):
            raise ValueError(
                f"speeds_rad_s must be finite and >= 0 rad/s, got {self.speeds_rad_s!r}"
            )
        object.__setattr__(self, "times_s", tuple(float(v) for v in t))
        object.__setattr__(self, "speeds_rad_s", tuple(float(v) for v in s))

    @property
    def is_constant(self) -> bool:  # type: ignore[override]
        return len(set(self.speeds_rad_s)) == 1

    def _antiderivative(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        kt = np.asarray(self.times_s)
        ks = np.asarray(self.speeds_rad_s)
        slopes = np.diff(ks) / np.diff(kt) if kt.size > 1 else np.zeros(0)
        # integral of Omega from the first knot to every knot (trapezoid is exact here)
        F_knots = np.concatenate([[0.0], np.cumsum(0.5 * (ks[1:] + ks[:-1]) * np.diff(kt))])
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 1)
        dt = t - kt[i]
        inside = (t >= kt[0]) & (t < kt[-1])
        slope = np.where(
            inside, slopes[np.minimum(i, max(slopes.size - 1, 0))] if slopes.size else 0.0, 0.0
        )
        omega = ks[i] + slope * dt
        F = F_knots[i] + ks[i] * dt + 0.5 * slope * dt**2
        return F, omega, slope

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        F, omega, alpha = self._antiderivative(t)
        F0 = self._antiderivative(np.array(0.0))[0]
        return F - F0 + self.phase_rad, omega, alpha * np.ones_like(t)

    def to_dict(self) -> dict:
        return {
            "kind": "piecewise_linear",
            "times_s": list(self.times_s),
            "speeds_rad_s": list(self.speeds_rad_s),
            "phase_rad": self.phase_rad,
        }


@dataclass(frozen=True)
class FluctuatingSpeed(SpeedProfile):
    """Band-limited random fluctuation around a mean speed.

    ``Omega(t) = mean + sum_i a_i sin(2 pi f_i t + theta_i)`` with a finite set of
    frequencies f_i (Hz) inside the band; phi and phi'' are the exact integral
    and derivative. Draw the components with :meth:`random`.
    """

    mean_rad_s: float
    amplitudes_rad_s: tuple[float, ...]
    frequencies_hz: tuple[float, ...]
    phases_rad: tuple[float, ...]
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.amplitudes_rad_s)
        if len(self.frequencies_hz) != n or len(self.phases_rad) != n:
            raise ValueError(
                "amplitudes_rad_s, frequencies_hz and phases_rad must have equal length"
            )
        if any(f <= 0 for f in self.frequencies_hz):
            raise ValueError(f"frequencies_hz must be > 0 Hz, got {self.frequencies_hz!r}")
        if self.mean_rad_s - sum(abs(a) for a in self.amplitudes_rad_s) < 0.0:
            raise ValueError(
                "mean_rad_s must exceed the sum of |amplitudes_rad_s| (speed stays >= 0)"
            )
        for name in ("amplitudes_rad_s", "frequencies_hz", "phases_rad"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        mean_rad_s: float,
        std_rad_s: float,
        bandwidth_hz: float,
        n_components: int = 16,
    ) -> "FluctuatingSpeed":
        """Random fluctuation with standard deviation ``std_rad_s`` in (0, bandwidth_hz] Hz.

        Frequencies uniform in the band, phases uniform, equal amplitudes
        ``std * sqrt(2 / n)``, so the variance is std^2. The amplitude sum is
        capped so that the speed stays non-negative.
        """
        if not std_rad_s >= 0.0:
            raise ValueError(f"fluctuation_std_rad_s must be >= 0 rad/s, got {std_rad_s!r}")
        if not bandwidth_hz > 0.0:
            raise ValueError(f"fluctuation_bandwidth_hz must be > 0 Hz, got {bandwidth_hz!r}")
        f = rng.uniform(0.0, bandwidth_hz, n_components)
        f = np.maximum(f, 1e-3 * bandwidth_hz)
        th = rng.uniform(0.0, 2.0 * np.pi, n_components)
        a = np.full(n_components, std_rad_s * math.sqrt(2.0 / n_components))
        if a.sum() > 0.9 * mean_rad_s:
            a *= 0.9 * mean_rad_s / a.sum()
        return cls(float(mean_rad_s), tuple(a), tuple(f), tuple(th))

    @property
    def is_constant(self) -> bool:  # type: ignore[override]
        return not any(self.amplitudes_rad_s)

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        a = np.asarray(self.amplitudes_rad_s)
        w = 2.0 * np.pi * np.asarray(self.frequencies_hz)
        th = np.asarray(self.phases_rad)
        arg = t[..., None] * w + th
        omega = self.mean_rad_s + np.sin(arg) @ a
        alpha = np.cos(arg) @ (a * w)
        phi = self.phase_rad + self.mean_rad_s * t + (np.cos(th) - np.cos(arg)) @ (a / w)
        return phi, omega, alpha

    def to_dict(self) -> dict:
        return {
            "kind": "fluctuating",
            "mean_rad_s": self.mean_rad_s,
            "amplitudes_rad_s": list(self.amplitudes_rad_s),
            "frequencies_hz": list(self.frequencies_hz),
            "phases_rad": list(self.phases_rad),
            "phase_rad": self.phase_rad,
        }


# ----------------------------------------------------------------------------------------
# truth system and fault timing
# ----------------------------------------------------------------------------------------
@dataclass
class TruthSystem:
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

    @property
    def n_states(self) -> int:
        return self.A0.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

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

    def level(self, t_s: np.ndarray, h: float) -> np.ndarray:
        """Fault level r(t) in [0, 1] at times t_s (abrupt: right-continuous step)."""
        t = np.asarray(t_s, dtype=float)
        t_on = self.onset_index * h
        if self.ramp_samples == 0:
            return (t >= t_on - 1e-12 * h).astype(float)
        return np.clip((t - t_on) / (self.ramp_samples * h), 0.0, 1.0)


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
    """Largest damped natural frequency |Im lambda| / (2 pi) of A(Omega), Hz."""
    ev = np.linalg.eigvals(system.A0 + omega_rad_s * system.Ag)
    return float(np.abs(ev.imag).max() / (2.0 * np.pi))


def check_sample_rate(sample_rate_hz: float, highest_hz: float) -> None:
    """ValueError unless the highest mode lies below the Nyquist frequency."""
    if not np.isfinite(sample_rate_hz) or sample_rate_hz <= 0:
        raise ValueError(f"sample_rate_hz must be a finite number > 0 Hz, got {sample_rate_hz!r}")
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
    A = system.A0 + omega_rad_s * system.Ag
    if system.dA_fault is not None and bearing_level:
        A = A + bearing_level * system.dA_fault
    E = system.E_unbalance.copy()
    if system.E_fault is not None and fault_level:
        E = E + fault_level * system.E_fault
    rhs = E @ np.array([1.0, -1.0j]) * (omega_rad_s**2 - 1j * alpha_rad_s2)
    X = np.linalg.solve(1j * omega_rad_s * np.eye(A.shape[0]) - A, rhs)
    return np.real(X * np.exp(1j * phi_rad))


# ----------------------------------------------------------------------------------------
# exact constant-speed path
# ----------------------------------------------------------------------------------------
def _augmented(
    A: np.ndarray, omega: float, E_D: np.ndarray, E_F: np.ndarray | None, rho: float
) -> np.ndarray:
    n = A.shape[0]
    m = n + (4 if E_F is not None else 2)
    M = np.zeros((m, m))
    M[:n, :n] = A
    M[:n, n : n + 2] = omega**2 * E_D
    M[n : n + 2, n : n + 2] = omega * _J
    if E_F is not None:
        M[:n, n + 2 : n + 4] = omega**2 * E_F
        M[n + 2 : n + 4, n : n + 2] = rho * np.eye(2)
        M[n + 2 : n + 4, n + 2 : n + 4] = omega * _J
    return M


def _block_length(n_samples: int, n_outputs: int) -> int:
    k = max(1.0, math.sqrt(n_samples / max(n_outputs, 1)))
    return int(2 ** max(0, round(math.log2(k))))


def _lifted(
    Phi: np.ndarray, Cz: np.ndarray, z0: np.ndarray, L: int
) -> tuple[np.ndarray, np.ndarray]:
    """Outputs y_l = Cz Phi^l z0 (l < L) and z_L = Phi^L z0 for a stack of N systems.

    ``Phi`` (N, m, m), ``Cz`` (ny, m), ``z0`` (N, m) -> ``Y`` (N, L, ny), ``z_L`` (N, m).
    No per-sample loop: with K a power of two, ``Obs[l] = Cz Phi^l`` (l < K) and
    ``Z[j] = (Phi^K)^j z0`` are built by doubling, and ``y[jK + l] = Obs[l] Z[j]``
    is one matrix product per system. A single system is a stack of one, so
    batched and one-by-one results are identical.
    """
    N, m, _ = Phi.shape
    ny = Cz.shape[0]
    K = _block_length(L, ny)
    Obs = np.broadcast_to(Cz, (N, 1, ny, m))
    P = Phi
    while Obs.shape[1] < K:  # Obs[:, l] = Cz Phi^l, P = Phi^(Obs.shape[1])
        Obs = np.concatenate([Obs, Obs @ P[:, None]], axis=1)
        P = P @ P
    nb = -(-L // K)
    Z = z0[:, None, :]
    Q = P  # Phi^K
    while Z.shape[1] < nb:  # Z[:, j] = (Phi^K)^j z0
        Z = np.concatenate([Z, Z @ np.swapaxes(Q, 1, 2)], axis=1)
        if Z.shape[1] < nb:
            Q = Q @ Q
    Z = Z[:, :nb]
    Ot = np.swapaxes(Obs.reshape(N, K * ny, m), 1, 2)  # (N, m, K ny)
    Y = (Z @ Ot).reshape(N, nb * K, ny)[:, :L]
    rem = L - (nb - 1) * K
    zL = (np.linalg.matrix_power(Phi, rem) @ Z[:, -1, :, None])[..., 0]
    return Y, zL


def _pieces(n_samples: int, timing: FaultTiming, has_bearing: bool, stages: int) -> list[tuple]:
    """Constant-matrix pieces: (start, stop, r_start, rho_per_s_factor, bearing_level)."""
    on = timing.onset_index
    R = timing.ramp_samples
    bounds = [(0, min(on, n_samples), "pre")]
    if on < n_samples:
        if R == 0:
            bounds.append((on, n_samples, "full"))
        else:
            end = min(on + R, n_samples)
            if has_bearing:
                st = max(1, min(stages, R))
                edges = [on + (R * j) // st for j in range(st + 1)]
                for j in range(st):
                    a, b = edges[j], min(edges[j + 1], n_samples)
                    if a < b:
                        bounds.append((a, b, ("stage", (j + 0.5) / st)))
            else:
                bounds.append((on, end, "ramp"))
            if on + R < n_samples:
                bounds.append((on + R, n_samples, "full"))
    return [b for b in bounds if b[0] < b[1]]


def _piece_params(system: TruthSystem, timing: FaultTiming, kind, h: float) -> tuple[float, float]:
    """(rho, bearing level) of one constant-matrix piece."""
    rho = 1.0 / (timing.ramp_samples * h) if kind == "ramp" else 0.0
    b_level = 0.0
    if system.dA_fault is not None:
        b_level = kind[1] if isinstance(kind, tuple) else (0.0 if kind == "pre" else 1.0)
    return rho, b_level


def _exact_signature(
    system: TruthSystem, n_samples: int, timing: FaultTiming, stages: int
) -> tuple:
    """Episodes with equal signatures are simulated as one stack."""
    pieces = _pieces(n_samples, timing, system.dA_fault is not None, stages)
    return (
        tuple((a, b) for a, b, _ in pieces),
        system.n_states,
        system.n_outputs,
        system.E_fault is not None,
        system.C.tobytes() if system.C.size < 4096 else id(system.C),
    )


def _simulate_exact_group(
    items: list[tuple], n_samples: int, h: float, bearing_ramp_stages: int, cache: dict | None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact path for episodes ``(system, profile, timing, x0)`` with one signature."""
    N = len(items)
    sys0 = items[0][0]
    n = sys0.n_states
    m = n + (4 if sys0.E_fault is not None else 2)
    Cz = np.zeros((sys0.n_outputs, m))
    Cz[:, :n] = sys0.C
    ys = None
    X = np.stack([it[3] for it in items])
    piece_lists = [
        _pieces(n_samples, it[2], it[0].dA_fault is not None, bearing_ramp_stages) for it in items
    ]
    for p in range(len(piece_lists[0])):
        start, stop = piece_lists[0][p][:2]
        Phis = np.empty((N, m, m))
        Z0 = np.zeros((N, m))
        for i, (system, profile, timing, _) in enumerate(items):
            kind = piece_lists[i][p][2]
            omega = float(profile.evaluate(np.array([0.0]))[1][0])
            rho, b_level = _piece_params(system, timing, kind, h)
            key = (system.key(), omega, rho, b_level, h)
            Phi = None if cache is None else cache.get(key)
            if Phi is None:
                A = system.A0 + omega * system.Ag
                if b_level:
                    A = A + b_level * system.dA_fault
                Phi = _expm_balanced(
                    h * _augmented(A, omega, system.E_unbalance, system.E_fault, rho)
                )
                if cache is not None:
                    cache[key] = Phi
            Phis[i] = Phi
            t_start = start * h
            phi = float(profile.evaluate(np.array([t_start]))[0][0])
            Z0[i, :n] = X[i]
            Z0[i, n : n + 2] = (math.cos(phi), math.sin(phi))
            if system.E_fault is not None:
                r_start = float(timing.level(np.array([t_start]), h)[0])
                Z0[i, n + 2 : n + 4] = r_start * Z0[i, n : n + 2]
        Y, ZL = _lifted(Phis, Cz, Z0, stop - start)
        if start == 0 and stop == n_samples:
            ys = Y  # one piece: no copy
        else:
            if ys is None:
                ys = np.empty((N, n_samples, sys0.n_outputs))
            ys[:, start:stop] = Y
        X = ZL[:, :n]
    return [(ys[i], X[i].copy()) for i in range(N)]


# ----------------------------------------------------------------------------------------
# variable-speed path (exponential midpoint + exponential quadrature, tabulated in Omega)
# ----------------------------------------------------------------------------------------
_SIGMA = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
# Q_i = sum_j (V^-1)_{j i} j! phi_{j+1}(hA) hG with V_{ij} = sigma_i^j
_VINV = np.linalg.inv(np.vander(_SIGMA, 4, increasing=True))
_FACT = np.array([1.0, 1.0, 2.0, 6.0])


def _phi_table(
    A0: np.ndarray, Ag: np.ndarray, G: np.ndarray, speeds: np.ndarray, h: float
) -> np.ndarray:
    """(n_speeds, n, n + 4 n_in) tables [Phi | Q_0 | Q_1 | Q_2 | Q_3] at the given speeds."""
    n, n_in = G.shape
    size = n + 4 * n_in
    big = np.zeros((speeds.size, size, size))
    big[:, :n, :n] = h * (A0[None] + speeds[:, None, None] * Ag[None])
    big[:, :n, n : n + n_in] = h * G
    for j in range(3):
        a = n + j * n_in
        big[:, a : a + n_in, a + n_in : a + 2 * n_in] = np.eye(n_in)
    ex = _expm_balanced(big)
    Phi = ex[:, :n, :n]
    blocks = [ex[:, :n, n + j * n_in : n + (j + 1) * n_in] for j in range(4)]  # phi_{j+1}(hA) hG
    Qs = [sum(_VINV[j, i] * _FACT[j] * blocks[j] for j in range(4)) for i in range(4)]
    return np.concatenate([Phi] + Qs, axis=2)


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    """Nodes j * step (a lattice fixed by ``step`` alone) covering [lo, hi], at least 2.

    A fixed lattice makes the interpolated matrices depend on the speed only,
    not on the range an episode happens to cover: the samples before a fault
    onset are then the same as in the fault-free episode.
    """
    j0 = math.floor(lo / step)
    j1 = max(math.ceil(hi / step), j0 + 1)
    return np.arange(j0, j1 + 1) * step


def _simulate_variable(
    system: TruthSystem,
    profile: SpeedProfile,
    n_samples: int,
    h: float,
    timing: FaultTiming,
    x0: np.ndarray,
    u: np.ndarray | None,
    grid_step_rad_s: float,
    bearing_ramp_stages: int,
    cache: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(n_samples)
    # exact forcing at the 4 quadrature nodes of every step (the nodes 0 and 1 are shared)
    t_nodes = (k[:, None] + _SIGMA[None, :]) * h
    phi, om, al = profile.evaluate(t_nodes)
    w1 = om**2 * np.cos(phi) + al * np.sin(phi)
    w2 = om**2 * np.sin(phi) - al * np.cos(phi)
    channels = [w1, w2]
    Gcols = [system.E_unbalance]
    if system.E_fault is not None:
        # abrupt fault: level constant on each step (jump at a step boundary)
        if timing.ramp_samples == 0:
            r = (k >= timing.onset_index).astype(float)[:, None] * np.ones((1, 4))
        else:
            r = timing.level(t_nodes, h)
        channels += [r * w1, r * w2]
        Gcols.append(system.E_fault)
    if u is not None:
        for j in range(u.shape[1]):
            channels.append(np.repeat(u[:, j : j + 1], 4, axis=1))
        Gcols.append(system.B)
    G = np.hstack(Gcols)
    n_in = G.shape[1]
    # g[k] = [channels at node 0 | node 1 | node 2 | node 3]
    ch = np.stack(channels, axis=-1)  # (n_samples, 4, n_in)
    g = ch.reshape(n_samples, 4 * n_in)
    om_mid = profile.evaluate((k + 0.5) * h)[1]
    # bearing-fault level per step (staircase during a ramp)
    if system.dA_fault is not None:
        on, R = timing.onset_index, timing.ramp_samples
        b_level = np.zeros(n_samples)
        if R == 0:
            b_level[k >= on] = 1.0
        else:
            st = max(1, min(bearing_ramp_stages, R))
            edges = np.array([on + (R * j) // st for j in range(st + 1)])
            b_level[k >= on] = 1.0
            for j in range(st):
                b_level[(k >= edges[j]) & (k < edges[j + 1])] = (j + 0.5) / st
    else:
        b_level = np.zeros(n_samples)
    tables = []
    index = np.empty(n_samples, dtype=np.int64)
    weight = np.empty(n_samples)
    offset = 0
    for level in np.unique(b_level):
        sel = b_level == level
        lo, hi = float(om_mid[sel].min()), float(om_mid[sel].max())
        speeds = _grid(lo, hi, grid_step_rad_s)
        A0 = system.A0 if level == 0.0 else system.A0 + level * system.dA_fault
        key = (system.key(), "var", float(level), lo, hi, grid_step_rad_s, h, n_in)
        tab = None if cache is None else cache.get(key)
        if tab is None:
            tab = _phi_table(A0, system.Ag, G, speeds, h)
            if cache is not None:
                cache[key] = tab
        pos = (om_mid[sel] - speeds[0]) / (speeds[1] - speeds[0])
        i = np.clip(np.floor(pos).astype(np.int64), 0, speeds.size - 2)
        index[sel] = i + offset
        weight[sel] = pos - i
        tables.append(tab)
        offset += speeds.size
    table = np.concatenate(tables, axis=0)
    n = system.n_states
    # x_{k+1} = W_k [x_k; g_k] with W_k = T[i] + w (T[i+1] - T[i]) (linear interpolation in Omega).
    # The forcing part does not depend on x: computed for all steps first, grouped by node.
    q = np.empty((n_samples, n))
    for i in np.unique(index):
        sel = np.flatnonzero(index == i)
        Qi = table[i, :, n:]
        dQ = table[i + 1, :, n:] - Qi
        gs = g[sel]
        q[sel] = gs @ Qi.T + weight[sel, None] * (gs @ dQ.T)
    # state part: one (2n x n) product per step with the stacked [Phi_i; Phi_{i+1} - Phi_i]
    Phi = table[:, :, :n]
    stacked = np.concatenate([Phi[:-1], Phi[1:] - Phi[:-1]], axis=1)
    X = np.empty((n_samples, n))
    x = x0.copy()
    for step in range(n_samples):
        X[step] = x
        r = stacked[index[step]] @ x
        x = r[:n] + weight[step] * r[n:] + q[step]
    return X @ system.C.T, x


# ----------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------
def _check_common(
    system: TruthSystem, n_samples: int, sample_rate_hz: float, u
) -> np.ndarray | None:
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    if not np.isfinite(sample_rate_hz) or sample_rate_hz <= 0:
        raise ValueError(f"sample_rate_hz must be a finite number > 0 Hz, got {sample_rate_hz!r}")
    if u is None:
        return None
    u = np.asarray(u, dtype=float)
    if u.shape != (n_samples, system.n_inputs):
        raise ValueError(f"u must have shape ({n_samples}, {system.n_inputs}), got {u.shape}")
    if not np.any(u):
        return None
    return u


def _prepare(
    system,
    profile,
    n_samples,
    sample_rate_hz,
    timing,
    u,
    x0,
    method,
    grid_step_rad_s,
    bearing_ramp_stages,
):
    timing = timing or FaultTiming()
    u = _check_common(system, n_samples, sample_rate_hz, u)
    if method not in ("auto", "exact", "variable"):
        raise ValueError(f"method must be 'auto', 'exact' or 'variable', got {method!r}")
    if not grid_step_rad_s > 0:
        raise ValueError(f"grid_step_rad_s must be > 0 rad/s, got {grid_step_rad_s!r}")
    if int(bearing_ramp_stages) != bearing_ramp_stages or bearing_ramp_stages < 1:
        raise ValueError(
            f"bearing_ramp_stages must be an integer >= 1, got {bearing_ramp_stages!r}"
        )
    exact = method == "exact" or (method == "auto" and profile.is_constant and u is None)
    if exact and not profile.is_constant:
        raise ValueError("method='exact' needs a constant speed profile")
    if exact and u is not None:
        raise ValueError(
            "method='exact' supports u = 0 only; use method='variable' with actuator input"
        )
    h = 1.0 / float(sample_rate_hz)
    t = np.arange(n_samples) * h
    phi, om, al = profile.evaluate(t)
    if isinstance(x0, str):
        if x0 != "steady":
            raise ValueError(f"x0 must be an array or 'steady', got {x0!r}")
        r0 = float(timing.level(np.array([0.0]), h)[0])
        x0 = steady_state(
            system, float(om[0]), float(phi[0]), float(al[0]), fault_level=r0, bearing_level=r0
        )
    else:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (system.n_states,):
            raise ValueError(f"x0 must have shape ({system.n_states},), got {x0.shape}")
    level = timing.level(t, h) if timing.onset_index < n_samples else np.zeros(n_samples)
    return exact, timing, u, x0, (phi, om, level)


def simulate(
    system: TruthSystem,
    profile: SpeedProfile,
    n_samples: int,
    sample_rate_hz: float,
    timing: FaultTiming | None = None,
    u: np.ndarray | None = None,
    x0: np.ndarray | str = "steady",
    method: str = "auto",
    grid_step_rad_s: float = 1.0,
    bearing_ramp_stages: int = 20,
    cache: dict | None = None,
) -> SimulationResult:
    """Sampled noise-free response of ``system`` driven by its unbalance along ``profile``.

    Parameters
    ----------
    system : TruthSystem
    profile : SpeedProfile
        Speed, angle and angular acceleration (analytic).
    n_samples : int
        Samples at t_k = k / sample_rate_hz, k = 0..n_samples-1.
    sample_rate_hz : float
        Hz.
    timing : FaultTiming, optional
        When ``system.E_fault`` / ``system.dA_fault`` act (default: never).
    u : (n_samples, n_u) ndarray, optional
        Actuator voltages (V), zero-order hold; default 0.
    x0 : (n,) ndarray or ``"steady"``
        Initial state; ``"steady"`` (default) starts in the (quasi-)steady
        unbalance response at t = 0, so episodes have no start-up transient.
    method : ``"auto"`` | ``"exact"`` | ``"variable"``
        ``"auto"`` uses the exact path when the speed is constant and u = 0.
    grid_step_rad_s : float
        Tabulation step of the variable-speed path, rad/s.
    bearing_ramp_stages : int
        Staircase steps of an incipient bearing fault (>= 1).
    cache : dict, optional
        Memo for discretised matrices (shared within a batch).
    """
    return simulate_batch(
        [system],
        [profile],
        n_samples,
        sample_rate_hz,
        timings=[timing],
        us=[u],
        x0s=[x0],
        method=method,
        grid_step_rad_s=grid_step_rad_s,
        bearing_ramp_stages=bearing_ramp_stages,
        cache=cache,
    )[0]


#: Episodes per stacked exact-path computation.
_STACK = 16


def simulate_batch(
    systems,
    profiles,
    n_samples: int,
    sample_rate_hz: float,
    timings=None,
    us=None,
    x0s=None,
    method: str = "auto",
    grid_step_rad_s: float = 1.0,
    bearing_ramp_stages: int = 20,
    cache: dict | None = None,
) -> list[SimulationResult]:
    """:func:`simulate` for many episodes; results identical to one-by-one calls.

    Constant-speed episodes with the same fault-piece layout are propagated as
    one stack of systems (:func:`_lifted`); discretised matrices are shared
    between episodes with the same ``TruthSystem`` object and speed. A single
    :func:`simulate` call is a batch of one, so the arithmetic is the same.
    """
    systems = list(systems)
    profiles = list(profiles)
    N = len(systems)
    if len(profiles) != N:
        raise ValueError(f"profiles must have one entry per system ({N}), got {len(profiles)}")
    timings = [None] * N if timings is None else list(timings)
    us = [None] * N if us is None else list(us)
    x0s = ["steady"] * N if x0s is None else list(x0s)
    for name, lst in (("timings", timings), ("us", us), ("x0s", x0s)):
        if len(lst) != N:
            raise ValueError(f"{name} must have one entry per system ({N}), got {len(lst)}")
    cache = {} if cache is None else cache
    h = 1.0 / float(sample_rate_hz) if np.isfinite(sample_rate_hz) and sample_rate_hz > 0 else None
    prepared = [
        _prepare(
            s, p, n_samples, sample_rate_hz, tm, u, x0, method, grid_step_rad_s, bearing_ramp_stages
        )
        for s, p, tm, u, x0 in zip(systems, profiles, timings, us, x0s, strict=True)
    ]
    outputs: list[tuple | None] = [None] * N
    groups: dict[tuple, list[int]] = {}
    for i, (exact, timing, u, x0, _) in enumerate(prepared):
        if exact:
            sig = _exact_signature(systems[i], n_samples, timing, bearing_ramp_stages)
            groups.setdefault(sig, []).append(i)
        else:
            outputs[i] = _simulate_variable(
                systems[i],
                profiles[i],
                n_samples,
                h,
                timing,
                x0,
                u,
                grid_step_rad_s,
                bearing_ramp_stages,
                cache,
            )
    for group in groups.values():
        # stacks of at most _STACK episodes: the working set stays cache-sized, which is
        # several times faster than one huge stack
        for c in range(0, len(group), _STACK):
            idx = group[c : c + _STACK]
            items = [(systems[i], profiles[i], prepared[i][1], prepared[i][3]) for i in idx]
            outs = _simulate_exact_group(items, n_samples, h, bearing_ramp_stages, cache)
            for i, out in zip(idx, outs, strict=True):
                outputs[i] = out
    results = []
    for (y, xf), (_, _, _, _, (phi, om, level)) in zip(outputs, prepared, strict=True):
        results.append(SimulationResult(y, phi, om, xf, level))
    return results
