"""Observer baseline (``observer``): Kalman residual on the zero-speed model, no decoupling.

:class:`ObserverDetector` runs a steady-state Kalman filter on the zero-speed nominal
model A_G(0); the residual is r = y - C x_hat, with no decoupling of unbalances or
gyroscopic effect. Process noise on the modal forces with intensity ``force_noise``
(N^2 s per modal force, i.e. W = force_noise^2 S_f S_f^T), measurement noise the kit's
sigma_n^2 (:func:`kalman_gain`, also used by the oracle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from .base import BaseDetector
from .estimation import input_basis
from .lti import LinearInitialState, LinearResidualGenerator, modal_scaling

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame
    from .kit import DesignKit

__all__ = ["ObserverDetector", "kalman_gain"]


def kalman_gain(
    A: ArrayLike,
    C: ArrayLike,
    force_noise: float,
    noise_std_m: float,
    n_modes: int | None = None,
) -> np.ndarray:
    """Continuous steady-state Kalman gain with process noise on the modal force rows."""
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    n = A.shape[0]
    sc = modal_scaling(A)
    As = sc[:, None] * A / sc[None, :]
    Cs = C / sc[None, :] / noise_std_m
    S = input_basis(n, "force", n_modes)
    W = (force_noise**2) * (sc[:, None] * S) @ (sc[:, None] * S).T
    Y = sla.solve_continuous_are(
        As.T, Cs.T, W + 1e-12 * np.trace(W) / n * np.eye(n), np.eye(C.shape[0])
    )
    Ls = Y @ Cs.T
    return (Ls / sc[:, None]) / noise_std_m


@dataclass(eq=False, repr=False)
class ObserverDetector(BaseDetector):
    """Kalman-filter residual on the non-rotating model, no decoupling.

    Limitation: the healthy residual is the unmodelled unbalance response and
    gyroscopic effect, so its level depends strongly on the speed and is largest in the
    narrow bands around the critical speeds. With one global scale per channel a
    threshold calibrated on a small set of fault-free episodes that happens to miss
    those bands extrapolates the bulk and false-alarms at the critical speeds; the
    speed-scheduled normalisation of the shared evaluation
    (``evaluator__normalisation="speed"``, the default where the speed varies) divides
    by the healthy level at the measured speed instead. The current figures are in the
    published leaderboards (``benchmarks/leaderboard``), not here.

    Parameters
    ----------
    force_noise : float
        Modal force process-noise intensity (N s^0.5 per sqrt(kg)); larger = faster filter.
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "observer"

    force_noise: float = 1.0

    def _design(self, kit: DesignKit) -> dict:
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

    def _generator_process(self, frame: Frame) -> np.ndarray:
        return self.generator_.process(frame)
