"""Speed-scheduled oracle (``oracle``): observer with the modelled gyroscopic matrix.

:class:`OracleDetector` is a speed-scheduled observer on the physical model
A_G(Omega(t)) = A + Omega A_g with the measured speed, plus the healthy unbalance
forcing modelled with the tachometer angle: x_hat' = A_G(Omega) x_hat + B u
+ E_u w(phi, Omega) + L(Omega) (y - C x_hat), w = Omega^2 [cos phi, sin phi]
(the phi'' terms are neglected: see the class notes). E_u = S_f [Re theta, -Im theta]
is identified by least squares from fault-free phasors at several speeds (the complex
modal-force amplitude theta). L(Omega) is the Kalman gain of A_G(Omega) on a coarse
speed grid (nearest point); the discrete matrices are tabulated on a fine speed grid
(``speed_step_rad_s``). The residual of channel c is divided by its healthy RMS
sigma_c(Omega) at the measured speed (fault-free kit recordings at ``n_scale_speeds``
speeds). An upper reference: it knows A_g and measures the speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..utils.interp import interp_columns, interp_row_cached, is_constant
from ..utils.scratch import copy_rows, divide_by_row, kept, scratch_of
from ..utils.trig import cos_sin
from .base import BaseDetector
from .estimation import input_basis
from .lti import foh_discretize
from .observer import kalman_gain
from .scheduled import ScheduledDiscreteFilter
from .signal import synchronous_phasor

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame
    from .kit import DesignKit

__all__ = ["OracleDetector"]


@dataclass(eq=False, repr=False)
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
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.

    Notes
    -----
    Speed-dependent normalisation: the healthy residual is dominated by the nominal
    model's mismatch to the episode's varied rig, which scales with the unbalance
    response and is an order of magnitude larger at the second critical speed than
    between the critical speeds. With a single channel scale and the threshold set by
    the healthy maxima at the critical speed, a fault between them would stay below the
    threshold; dividing by sigma_c(Omega) makes the healthy score about 1 at every speed.
    (The shared evaluation's ``"speed"`` normalisation does the same for every detector;
    here it sees an already normalised residual.)

    The phi'' terms of the unbalance forcing are neglected: on ``runup``
    (phi'' = 800 rad/s^2) phi''/phi'^2 stays below a few % above the first critical
    speed, and the large healthy residuals come from the rig mismatch at the second
    critical speed, not from phi''. Scheduling uses
    the speed at the start of each sample interval (1 rad/s table step), which is
    exact to O(phi'' T) for the run-up rates of the suites.
    """

    name = "oracle"

    force_noise: float = 0.01
    identification_speeds_hz: Sequence[float] | None = None
    speed_step_rad_s: float = 1.0
    gain_grid_points: int = 12
    n_scale_speeds: int = 24
    scale_settle_s: float = 0.3

    def _design(self, kit: DesignKit) -> dict:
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
        grid = np.arange(0.0, 1.1 * float(kit.speed_max_rad_s) + step, step)
        ggrid = np.linspace(0.0, 1.1 * float(kit.speed_max_rad_s), int(self.gain_grid_points))
        gains = [
            kalman_gain(nom.A(om), C, float(self.force_noise), max(float(kit.noise_std_m), 1e-12))
            for om in ggrid
        ]
        dt = 1.0 / float(kit.sample_rate_hz)
        Bin = None
        self.Phi_, self.Ga_, self.Gb_ = [], [], []
        worst = -np.inf
        for om in grid:
            L = gains[int(np.argmin(np.abs(ggrid - om)))]
            Acl = nom.A(om) - L @ C
            worst = max(worst, float(np.max(np.linalg.eigvals(Acl).real)))
            Bin = np.hstack([B, L, E_u])
            Phi, Ga, Gb = foh_discretize(Acl, Bin, dt)
            self.Phi_.append(Phi)
            self.Ga_.append(Ga)
            self.Gb_.append(Gb)
        self.Phi_ = np.array(self.Phi_)
        self.Ga_ = np.array(self.Ga_)
        self.Gb_ = np.array(self.Gb_)
        self.speed_grid_rad_s_ = grid
        self.C_ = C
        self.n_inputs_ = B.shape[1]
        self.n_states_ = n
        self.A0_, self.Ag_ = nom.A0.copy(), nom.Ag.copy()
        # r = y - C x as C_r x + D_r v with v = [u, y, w]
        p = C.shape[0]
        D_r = np.hstack([np.zeros((p, self.n_inputs_)), np.eye(p), np.zeros((p, E_u.shape[1]))])
        self.filter_ = ScheduledDiscreteFilter(self.Phi_, self.Ga_, self.Gb_, -C, D_r)
        self._set_residual_scale(kit)
        return {
            "model": "physical, speed scheduled",
            "identification_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "max_pole_real": worst,
            "scale_speeds_hz": [float(s / (2 * np.pi)) for s in self.scale_speeds_rad_s_],
        }

    def _set_residual_scale(self, kit: DesignKit) -> None:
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
        self.residual_scale_ = np.ones((1, self.C_.shape[0]))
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

    def _scale_at(self, om: np.ndarray, constant: bool) -> np.ndarray:
        """The residual scales at speeds ``om``; ``constant``: ``om`` is one speed (found
        once per block by the caller)."""
        sp, tab = self.scale_speeds_rad_s_, self.residual_scale_
        if sp.size == 1:
            return np.broadcast_to(tab[0], (om.size, tab.shape[1]))
        if constant:  # every row the same interpolation, kept for the next block
            row = interp_row_cached(self, "_constant_scale", om[0], sp, tab)
            return np.broadcast_to(row, (om.size, tab.shape[1]))
        return interp_columns(om, sp, tab)

    def _generator_reset(self) -> None:
        self._started = False
        scratch_of(self)  # the work memory of the inputs v (kept from episode to episode)
        # the start state's amplitude at the last first speed (kept from episode to episode):
        # created here, so that reset() makes every streaming attribute (the detector
        # contract, tests/test_detector_contract.py), and kept where it exists
        self.__dict__.setdefault("_periodic_amplitude", None)
        self.__dict__.setdefault("_constant_scale", None)  # the same for the scale row
        if hasattr(self, "filter_"):
            self.filter_.reset()

    def _generator_process(self, frame: Frame) -> np.ndarray:
        om = np.asarray(frame.speed_rad_s, dtype=float)
        constant = om.size > 1 and is_constant(om)  # once for the block
        r = self._raw_residual(frame, constant)
        if r.shape[0] == 0:
            return r
        # r is the filter's own new array: divided in place
        scale = self._scale_at(om, constant)
        if scale.strides[0] == 0:  # one row (constant speed): numpy's loop over long rows
            return divide_by_row(r, scale[0])
        return np.divide(r, scale, out=r)

    def _periodic_state(self, om: float, phi: float) -> np.ndarray:
        """The modelled healthy periodic steady state at speed ``om`` (rad/s) and angle
        ``phi`` (rad): Re(X e^{i phi}), X = om^2 (i om I - A_G(om))^-1 E_u [1, -i]^T.
        X is kept for the last speed (episodes of a constant-speed suite share it)."""
        X = kept(self, "_periodic_amplitude", (float(om), self.E_u_), lambda: np.linalg.solve(
            1j * om * np.eye(self.n_states_) - (self.A0_ + om * self.Ag_),
            self.E_u_ @ np.array([1.0, -1.0j])) * om**2)
        return (X * np.exp(1j * phi)).real

    def _raw_residual(self, frame: Frame, constant: bool | None = None) -> np.ndarray:
        """Residuals before the scaling; ``constant``: whether the block's speed is
        constant, when known (None: found here)."""
        y = np.asarray(frame.y, dtype=float)
        k = y.shape[0]
        if k == 0:
            return np.empty((0, y.shape[1]))
        om = np.asarray(frame.speed_rad_s, dtype=float)
        phi = np.asarray(frame.angle_rad, dtype=float)
        u = np.asarray(frame.u, dtype=float).reshape(k, -1)
        # v = [u, y, w] (a zero or absent u left out: first_input), written in place
        first = 0 if u.shape[1] == self.n_inputs_ and np.any(u) else self.n_inputs_
        p = y.shape[1]
        # reused work memory (not returned: the filter copies what it keeps)
        cols = self.n_inputs_ - first + p + 2
        v = scratch_of(self).get(k * cols).reshape(k, cols)
        if first == 0:
            v[:, : self.n_inputs_] = u
        copy_rows(v[:, -p - 2 : -2], y)  # rows as single items: half numpy's time
        if constant is None:
            constant = k > 1 and is_constant(om)
        # w = Omega^2 [cos phi, sin phi] (at constant speed Omega^2 once: the same values)
        om2 = om[0] ** 2 if constant else om**2
        cos_phi, sin_phi = cos_sin(phi)  # numpy's cos and sin to a few 1e-16, faster
        # products on the contiguous arrays, then copied into the strided columns (a
        # product into a strided column costs twice the product and the copy)
        v[:, -2] = np.multiply(om2, cos_phi, out=cos_phi)
        v[:, -1] = np.multiply(om2, sin_phi, out=sin_phi)
        # the nearest table speed
        n_table = len(self.speed_grid_rad_s_)
        if constant:  # one index for the block (the filter's single-run path)
            idx = int(np.clip(np.rint(om[0] / self.speed_step_rad_s), 0, n_table - 1))
        else:
            idx = np.divide(om, self.speed_step_rad_s)  # in place
            np.rint(idx, out=idx)
            idx = idx.astype(np.int64)
            np.clip(idx, 0, n_table - 1, out=idx)
        x0 = None
        if not self._started:
            x0 = self._periodic_state(float(om[0]), float(phi[0]))
            self._started = True
        # the matrices of the interval [t_{j-1}, t_j] are those of its starting speed
        # (block-lifted per run of equal speed index: equal to the sample recursion and
        # streaming equal to whole-episode processing to rounding, not bit for bit)
        return self.filter_.process(v, idx, x0, first_input=first)
