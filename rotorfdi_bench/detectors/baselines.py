"""Baseline detectors: plain observer, synchronous (1x) signal analysis, speed-scheduled oracle.

* :class:`ObserverDetector` (``observer``) - steady-state Kalman filter on the
  zero-speed nominal model A_G(0), residual r = y - C x_hat, no decoupling of
  unbalances or gyroscopic effect. Process noise on the modal forces with intensity
  ``force_noise`` (N^2 s per modal force, i.e. W = force_noise^2 S_f S_f^T), measurement
  noise the kit's sigma_n^2.
* :class:`SignalDetector` (``signal``) - model free: the synchronous phasor of every
  sensor, P(t) = 2 LPF{y(t) e^{-i phi(t)}} with phi the tachometer angle and a
  2nd-order Butterworth low-pass (``demod_cutoff_hz``), compared with a healthy
  reference P_ref(Omega) = mean healthy phasor over ``n_reference_draws`` fault-free
  kit recordings (independent rig-variation draws) at each of ``n_reference_speeds``
  speeds (one speed for a constant-speed scenario, where all recordings are pooled),
  linear interpolation in speed. Residual channels: Re and Im of
  (P - LPF{P_ref(Omega)}) / sigma_P(Omega) per sensor (2 p channels; the reference
  passes the same low-pass, so both lag alike at variable speed), sigma_P the healthy
  RMS deviation of the demodulated phasor from P_ref at that speed (rig variation,
  2x ripple and noise; the largest over the speed and its two grid neighbours), so
  that the score means the same at every speed.
* :class:`OracleDetector` (``oracle``) - speed-scheduled observer on the physical model
  A_G(Omega(t)) = A + Omega A_g with the measured speed, plus the healthy unbalance
  forcing modelled with the tachometer angle: x_hat' = A_G(Omega) x_hat + B u
  + E_u w(phi, Omega) + L(Omega) (y - C x_hat), w = Omega^2 [cos phi, sin phi]
  (the phi'' terms are neglected: measured below). E_u = S_f [Re theta, -Im theta] is
  identified by least squares from fault-free phasors at several speeds (the complex
  modal-force amplitude theta). L(Omega) is the Kalman gain of A_G(Omega) on a coarse
  speed grid (nearest point); the discrete matrices are tabulated on a fine speed grid
  (``speed_step_rad_s``). The residual of channel c is divided by its healthy RMS
  sigma_c(Omega) at the measured speed (fault-free kit recordings at
  ``n_scale_speeds`` speeds). An upper reference: it knows A_g and measures the speed.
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

    Limitation (honest, measured on ``paper-8sensor``): the healthy residual is the
    unmodelled unbalance response and gyroscopic effect, so its level depends strongly
    on the speed; the episode maxima of the score are a mixture, about 0.45 below
    40 Hz, 1-2 at 90-150 Hz and 2.5-8.5 in the narrow bands around the critical speeds
    (46-47 Hz and 104-116 Hz). 20 calibration episodes (the suite's) drawn from the
    same speed distribution usually miss those bands (in the suite's draw none lies in
    either), the moment-fitted Gumbel law then extrapolates the bulk (threshold 2.52,
    largest calibration maximum 1.99), and the test false-alarm rate is 9/138 = 6.5 % of
    the fault-free episodes instead of 1 %; every false-alarm episode is at a critical
    speed, where the score oscillates around the threshold with the 1x residual (hence
    the many events per hour). The calibration episodes do cover the test distribution
    (same speed profile and rig variation, disjoint seeds) and the shared threshold
    logic does what it documents; the mismatch is a property of this residual (a
    heavy speed-dependent tail) combined with a small calibration set, not a bug.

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

    Limitation (honest, measured): the reference is a *population* of rigs, not the
    episode's rig. Each episode has a few % bearing-stiffness/mass/damping variation;
    near a critical speed this moves the resonance by about its half-power bandwidth
    (1 % modal damping), so the healthy 1x phasor of one rig differs from the mean of
    the kit's rigs by as much as a fault does. On ``quick`` (47 Hz, the first critical
    speed) the healthy phasor phase spans about 100 degrees over rigs and the RMS
    rig-to-rig spread is 63 % of |P_ref|, while the paper's +41 % orthogonal fault
    changes P by 30-70 % of |P|: a table-based 1x detector cannot separate them there
    (AUC about 0.5 whatever the demodulation or normalisation). Away from the
    critical speeds the spread is small and the detector works. A 1x detector that
    takes its reference from the episode's own healthy start
    (``examples/custom_detector.py``) has no rig mismatch, but assumes a healthy start
    at constant speed. At the lowest speeds the 2x image at 2 f (f the running speed)
    is only weakly attenuated by the ``demod_cutoff_hz`` low-pass; sigma_P includes that
    ripple, so the score stays calibrated there but is less sensitive. At variable
    speed the reference is quasi-static: after a fast passage through a critical speed
    (``runup``: 800 rad/s^2) the rotor rings at its natural frequency, which the
    demodulated phasor shows as a beat that no constant-speed reference contains; on
    ``runup`` the healthy score reaches about 2 just above the first critical speed
    (320-440 rad/s), where sigma_P is small, and the threshold calibrated on the
    run-up calibration episodes includes it.

    Parameters
    ----------
    demod_cutoff_hz : float
        Cut-off of the demodulation low-pass (Hz, > 0).
    n_reference_speeds : int
        Speeds of the healthy reference table over the kit's range (>= 2); for a
        constant-speed scenario there is one reference speed and
        ``max(n_reference_draws, n_reference_speeds)`` recordings are pooled at it.
    n_reference_draws : int
        Fault-free recordings (independent rig-variation draws) per reference speed
        (>= 2): their mean is P_ref, their spread sigma_P.
    reference_duration_s : float
        Length of each reference recording (s).
    (remaining) : see :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "signal"

    def __init__(
        self,
        demod_cutoff_hz=5.0,
        n_reference_speeds=40,
        n_reference_draws=3,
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
        self.n_reference_draws = n_reference_draws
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
        if int(self.n_reference_draws) < 2:
            raise ValueError(
                f"n_reference_draws must be an integer >= 2, got {self.n_reference_draws!r}"
            )
        lo, hi = kit.speed_range_rad_s
        # a constant-speed scenario has a single reference speed: all its recordings are
        # pooled there (np.interp on repeated abscissae would silently keep one of them)
        speeds = np.unique(
            np.linspace(max(float(lo), 1.0), float(hi), int(self.n_reference_speeds))
        )
        n_draws = max(int(self.n_reference_draws), int(self.n_reference_speeds) // speeds.size)
        self.b_, self.a_ = butter(2, float(self.demod_cutoff_hz) / (0.5 * fs))
        self._zi0 = lfilter_zi(self.b_, self.a_)
        means, spreads = [], []
        for i, om in enumerate(speeds):
            draws, demod = [], []
            for d in range(n_draws):
                rec = kit.fault_free_recording(
                    float(om), duration_s=float(self.reference_duration_s), seed=i + 1000 * d
                )
                k0 = rec.n_samples // 3  # steady state from the start; skip a margin anyway
                P = synchronous_phasor(rec.y[k0:], rec.angle_rad[k0:])
                draws.append(P)
                # the online demodulator's output on this healthy recording (started at
                # its own steady state): what the residual sees, 2x ripple and noise included
                prod = 2.0 * rec.y * np.exp(-1j * rec.angle_rad)[:, None]
                ph, _ = lfilter(self.b_, self.a_, prod, axis=0, zi=self._zi0[:, None] * P)
                demod.append(ph[k0:])
            draws = np.array(draws)  # (n_draws, p): one rig variation draw each
            mean = draws.mean(axis=0)
            means.append(mean)
            # healthy residual RMS at this speed over rigs and time (ddof 1 for the mean)
            dev2 = np.mean([np.mean(np.abs(ph - mean) ** 2, axis=0) for ph in demod], axis=0)
            spreads.append(np.sqrt(dev2 * n_draws / (n_draws - 1)))
        self.reference_speeds_rad_s_ = speeds
        self.reference_phasors_ = np.array(means)  # (n_speeds, p)
        # rig-to-rig spread of the healthy phasor, floored at the measurement noise; the
        # largest of each speed and its grid neighbours, since a resonance peak between
        # two grid speeds (or a low estimate from few draws) must not shrink sigma_P
        spread = np.array(spreads)
        if spread.shape[0] > 2:
            padded = np.pad(spread, ((1, 1), (0, 0)), mode="edge")
            spread = np.maximum(np.maximum(padded[:-2], padded[1:-1]), padded[2:])
        self.reference_spread_ = np.maximum(spread, max(float(kit.noise_std_m), 1e-12))
        return {
            "reference_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "demod_cutoff_hz": float(self.demod_cutoff_hz),
        }

    def _generator_reset(self) -> None:
        self._zi = None
        self._zi_ref = None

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
            self._zi_ref = self._zi.copy()
        ph, self._zi = lfilter(self.b_, self.a_, prod, axis=0, zi=self._zi)
        om = np.asarray(frame.speed_rad_s, dtype=float)
        # the reference goes through the same low-pass: at variable speed both sides
        # then lag alike (identical to P_ref(Omega) at constant speed)
        ref, self._zi_ref = lfilter(self.b_, self.a_, self._reference(om), axis=0, zi=self._zi_ref)
        res = (ph - ref) / self._spread(om)
        return np.hstack([res.real, res.imag])

    def _spread(self, omega: np.ndarray) -> np.ndarray:
        sp, tab = self.reference_speeds_rad_s_, self.reference_spread_
        if sp.size == 1:
            return np.broadcast_to(tab[0], (omega.size, tab.shape[1]))
        return np.column_stack([np.interp(omega, sp, tab[:, j]) for j in range(tab.shape[1])])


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
    n_scale_speeds : int
        Speeds (over the scenario's range) of the fault-free kit recordings giving the
        healthy residual RMS sigma_c(Omega) the residual is divided by (>= 1).
    scale_settle_s : float
        Start of each of those recordings skipped before the RMS (s); each lasts
        ``scale_settle_s + 0.2`` s.
    (remaining) : see :class:`~rotorfdi_bench.detectors.base.BaseDetector`.

    Notes
    -----
    Speed-dependent normalisation (fixes near-zero detection on ``runup`` and
    ``mixed``): the healthy residual is dominated by the nominal model's mismatch to
    the episode's varied rig, which scales with the unbalance response and is ~30 times
    larger at the second critical speed (~110 Hz) than at 50-90 Hz. With a single
    channel scale (shared evaluation) and the threshold set by the healthy maxima at
    the critical speed, a fault that raised the residual from 0.2 to 4-5 um at
    400-560 rad/s scored 3-4 against a threshold of 6.4 on ``runup``. Dividing by
    sigma_c(Omega) makes the healthy score about 1 at every speed (that fault then
    scores 11-14 against 4.6).

    The phi'' terms of the unbalance forcing are neglected: on ``runup``
    (phi'' = 800 rad/s^2) the healthy residual stays at the noise level (0.1-0.2 um)
    up to 400 rad/s, where phi''/phi'^2 < 3 %; the large healthy residuals come from
    the rig mismatch at the second critical speed, not from phi''. Scheduling uses
    the speed at the start of each sample interval (1 rad/s table step), which is
    exact to O(phi'' T) for the run-up rates of the suites.
    """

    name = "oracle"

    def __init__(
        self,
        force_noise=0.01,
        identification_speeds_hz=None,
        speed_step_rad_s=1.0,
        gain_grid_points=12,
        n_scale_speeds=24,
        scale_settle_s=0.3,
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
        self.n_scale_speeds = n_scale_speeds
        self.scale_settle_s = scale_settle_s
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
        self._set_residual_scale(kit)
        return {
            "model": "physical, speed scheduled",
            "identification_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "max_pole_real": worst,
            "scale_speeds_hz": [float(s / (2 * np.pi)) for s in self.scale_speeds_rad_s_],
        }

    def _set_residual_scale(self, kit) -> None:
        """Healthy residual RMS per channel as a function of speed, sigma_c(Omega).

        The healthy residual is not white noise: the nominal model misses the episode's
        rig variation (a few % stiffness/mass/damping), whose effect on the modelled
        unbalance response grows like the response itself near a critical speed. One
        global scale per channel (the shared evaluation) is then set by the worst speed
        and hides a fault anywhere else. sigma_c is measured on fault-free design-kit
        recordings at ``n_scale_speeds`` constant speeds over the scenario's range
        (rig variation drawn like any episode's; not the calibration episodes, which stay
        reserved for the threshold), floored at the measurement noise, and the residual
        is r_c(t) / sigma_c(Omega(t)) (linear interpolation in the measured speed).
        """
        n_sp = int(self.n_scale_speeds)
        if n_sp < 1:
            raise ValueError(f"n_scale_speeds must be an integer >= 1, got {self.n_scale_speeds!r}")
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        grid = np.unique(np.linspace(lo, hi, n_sp)) if n_sp > 1 else np.array([0.5 * (lo + hi)])
        noise = max(float(kit.noise_std_m), 1e-12)
        self.scale_speeds_rad_s_ = np.ones(1)
        self.residual_scale_ = np.ones((1, self._C.shape[0]))
        fs = float(kit.sample_rate_hz)
        skip = int(round(float(self.scale_settle_s) * fs))
        table = []
        for i, om in enumerate(grid):
            rec = kit.fault_free_recording(
                float(om), duration_s=float(self.scale_settle_s) + 0.2, seed=300 + i
            )
            self._generator_reset()
            r = self._raw_residual(rec.frame(0, rec.n_samples))[skip:]
            table.append(np.sqrt(np.mean(r**2, axis=0)))
        self.scale_speeds_rad_s_ = grid
        self.residual_scale_ = np.maximum(np.array(table), noise)
        self._generator_reset()

    def _scale_at(self, om: np.ndarray) -> np.ndarray:
        sp, tab = self.scale_speeds_rad_s_, self.residual_scale_
        if sp.size == 1:
            return np.broadcast_to(tab[0], (om.size, tab.shape[1]))
        return np.column_stack([np.interp(om, sp, tab[:, j]) for j in range(tab.shape[1])])

    def _generator_reset(self) -> None:
        self._x = None
        self._v_prev = None
        self._i_prev = None

    def _generator_process(self, frame) -> np.ndarray:
        r = self._raw_residual(frame)
        if r.shape[0] == 0:
            return r
        return r / self._scale_at(np.asarray(frame.speed_rad_s, dtype=float))

    def _raw_residual(self, frame) -> np.ndarray:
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
