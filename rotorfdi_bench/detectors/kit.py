"""What a detector may use of a design kit: the :class:`DesignKit` typing Protocol.

Detectors type their ``kit`` argument against this Protocol, never against the concrete
:class:`rotorfdi_bench.episodes.designkit.DesignKit`, so that the design API is one
explicit list (a test checks that the concrete class satisfies it) and a user can fit a
detector on a kit of their own (measured data, another simulator) that provides it.

Everything here is design information: models of the nominal rig, fault-free
recordings on the design branch of the scenario and fault-free calibration episodes.
A kit never hands out test episodes or labels.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..episodes.recording import Recording
from ..physics.statespace import RotorStateSpace

__all__ = ["DesignKit"]


@runtime_checkable
class DesignKit(Protocol):
    """Design-time information about one scenario (rig, sensors, speed range, noise).

    Attributes
    ----------
    n_sensors : int
        Number of displacement sensors p.
    sensor_names : tuple of str
    sample_rate_hz : float
        Sample rate of every recording, Hz.
    speed_range_rad_s : (float, float)
        Operating speed range of the scenario (lowest, highest), rad/s.
    speed_max_rad_s : float
        Upper end of that range, rad/s.
    noise_std_m : float
        Displacement noise standard deviation, m.
    lowpass_hz : float
        Measurement low-pass cut-off, Hz (0: none).
    """

    n_sensors: int
    sensor_names: tuple[str, ...]
    sample_rate_hz: float
    speed_range_rad_s: tuple[float, float]
    speed_max_rad_s: float
    noise_std_m: float
    lowpass_hz: float

    def nominal_model(self) -> RotorStateSpace:
        """Nominal reduced model x' = (A0 + Omega Ag) x + B u, y = C x (SI units)."""
        ...

    def fault_input(self, disc: str | int = "left") -> np.ndarray:
        """(n, 2) input matrix F of an added unbalance force (N, x and y) at a disc."""
        ...

    def identified_model(self, omega_rad_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the model at the constant speed ``omega_rad_s`` (rad/s)."""
        ...

    def zero_speed_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the non-rotating model, A = A_G(0)."""
        ...

    def fault_free_recording(
        self, omega_rad_s: float, duration_s: float = 1.0, seed: int = 0
    ) -> Recording:
        """Fault-free recording at a constant speed (rad/s) of ``duration_s`` s."""
        ...

    def calibration_episodes(self, n: int, seed: int = 0) -> list[Recording]:
        """``n`` fault-free episodes of the scenario (for thresholds)."""
        ...
