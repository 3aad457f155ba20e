"""``signal-iso``: 1x phasor change matched to influence coefficients, plus sensor checks.

Detection is that of :class:`~rotorfdi_bench.detectors.signal.SignalDetector` (``signal``):
the synchronous phasor of every sensor against a healthy reference, normalised by its
healthy spread. Isolation, per sample, fits the observed change to each hypothesis
(:mod:`.subspace`):

* process fault at plane h (a disc, mid-shaft, a bearing): ``Delta P(Omega) ~ a_h(Omega) c``
  with one complex c (size and angle of the added unbalance, unknown), where
  ``a_h(Omega) = C (i Omega I - A(Omega))^-1 F_h [1, -i]^T Omega^2`` is the plane's
  *influence-coefficient vector* (sensor phasor per unit unbalance, kg m), taken from the
  design kit's identified model at each reference speed (``kit.identified_model``): the
  influence-coefficient method of field balancing (Thearle, "Dynamic balancing of
  rotating machinery in the field", Trans. ASME 56, 1934; Goodman, "A least-squares
  method for computing balance corrections", J. Eng. Ind. 86, 1964), with model-computed
  instead of trial-weight coefficients;
* sensor fault on sensor i: the change is confined to sensor i - its phasor (gain,
  frozen value) and its slow part ``D_i = LPF{y_i}`` (bias, drift), each normalised by
  its healthy spread (fault-free kit recordings): per-sensor consistency.

The class reported with an alarm is the hypothesis of least mismatch. Limitations: a
fault the 1x phasor does not see (a small bias, extra noise) is neither detected nor
isolated; the left disc sits 66 mm from the active bearing, whose force plane then has
a similar influence vector at low speed (choose ``hypotheses`` to leave it out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..signal import SignalDetector
from .base import IsolatingDetector
from .subspace import (
    LowPass,
    complex_columns,
    kit_hypotheses,
    orthonormal,
    subspace_mismatch,
)

__all__ = ["SignalIsolator", "influence_vector", "nearest_index"]


def influence_vector(A: np.ndarray, C: np.ndarray, F: np.ndarray, omega: float) -> np.ndarray:
    """Complex sensor phasor per unit unbalance (kg m, angle 0) at plane input F, speed omega."""
    n = A.shape[0]
    force = F @ np.array([1.0, -1.0j]) * omega**2
    return C @ np.linalg.solve(1j * omega * np.eye(n) - A, force)


def nearest_index(grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Index of the nearest point of the sorted ``grid`` for each of ``values``."""
    grid = np.asarray(grid, dtype=float)
    if grid.size == 1:
        return np.zeros(np.shape(values), dtype=int)
    i = np.clip(np.searchsorted(grid, values), 1, grid.size - 1)
    return np.where(np.abs(values - grid[i - 1]) <= np.abs(values - grid[i]), i - 1, i)


@dataclass(eq=False, repr=False)
class SignalIsolator(IsolatingDetector, SignalDetector):
    """1x influence-coefficient isolation on top of the ``signal`` detector.

    Parameters
    ----------
    demod_cutoff_hz, n_reference_speeds, n_reference_draws : see SignalDetector
    reference_duration_s, evaluator : see SignalDetector
        As :class:`~rotorfdi_bench.detectors.signal.SignalDetector`.
    hypotheses : sequence of str or None
        Classes to consider (None: the five process planes and every sensor).
    slow_cutoff_hz : float
        Cut-off (Hz) of the low-pass giving each sensor's slow part ``D_i``.
    """

    name = "signal-iso"

    hypotheses: Sequence[str] | None = None
    slow_cutoff_hz: float = 5.0

    def _design_isolation(self, kit) -> dict:
        p, classes, model, planes = kit_hypotheses(kit, self.hypotheses)
        self.slow_filter_ = LowPass(self.slow_cutoff_hz, kit.sample_rate_hz)
        self.slow_scale_ = self._slow_scale(kit)
        bases = []
        for j, om in enumerate(self.reference_speeds_rad_s_):
            A, _, C = kit.identified_model(float(om))
            sigma = self.reference_spread_[j]
            row = []
            for cls in classes:
                if cls.startswith("sensor_"):
                    i = int(cls.split("_")[1]) - 1
                    B = np.zeros((3 * p, 3))
                    B[i, 0] = B[p + i, 1] = B[2 * p + i, 2] = 1.0
                else:
                    g = influence_vector(A, C, model.point_force_input(planes[cls]), float(om))
                    B = np.vstack([complex_columns(g / sigma), np.zeros((p, 2))])
                row.append(orthonormal(B))
            bases.append(row)
        self.isolation_classes_ = classes
        self.signature_bases_ = bases
        return {"isolation_method": "1x influence coefficients + per-sensor consistency",
                "force_planes_m": {c: planes[c] for c in classes if c in planes},
                "slow_scale_m": [float(v) for v in self.slow_scale_]}

    def _slow_scale(self, kit) -> np.ndarray:
        """Healthy RMS of each sensor's slow part over fault-free kit recordings (m)."""
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        vals = []
        for i, om in enumerate(np.unique(np.linspace(max(lo, 1.0), hi, 4))):
            rec = kit.fault_free_recording(float(om), duration_s=0.4, seed=7000 + i)
            self.slow_filter_.reset()
            d = self.slow_filter_(rec.y)[rec.n_samples // 2:]
            vals.append(np.mean(d**2, axis=0))
        self.slow_filter_.reset()
        return np.maximum(np.sqrt(np.mean(vals, axis=0)), max(float(kit.noise_std_m), 1e-12))

    def _isolation_reset(self) -> None:
        self.slow_filter_.reset()

    def _isolation_process(self, frame, residuals: np.ndarray) -> np.ndarray:
        y = np.asarray(frame.y, dtype=float)
        if y.shape[0] == 0:
            return np.empty((0, len(self.isolation_classes_)))
        z = np.hstack([residuals, self.slow_filter_(y) / self.slow_scale_])
        idx = nearest_index(self.reference_speeds_rad_s_, np.asarray(frame.speed_rad_s))
        return subspace_mismatch(z, idx, self.signature_bases_)
