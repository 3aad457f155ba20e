"""Baseline detectors: plain observer, synchronous (1x) signal analysis, speed-scheduled oracle.

* :class:`ObserverDetector` (``observer``) - steady-state Kalman filter on the
  zero-speed nominal model A_G(0), residual r = y - C x_hat, no decoupling of
  unbalances or gyroscopic effect. Process noise on the modal forces with intensity
  ``force_noise`` (N^2 s per modal force, i.e. W = force_noise^2 S_f S_f^T), measurement
  noise the kit's sigma_n^2.
* :class:`SignalDetector` (``signal``) - model free: the synchronous phasor of every
  sensor, P(t) = 2 LPF{y(t) e^{-i phi(t)}} with phi the tachometer angle and a
  2nd-order Butterworth low-pass (``demod_cutoff_hz``), compared with a healthy
  reference phasor table P_ref(Omega) measured on the kit's fault-free recordings at
  ``n_reference_speeds`` speeds (linear interpolation in speed). Residual channels:
  Re and Im of P - P_ref(Omega(t)) per sensor (2 p channels).
* :class:`OracleDetector` (``oracle``) - speed-scheduled observer on the physical model
  A_G(Omega(t)) = A + Omega A_g with the measured speed, plus the healthy unbalance
  forcing modelled with the tachometer angle: x_hat' = A_G(Omega) x_hat + B u
  + E_u w(phi, Omega) + L(Omega) (y - C x_hat), w = Omega^2 [cos phi, sin phi]
  (the phi'' terms are neglected). E_u = S_f [Re theta, -Im theta] is identified by
  least squares from fault-free phasors at several speeds (the complex modal-force
  amplitude theta). L(Omega) is the Kalman gain of A_G(Omega) on a coarse speed grid
  (nearest point); the discrete matrices are tabulated on a fine speed grid
  (``speed_step_rad_s``). An upper reference: it knows A_g and measures the speed.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.signal import butter, lfilter, lfilter_zi

from .base import BaseDetector
from .estimation import _modal_scaling, input_basis
from .lti import LinearInitialState, LinearResidualGenerator, foh_discretize

__all__ = [
    "ObserverDetector",
    "SignalDetector",
    "OracleDetector",
    "kalman_gain",
    "synchronous_phasor",
]


def kalman_gain(A, C, force_noise: float, noise_std_m: float, n_modes: int | None = None):
    """Continuous steady-state Kalman gain with process noise on the modal force rows."""
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    n = A.shape[0]
    sc = _modal_scaling(A)
    As = sc[:, None] * A / sc[None, :]
    Cs = C / sc[None, :] / noise_std_m
    S = input_basis(n, "force", n_modes)
    W = (force_noise**2) * (sc[:, None] * S) @ (sc[:, None] * S).T
    Y = sla.solve_continuous_are(
        As.T, Cs.T, W + 1e-12 * np.trace(W) / n * np.eye(n), np.eye(C.shape[0])
    )
    Ls = Y @ Cs.T
    return (Ls / sc[:, None]) / noise_std_m


def synchronous_phasor(y: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Complex 1x amplitude 2 mean(y e^{-i phi}) per column of y (steady state)."""
    return 2.0 * np.mean(np.asarray(y) * np.exp(-1j * np.asarray(angle_rad))[:, None], axis=0)


