"""``oracle-iso``: speed-scheduled model with the known gyroscopic matrix, as isolator.

Detection is that of :class:`~rotorfdi_bench.detectors.oracle.OracleDetector` (``oracle``):
the residual ``r = (y - C x_hat) / sigma(Omega)`` of a speed-scheduled observer on
``A_G(Omega) = A + Omega A_g`` with the modelled healthy unbalance forcing. Isolation fits
the residual vector itself, sample by sample, to the exact model signature of each
hypothesis (:mod:`.subspace`, ``z = r``), with the observer error dynamics
``G(s) = C (s I - A_G(Omega) + L(Omega) C)^-1``:

* process fault at plane h: in steady state ``r(t) = Re(g_h c e^{i phi(t)})`` with
  ``g_h = G(i Omega) F_h [1, -i]^T Omega^2 / sigma``, so ``r(t)`` lies in the plane
  ``span{Re g_h, Im g_h}`` at every sample;
* sensor fault on sensor i: ``r`` lies in ``span{Re g_i, Im g_i, g_i^0}`` with
  ``g_i = (e_i - G(i Omega) L e_i) / sigma`` (a gain change or frozen value, at 1x) and
  ``g_i^0 = (e_i - G(0) L e_i) / sigma`` (a bias or drift, slow);
* physics fault (crack, misalignment, rub; only when the kit's scenario can draw it):
  ``r`` lies in the span of the station's responses at the fault's harmonics
  (:mod:`.physics_signatures`).

The per-sample mismatches are smoothed by a first-order low-pass of time constant
``window_s`` (no demodulation lag: the fit is in the time domain, so the class is
meaningful from the first samples after the onset).

An upper reference: it knows the gyroscopic matrix, measures the speed, and computes
every signature from the model (Gertler 1998, ch. 7, directional residuals).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...sim.faults import ISOLATION_CLASSES
from ..observer import kalman_gain
from ..oracle import OracleDetector
from .base import IsolatingDetector
from .physics_signatures import PHYSICS_HARMONICS, physics_hypotheses, physics_signature
from .signal_iso import nearest_index
from .subspace import (
    ExponentialSmoother,
    kit_hypotheses,
    orthonormal,
    subspace_mismatch,
)

__all__ = ["OracleIsolator"]


@dataclass(eq=False, repr=False)
class OracleIsolator(IsolatingDetector, OracleDetector):
    """Model-signature isolation on top of the ``oracle`` detector.

    Parameters
    ----------
    force_noise, identification_speeds_hz, speed_step_rad_s : see OracleDetector
    gain_grid_points, n_scale_speeds, scale_settle_s, evaluator : see OracleDetector
        As :class:`~rotorfdi_bench.detectors.oracle.OracleDetector`.
    hypotheses : sequence of str or None
        Classes to consider (None: the five process planes, every sensor and the physics
        faults the kit's scenario can draw).
    window_s : float
        Time constant (s) of the first-order smoothing of the per-sample mismatches (> 0).
    """

    name = "oracle-iso"

    hypotheses: Sequence[str] | None = None
    window_s: float = 0.005

    def _design_isolation(self, kit) -> dict:
        physics = physics_hypotheses(kit, self.hypotheses)
        requested = (None if self.hypotheses is None
                     else [c for c in self.hypotheses if c not in PHYSICS_HARMONICS])
        p, classes, nom, planes = kit_hypotheses(kit, requested or None)
        if requested == []:  # only physics classes were asked for
            classes = ()
        classes = tuple(c for c in ISOLATION_CLASSES if c in set(classes) | set(physics))
        fs = float(kit.sample_rate_hz)
        if not float(self.window_s) > 0:
            raise ValueError(f"window_s must be > 0 s, got {self.window_s!r}")
        self.smoothing_ = ExponentialSmoother(float(self.window_s), fs)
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
                    B = np.column_stack([g1.real, g1.imag, g0])
                elif cls in physics:
                    B = physics_signature(Acl, C, nom.point_force_input(physics[cls]), float(om),
                                          PHYSICS_HARMONICS[cls], sigma)
                else:
                    force = nom.point_force_input(planes[cls]) @ np.array([1.0, -1.0j])
                    g = G1 @ force * float(om) ** 2 / sigma
                    B = np.column_stack([g.real, g.imag])
                row.append(orthonormal(B))
            bases.append(row)
        self.isolation_classes_ = classes
        self.signature_bases_ = bases
        return {"isolation_method": "time-domain model signatures of the speed-scheduled "
                                    "observer residual",
                "force_planes_m": {c: planes[c] for c in classes if c in planes},
                "physics_stations_m": physics}

    def _isolation_reset(self) -> None:
        self.smoothing_.reset()

    def _isolation_process(self, frame, residuals: np.ndarray) -> np.ndarray:
        if residuals.shape[0] == 0:
            return np.empty((0, len(self.isolation_classes_)))
        idx = nearest_index(self.scale_speeds_rad_s_, np.asarray(frame.speed_rad_s))
        return self.smoothing_(subspace_mismatch(residuals, idx, self.signature_bases_))
