"""``oracle-iso``: speed-scheduled model with the known gyroscopic matrix, as isolator.

Detection is that of :class:`~rotorfdi_bench.detectors.oracle.OracleDetector` (``oracle``):
the residual ``r = (y - C x_hat) / sigma(Omega)`` of a speed-scheduled observer on
``A_G(Omega) = A + Omega A_g`` with the modelled healthy unbalance forcing. Isolation fits
the residual's 1x phasor ``R = LPF{2 r e^{-i phi}}`` and slow part ``D = LPF{r}`` (each
whitened by its healthy RMS on fault-free kit recordings) to the exact model signature of
each hypothesis (:mod:`.subspace`), with the observer error dynamics
``G(s) = C (s I - A_G(Omega) + L(Omega) C)^-1``:

* process fault at plane h: ``R ~ G(i Omega) F_h [1, -i]^T Omega^2 c / sigma``, ``D ~ 0``;
* sensor fault on sensor i: ``R ~ (e_i - G(i Omega) L e_i) c_1 / sigma`` and
  ``D ~ (e_i - G(0) L e_i) c_2 / sigma`` (a gain change or frozen value moves the 1x
  part, a bias or drift the slow part).

An upper reference: it knows the gyroscopic matrix, measures the speed, and computes
every signature from the model (Gertler 1998, ch. 7, directional residuals).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..observer import kalman_gain
from ..oracle import OracleDetector
from .base import IsolatingDetector
from .signal_iso import nearest_index
from .subspace import (
    LowPass,
    complex_columns,
    force_planes,
    hypothesis_classes,
    orthonormal,
    subspace_mismatch,
)

__all__ = ["OracleIsolator"]


class OracleIsolator(IsolatingDetector, OracleDetector):
    """Model-signature isolation on top of the ``oracle`` detector.

    Parameters
    ----------
    force_noise, identification_speeds_hz, speed_step_rad_s : see OracleDetector
    gain_grid_points, n_scale_speeds, scale_settle_s, evaluator : see OracleDetector
        As :class:`~rotorfdi_bench.detectors.oracle.OracleDetector`.
    hypotheses : sequence of str or None
        Classes to consider (None: the five process planes and every sensor).
    feature_cutoff_hz : float
        Cut-off (Hz) of the low-pass of the 1x demodulation and of the slow part.
    """

    name = "oracle-iso"

    def __init__(
        self,
        force_noise: float = 0.01,
        identification_speeds_hz: Sequence[float] | None = None,
        speed_step_rad_s: float = 1.0,
        gain_grid_points: int = 12,
        n_scale_speeds: int = 24,
        scale_settle_s: float = 0.3,
        hypotheses: Sequence[str] | None = None,
        feature_cutoff_hz: float = 5.0,
        evaluator=None,
    ):
        super().__init__(force_noise, identification_speeds_hz, speed_step_rad_s,
                         gain_grid_points, n_scale_speeds, scale_settle_s, evaluator)
        self.hypotheses = hypotheses
        self.feature_cutoff_hz = feature_cutoff_hz

    def _features(self, frame, r: np.ndarray) -> np.ndarray:
        """Unwhitened ``[Re R, Im R, D]`` (k, 3 p) of the residual block ``r``."""
        phi = np.asarray(frame.angle_rad, dtype=float)
        prod = 2.0 * r * np.exp(-1j * phi)[:, None]
        R = self.demod_filter_(np.hstack([prod.real, prod.imag]))
        return np.hstack([R, self.slow_filter_(r)])

    def _design_isolation(self, kit) -> dict:
        p = int(kit.n_sensors)
        classes = hypothesis_classes(self.hypotheses, p)
        nom = kit.nominal_model()
        planes = force_planes(nom)
        fs = float(kit.sample_rate_hz)
        self.demod_filter_ = LowPass(self.feature_cutoff_hz, fs)
        self.slow_filter_ = LowPass(self.feature_cutoff_hz, fs)
        self.feature_scale_ = self._feature_scale(kit)
        n, C = nom.A0.shape[0], nom.C
        bases = []
        for j, om in enumerate(self.scale_speeds_rad_s_):
            A = nom.A(float(om))
            L = kalman_gain(A, C, float(self.force_noise), max(float(kit.noise_std_m), 1e-12))
            Acl = A - L @ C
            sigma = self.residual_scale_[min(j, self.residual_scale_.shape[0] - 1)]
            G1 = C @ np.linalg.inv(1j * float(om) * np.eye(n) - Acl)
            G0 = C @ np.linalg.inv(-Acl)
            row = []
            for cls in classes:
                if cls.startswith("sensor_"):
                    e = np.zeros(p)
                    e[int(cls.split("_")[1]) - 1] = 1.0
                    g1 = (e - G1 @ L @ e) / sigma
                    g0 = (e - G0 @ L @ e).real / sigma
                    B = np.zeros((3 * p, 3))
                    B[: 2 * p, :2] = complex_columns(g1)
                    B[2 * p:, 2] = g0
                else:
                    force = nom.point_force_input(planes[cls]) @ np.array([1.0, -1.0j])
                    g = G1 @ force * float(om) ** 2 / sigma
                    B = np.vstack([complex_columns(g), np.zeros((p, 2))])
                row.append(orthonormal(B / self.feature_scale_[:, None]))
            bases.append(row)
        self.isolation_classes_ = classes
        self.signature_bases_ = bases
        return {"isolation_method": "model signatures of the speed-scheduled observer",
                "force_planes_m": {c: planes[c] for c in classes if c in planes}}

    def _feature_scale(self, kit) -> np.ndarray:
        """Healthy RMS of each feature over fault-free kit recordings (residual units)."""
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        vals = []
        for i, om in enumerate(np.unique(np.linspace(lo, hi, 4))):
            rec = kit.fault_free_recording(float(om), duration_s=0.6, seed=7100 + i)
            self._generator_reset()
            self.demod_filter_.reset()
            self.slow_filter_.reset()
            fr = rec.frame(0, rec.n_samples)
            f = self._features(fr, self._generator_process(fr))[rec.n_samples // 2:]
            vals.append(np.mean(f**2, axis=0))
        self._generator_reset()
        self._isolation_reset()
        return np.maximum(np.sqrt(np.mean(vals, axis=0)), 1e-9)

    def _isolation_reset(self) -> None:
        self.demod_filter_.reset()
        self.slow_filter_.reset()

    def _isolation_process(self, frame, residuals: np.ndarray) -> np.ndarray:
        if residuals.shape[0] == 0:
            return np.empty((0, len(self.isolation_classes_)))
        z = self._features(frame, residuals) / self.feature_scale_
        idx = nearest_index(self.scale_speeds_rad_s_, np.asarray(frame.speed_rad_s))
        return subspace_mismatch(z, idx, self.signature_bases_)