class ObserverDetector(BaseDetector):
    """Kalman-filter residual on the non-rotating model, no decoupling.

    Parameters
    ----------
    force_noise : float
        Modal force process-noise intensity (N s^0.5 per sqrt(kg)); larger = faster filter.
    (remaining) : see :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "observer"

    def __init__(
        self,
        force_noise=1.0,
        window_s=0.05,
        warmup_s=0.25,
        target_false_alarm=0.01,
        evaluation="rms",
        cusum_drift=0.5,
        n_calibration=10,
        calibration_seed=0,
    ):
        self.force_noise = force_noise
        self._init_evaluation(
            window_s,
            warmup_s,
            target_false_alarm,
            evaluation,
            cusum_drift,
            n_calibration,
            calibration_seed,
        )

    def _design(self, kit) -> dict:
        if not float(self.force_noise) > 0:
            raise ValueError(f"force_noise must be > 0, got {self.force_noise!r}")
        A, B, C = (np.asarray(M, dtype=float) for M in kit.zero_speed_model())
        L = kalman_gain(A, C, float(self.force_noise), max(float(kit.noise_std_m), 1e-12))
        p = C.shape[0]
        Cp = np.linalg.pinv(C)
        self.L_ = L
        self.generator_ = LinearResidualGenerator(
            A - L @ C,
            B,
            L,
            -C,
            np.zeros((p, B.shape[1])),
            np.eye(p),
            1.0 / kit.sample_rate_hz,
            x0_of_y=LinearInitialState(Cp),
        )
        poles = np.linalg.eigvals(A - L @ C)
        return {
            "model": "zero_speed",
            "poles_re_im": [
                [float(z.real), float(z.imag)] for z in poles[np.lexsort((poles.imag, poles.real))]
            ],
        }

    def _generator_reset(self) -> None:
        self.generator_.reset()

    def _generator_process(self, frame) -> np.ndarray:
        return self.generator_.process(frame)


class SignalDetector(BaseDetector):
    """Synchronous 1x amplitude and phase per sensor against a healthy reference.

    Parameters
    ----------
    demod_cutoff_hz : float
        Cut-off of the demodulation low-pass (Hz, > 0).
    n_reference_speeds : int
        Speeds of the healthy reference table over the kit's range (>= 2).
    reference_duration_s : float
        Length of each reference recording (s).
    (remaining) : see :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "signal"

    def __init__(
        self,
        demod_cutoff_hz=5.0,
        n_reference_speeds=40,
        reference_duration_s=0.15,
        window_s=0.05,
        warmup_s=0.25,
        target_false_alarm=0.01,
        evaluation="rms",
        cusum_drift=0.5,
        n_calibration=10,
        calibration_seed=0,
    ):
        self.demod_cutoff_hz = demod_cutoff_hz
        self.n_reference_speeds = n_reference_speeds
        self.reference_duration_s = reference_duration_s
        self._init_evaluation(
            window_s,
            warmup_s,
            target_false_alarm,
            evaluation,
            cusum_drift,
            n_calibration,
            calibration_seed,
        )

    def _design(self, kit) -> dict:
        fs = float(kit.sample_rate_hz)
        if not 0 < float(self.demod_cutoff_hz) < 0.5 * fs:
            raise ValueError(
                f"demod_cutoff_hz must lie in (0, {0.5 * fs}) Hz, got {self.demod_cutoff_hz!r}"
            )
        if int(self.n_reference_speeds) < 2:
            raise ValueError(
                f"n_reference_speeds must be an integer >= 2, got {self.n_reference_speeds!r}"
            )
        lo, hi = kit.speed_range_rad_s
        speeds = np.linspace(max(float(lo), 1.0), float(hi), int(self.n_reference_speeds))
        table = []
        for i, om in enumerate(speeds):
            rec = kit.fault_free_recording(
                float(om), duration_s=float(self.reference_duration_s), seed=i
            )
            k0 = rec.n_samples // 3  # steady state from the start; skip a margin anyway
            table.append(synchronous_phasor(rec.y[k0:], rec.angle_rad[k0:]))
        self.reference_speeds_rad_s_ = speeds
        self.reference_phasors_ = np.array(table)  # (n_speeds, p)
        self.b_, self.a_ = butter(2, float(self.demod_cutoff_hz) / (0.5 * fs))
        self._zi0 = lfilter_zi(self.b_, self.a_)
        return {
            "reference_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "demod_cutoff_hz": float(self.demod_cutoff_hz),
        }

    def _generator_reset(self) -> None:
        self._zi = None

    def _reference(self, omega: np.ndarray) -> np.ndarray:
        sp = self.reference_speeds_rad_s_
        ref = self.reference_phasors_
        out = np.empty((omega.size, ref.shape[1]), dtype=complex)
        for j in range(ref.shape[1]):
            out[:, j] = np.interp(omega, sp, ref[:, j].real) + 1j * np.interp(
                omega, sp, ref[:, j].imag
            )
        return out

    def _generator_process(self, frame) -> np.ndarray:
        y = np.asarray(frame.y, dtype=float)
        if y.shape[0] == 0:
            return np.empty((0, 2 * y.shape[1]))
        prod = 2.0 * y * np.exp(-1j * np.asarray(frame.angle_rad))[:, None]
        if self._zi is None:
            # start the demodulation filter in the healthy steady state of the first speed:
            # no start-up transient, and no information beyond the healthy reference
            start = self._reference(np.asarray(frame.speed_rad_s[:1], dtype=float))[0]
            self._zi = self._zi0[:, None] * start[None, :]
        ph, self._zi = lfilter(self.b_, self.a_, prod, axis=0, zi=self._zi)
        res = ph - self._reference(np.asarray(frame.speed_rad_s, dtype=float))
        return np.hstack([res.real, res.imag])


