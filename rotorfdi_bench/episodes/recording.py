"""Measured episode data (:class:`Recording`) and its ground truth (:class:`GroundTruth`).

A recording is what a detector may see: sampled sensor displacements, the
tachometer speed and angle, and the actuator voltages. The ground truth is
kept in a separate attribute for scoring; detectors must never read it
(:meth:`Recording.without_truth` strips it).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..utils.jsonio import atomic_write_bytes, json_default

__all__ = ["GroundTruth", "Recording", "Frame"]


@dataclass
class GroundTruth:
    """Labels of one episode (for scoring only).

    Attributes
    ----------
    fault_active : (n_samples,) bool ndarray
        True from the fault onset on (also during an incipient ramp).
    fault_type : str
        ``"none"`` for a fault-free episode, else the fault-library name.
    onset_s : float
        Onset time in s from the episode start; NaN when fault-free.
    magnitude : float
        Fault magnitude in the fault type's own unit (documented in the fault library).
    params : dict
        Any further fault parameters (disc, angle, sensor, ramp time, ...).
    """

    fault_active: np.ndarray
    fault_type: str = "none"
    onset_s: float = float("nan")
    magnitude: float = 0.0
    params: dict = field(default_factory=dict)

    @property
    def is_faulty(self) -> bool:
        return self.fault_type != "none"


@dataclass
class Frame:
    """A block of consecutive samples (what a streaming detector gets per step).

    All arrays have the block length k as first dimension.
    """

    y: np.ndarray  # (k, n_sensors) displacements, m
    speed_rad_s: np.ndarray  # (k,) tachometer speed, rad/s
    angle_rad: np.ndarray  # (k,) tachometer rotation angle, rad (unwrapped)
    u: np.ndarray  # (k, n_inputs) actuator voltages, V
    t_s: np.ndarray  # (k,) sample times, s


@dataclass
class Recording:
    """Sampled signals of one episode.

    Attributes
    ----------
    sample_rate_hz : float
    y : (n_samples, n_sensors) ndarray
        Measured displacements in m (noise and optional 300 Hz low-pass included).
    speed_rad_s : (n_samples,) ndarray
        Tachometer speed in rad/s.
    angle_rad : (n_samples,) ndarray
        Tachometer rotation angle in rad, unwrapped.
    u : (n_samples, n_inputs) ndarray
        Actuator voltages in V.
    sensor_names : tuple of str
    truth : GroundTruth or None
        Labels; ``None`` in what detectors receive.
    meta : dict
        JSON-serialisable provenance (scenario name, seed, speed profile, ...).
    """

    sample_rate_hz: float
    y: np.ndarray
    speed_rad_s: np.ndarray
    angle_rad: np.ndarray
    u: np.ndarray
    sensor_names: tuple[str, ...]
    truth: GroundTruth | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.y = np.asarray(self.y, dtype=float)
        n = self.y.shape[0]
        if self.y.ndim != 2:
            raise ValueError(f"y must have shape (n_samples, n_sensors), got {self.y.shape}")
        for name in ("speed_rad_s", "angle_rad"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
            setattr(self, name, arr)
        self.u = np.asarray(self.u, dtype=float).reshape(n, -1)
        self.sensor_names = tuple(self.sensor_names)
        if len(self.sensor_names) != self.y.shape[1]:
            raise ValueError(
                f"sensor_names must have {self.y.shape[1]} entries, got {len(self.sensor_names)}"
            )
        if not self.sample_rate_hz > 0:
            raise ValueError(f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}")

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.y.shape[1]

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def t_s(self) -> np.ndarray:
        return np.arange(self.n_samples) / self.sample_rate_hz

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz

    def without_truth(self) -> "Recording":
        """Copy without labels and without provenance (what detectors receive).

        ``truth`` is None and ``meta`` is empty: the provenance (scenario name, episode
        seed, rig seed, drawn speed-profile parameters) would let a detector rebuild the
        episode with ``make_episode(scenario, seed)`` and read its label. What remains
        are the measured signals: ``sample_rate_hz``, ``y``, ``speed_rad_s``,
        ``angle_rad``, ``u`` and ``sensor_names``.
        """
        return Recording(
            self.sample_rate_hz,
            self.y,
            self.speed_rad_s,
            self.angle_rad,
            self.u,
            self.sensor_names,
            None,
            {},
        )

    def frame(self, start: int, stop: int) -> Frame:
        """Samples ``start:stop`` as a :class:`Frame`."""
        sl = slice(start, stop)
        return Frame(self.y[sl], self.speed_rad_s[sl], self.angle_rad[sl], self.u[sl], self.t_s[sl])

    # -- persistence ------------------------------------------------------------------
    def save_npz(self, path: str | os.PathLike) -> None:
        """Write to ``path`` (.npz) atomically, truth included when present."""
        arrays = {
            "y": self.y,
            "speed_rad_s": self.speed_rad_s,
            "angle_rad": self.angle_rad,
            "u": self.u,
            "sample_rate_hz": np.array(self.sample_rate_hz),
            "sensor_names": np.array(self.sensor_names),
            "meta_json": np.array(json.dumps(self.meta, default=json_default)),
        }
        if self.truth is not None:
            arrays["truth_fault_active"] = self.truth.fault_active
            arrays["truth_json"] = np.array(
                json.dumps(
                    {
                        "fault_type": self.truth.fault_type,
                        "onset_s": self.truth.onset_s,
                        "magnitude": self.truth.magnitude,
                        "params": self.truth.params,
                    },
                    default=json_default,
                )
            )
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | os.PathLike) -> "Recording":
        with np.load(path, allow_pickle=False) as z:
            truth = None
            if "truth_json" in z:
                info = json.loads(str(z["truth_json"]))
                truth = GroundTruth(
                    z["truth_fault_active"].astype(bool),
                    info["fault_type"],
                    float(info["onset_s"]),
                    float(info["magnitude"]),
                    info.get("params", {}),
                )
            return cls(
                float(z["sample_rate_hz"]),
                z["y"],
                z["speed_rad_s"],
                z["angle_rad"],
                z["u"],
                tuple(str(s) for s in z["sensor_names"]),
                truth,
                json.loads(str(z["meta_json"])),
            )
