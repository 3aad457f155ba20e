"""Run any fitted detector as a policy in ``RotorFDI-v0`` (duck-typed on the observation).

The environment observes frames ``(frame_samples, n_sensors + 1 [+ 1])``: the
displacements, the tachometer speed and (``include_angle=True``) the rotation angle
mod 2 pi. :class:`DetectorPolicy` turns each observation into a
:class:`~rotorfdi_bench.episodes.recording.Frame` (actuator voltages zero: the paper's
estimation and detection run with u = 0) and answers 1 when the detector alarms
inside the frame, so its first alarm falls in the frame that contains the first
alarmed sample of ``detector.score(recording)``. Detectors that use the angle
(``signal``, ``oracle``) need ``include_angle=True``; the angle only enters through
cos/sin, so mod 2 pi changes nothing. This module does not import the environments.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..episodes.recording import Frame

if TYPE_CHECKING:  # annotations only
    from .base import BaseDetector

__all__ = ["DetectorPolicy"]


class DetectorPolicy:
    """Callable policy ``action = policy(observation)`` wrapping a fitted detector.

    Parameters
    ----------
    detector : BaseDetector
        Fitted detector.
    include_angle : bool
        Whether the observation has the angle column (env option of the same name).
    n_inputs : int
        Actuator inputs of the model (zeros are fed).
    """

    def __init__(self, detector: BaseDetector, include_angle: bool = True, n_inputs: int = 2):
        self.detector = detector
        self.include_angle = bool(include_angle)
        self.n_inputs = int(n_inputs)
        self.reset()

    def reset(self) -> None:
        """Call at every env ``reset``."""
        self.detector.reset()
        self._k = 0
        self._angle = 0.0
        self.last_score = float("nan")

    def frame_from_observation(self, obs: np.ndarray) -> Frame:
        obs = np.asarray(obs, dtype=float)
        ns = self.detector.n_sensors_
        if obs.ndim != 2 or obs.shape[1] not in (ns + 1, ns + 2):
            raise ValueError(
                f"observation must have shape (k, {ns + 1} or {ns + 2}), got {obs.shape}"
            )
        k = obs.shape[0]
        fs = self.detector.sample_rate_hz_
        speed = obs[:, ns]
        if self.include_angle:
            if obs.shape[1] != ns + 2:
                raise ValueError("include_angle=True needs the angle column in the observation")
            angle = obs[:, ns + 1]
        else:  # integrate the tachometer speed (rectangle rule) as a stand-in
            angle = self._angle + np.cumsum(speed) / fs
            self._angle = float(angle[-1])
        t = (self._k + np.arange(k)) / fs
        self._k += k
        return Frame(obs[:, :ns], speed, angle, np.zeros((k, self.n_inputs)), t)

    def __call__(self, obs: np.ndarray) -> int:
        score, alarm = self.detector.update(self.frame_from_observation(obs))
        self.last_score = score
        return int(alarm)