class OracleDetector(BaseDetector):
    """Speed-scheduled observer with the modelled gyroscopic matrix and unbalance forcing.

    Parameters
    ----------
    force_noise : float
        Kalman process-noise intensity on the modal forces (see :func:`kalman_gain`);
        small (default 0.01) = low-gain observer close to a speed-scheduled simulation, so
        that a synchronous fault force is not absorbed into the state estimate. The
        observer starts at the modelled healthy periodic steady state of the first sample.
    identification_speeds_hz : sequence of float or None
        Speeds of the fault-free recordings used to identify E_u; None = 8 speeds over
        the range.
    speed_step_rad_s : float
        Step of the tabulated discrete matrices (rad/s).
    gain_grid_points : int
        Speeds at which the Kalman gain is computed (nearest is used).
    (remaining) : see :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "oracle"

    def __init__(
        self,
        force_noise=0.01,
        identification_speeds_hz=None,
        speed_step_rad_s=1.0,
        gain_grid_points=12,
        window_s=0.05,
        warmup_s=0.25,
        target_false_alarm=0.01,
        evaluation="rms",
        cusum_drift=0.5,
        n_calibration=10,
        calibration_seed=0,
    ):
        self.force_noise = force_noise
        self.identification_speeds_hz = identification_speeds_hz
        self.speed_step_rad_s = speed_step_rad_s
        self.gain_grid_points = gain_grid_points
        self._init_evaluation(
            window_s,
            warmup_s,
            target_false_alarm,
            evaluation,
            cusum_drift,
            n_calibration,
            calibration_seed,
        )

    def _design(self, kit) -> dict:
        if not float(self.speed_step_rad_s) > 0:
            raise ValueError(f"speed_step_rad_s must be > 0 rad/s, got {self.speed_step_rad_s!r}")
        nom = kit.nominal_model()
        A0, B, C = nom.A0, nom.B, nom.C
        n = A0.shape[0]
        S = input_basis(n, "force")
        lo, hi = kit.speed_range_rad_s
        speeds = (
            np.linspace(max(float(lo), 0.1 * float(hi)), float(hi), 8)
            if self.identification_speeds_hz is None
            else 2 * np.pi * np.asarray(self.identification_speeds_hz, dtype=float)
        )
        rows, rhs = [], []
        for i, om in enumerate(speeds):
            rec = kit.fault_free_recording(float(om), duration_s=0.3, seed=100 + i)
            om_m = float(np.mean(rec.speed_rad_s))
            Y = synchronous_phasor(rec.y, rec.angle_rad)
            G = C @ np.linalg.solve(1j * om_m * np.eye(n) - nom.A(om_m), S) * om_m**2
            # weight every speed equally in relative terms
            w = 1.0 / max(np.linalg.norm(Y), 1e-30)
            rows.append(w * G)
            rhs.append(w * Y)
        theta = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        E_u = S @ np.column_stack([theta.real, -theta.imag])
        self.E_u_ = E_u
        # tabulated discretisation over the speed range (with margin)
        step = float(self.speed_step_rad_s)
        grid = np.arange(0.0, 1.1 * float(kit.max_speed_rad_s) + step, step)
        ggrid = np.linspace(0.0, 1.1 * float(kit.max_speed_rad_s), int(self.gain_grid_points))
        gains = [
            kalman_gain(nom.A(om), C, float(self.force_noise), max(float(kit.noise_std_m), 1e-12))
            for om in ggrid
        ]
        dt = 1.0 / float(kit.sample_rate_hz)
        Bin = None
        self._Phi, self._Ga, self._Gb = [], [], []
        worst = -np.inf
        for om in grid:
            L = gains[int(np.argmin(np.abs(ggrid - om)))]
            Acl = nom.A(om) - L @ C
            worst = max(worst, float(np.max(np.linalg.eigvals(Acl).real)))
            Bin = np.hstack([B, L, E_u])
            Phi, Ga, Gb = foh_discretize(Acl, Bin, dt)
            self._Phi.append(Phi)
            self._Ga.append(Ga)
            self._Gb.append(Gb)
        self._Phi = np.array(self._Phi)
        self._Ga = np.array(self._Ga)
        self._Gb = np.array(self._Gb)
        self._grid = grid
        self._C = C
        self._Cpinv = np.linalg.pinv(C)
        self._n_u = B.shape[1]
        self._n = n
        self._A0, self._Ag = nom.A0.copy(), nom.Ag.copy()
        return {
            "model": "physical, speed scheduled",
            "identification_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "max_pole_real": worst,
        }

    def _generator_reset(self) -> None:
        self._x = None
        self._v_prev = None
        self._i_prev = None

    def _generator_process(self, frame) -> np.ndarray:
        y = np.asarray(frame.y, dtype=float)
        k = y.shape[0]
        if k == 0:
            return np.empty((0, y.shape[1]))
        om = np.asarray(frame.speed_rad_s, dtype=float)
        phi = np.asarray(frame.angle_rad, dtype=float)
        u = np.asarray(frame.u, dtype=float).reshape(k, -1)
        if u.shape[1] != self._n_u:
            u = np.zeros((k, self._n_u))
        w = (om**2)[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
        v = np.hstack([u, y, w])
        idx = np.clip(np.rint(om / self.speed_step_rad_s).astype(int), 0, len(self._grid) - 1)
        start = 0
        if self._x is None:
            # periodic healthy steady state at the first speed and angle (model based)
            X = (
                np.linalg.solve(
                    1j * om[0] * np.eye(self._n) - (self._A0 + om[0] * self._Ag),
                    self.E_u_ @ np.array([1.0, -1.0j]),
                )
                * om[0] ** 2
            )
            x = (X * np.exp(1j * phi[0])).real
            start = 1
            vp, ip = v[0], idx[0]
        else:
            x, vp, ip = self._x, self._v_prev, self._i_prev
        Phi, Ga, Gb = self._Phi, self._Ga, self._Gb
        C = self._C
        out = np.empty_like(y)
        if start:
            out[0] = y[0] - C @ x
        for j in range(start, k):
            # the matrices of the interval [t_{j-1}, t_j] are those of its starting speed;
            # per-sample products only, so block-wise processing is bit-identical
            x = Phi[ip] @ x + Ga[ip] @ vp + Gb[ip] @ v[j]
            out[j] = y[j] - C @ x
            vp, ip = v[j], idx[j]
        self._x, self._v_prev, self._i_prev = x, vp, ip
        return out
