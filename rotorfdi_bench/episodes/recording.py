"""Measured episode data (:class:`Recording`) and its ground truth (:class:`GroundTruth`).

A recording is what a detector may see: sampled sensor displacements, the
tachometer speed and angle, and the actuator voltages. The ground truth is
kept in a separate attribute for scoring; detectors must never read it
(:meth:`Recording.without_truth` strips it).
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..utils.jsonio import atomic_write_bytes, json_default
from ..utils.shapes import axis_length

__all__ = ["GroundTruth", "Recording", "Frame", "sample_times"]


@functools.lru_cache(maxsize=8)
def sample_times(n_samples: int, sample_rate_hz: float) -> np.ndarray:
    """``arange(n_samples) / sample_rate_hz`` (s), read-only, computed once per
    ``(n_samples, sample_rate_hz)`` and shared by every recording of that length and rate
    (a suite's episodes and their :meth:`Recording.without_truth` copies):
    :meth:`Recording.frame` slices it, and a detector's score reads a whole-recording frame
    (the division costs ~20 us per call). The last 8 pairs are kept."""
    t = np.arange(n_samples) / sample_rate_hz
    t.flags.writeable = False
    return t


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

    n_samples = axis_length("y", 0, "Number of samples (rows of ``y``).")
    n_sensors = axis_length("y", 1, "Number of sensors (columns of ``y``).")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def t_s(self) -> np.ndarray:
        """Sample times ``arange(n_samples) / sample_rate_hz`` in s (a writeable copy)."""
        return sample_times(self.n_samples, float(self.sample_rate_hz)).copy()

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
        # a read-only view of the shared sample times (the same numbers as
        # arange(*sl.indices(n)) / fs: each element is float(k) / fs either way)
        t_s = sample_times(self.n_samples, float(self.sample_rate_hz))[sl]  # a hashable key
        return Frame(self.y[sl], self.speed_rad_s[sl], self.angle_rad[sl], self.u[sl], t_s)

    # -- pandas -----------------------------------------------------------------------
    def signal_columns(self) -> dict[str, str]:
        """``{column: unit}`` of the signal columns of :meth:`to_pandas`, in order.

        ``<sensor>_m`` per sensor (displacement, m), ``speed_rad_s`` (rad/s),
        ``angle_rad`` (rad) and ``u<j>_V`` per actuator input j = 0, 1, ... (V).
        """
        cols = {f"{name}_m": "m" for name in self.sensor_names}
        cols.update(speed_rad_s="rad/s", angle_rad="rad")
        cols.update({f"u{j}_V": "V" for j in range(self.u.shape[1])})
        if len(cols) != self.n_sensors + 2 + self.u.shape[1]:
            raise ValueError(f"sensor_names {self.sensor_names} give clashing column names")
        return cols

    def to_pandas(self):
        """The recording as a :class:`pandas.DataFrame`, one row per sample.

        Returns
        -------
        DataFrame
            Index ``t_s``: sample time in s from the episode start. Columns
            (:meth:`signal_columns`, unit in the name): ``<sensor>_m`` displacements
            in m, ``speed_rad_s`` tachometer speed in rad/s, ``angle_rad`` rotation
            angle in rad, ``u<j>_V`` actuator voltages in V; for a labelled recording
            also the label columns ``fault_active`` (bool, from the onset on) and
            ``fault_type`` (the episode's fault type on every row). A recording
            without truth (:meth:`without_truth`, what detectors get) has no label
            columns. ``DataFrame.attrs`` holds ``sample_rate_hz`` (Hz),
            ``sensor_names``, ``units`` (column -> unit), ``meta`` and, when labelled,
            ``truth`` (``fault_type``, ``onset_s`` in s, ``magnitude``, ``params``).
            :meth:`from_pandas` inverts it.
        """
        import pandas as pd

        units = self.signal_columns()
        arrays = [self.y[:, i] for i in range(self.n_sensors)]
        arrays += [self.speed_rad_s, self.angle_rad]
        arrays += [self.u[:, j] for j in range(self.u.shape[1])]
        data = dict(zip(units, arrays, strict=True))
        attrs = {"sample_rate_hz": float(self.sample_rate_hz),
                 "sensor_names": list(self.sensor_names), "units": dict(units),
                 "meta": json.loads(json.dumps(self.meta, default=json_default))}
        if self.truth is not None:
            data["fault_active"] = np.asarray(self.truth.fault_active, dtype=bool)
            data["fault_type"] = np.full(self.n_samples, self.truth.fault_type, dtype=object)
            attrs["units"].update(fault_active="", fault_type="")
            attrs["truth"] = _truth_dict(self.truth)
        df = pd.DataFrame(data, index=pd.Index(self.t_s, name="t_s"))
        df.attrs = attrs
        return df

    to_frame = to_pandas

    @classmethod
    def from_pandas(cls, df) -> "Recording":
        """The recording of a DataFrame made by :meth:`to_pandas` (attrs included).

        Raises
        ------
        ValueError
            ``attrs`` lack ``sample_rate_hz`` or ``sensor_names``, a signal column is
            missing, or the index is not the sample times ``k / sample_rate_hz`` s.
        """
        attrs = dict(df.attrs)
        missing = [k for k in ("sample_rate_hz", "sensor_names") if k not in attrs]
        if missing:
            raise ValueError(f"df.attrs lacks {missing} (a frame made by Recording.to_pandas)")
        fs = float(attrs["sample_rate_hz"])
        names = tuple(str(s) for s in attrs["sensor_names"])
        n_u = sum(1 for c in df.columns if str(c).startswith("u") and str(c).endswith("_V"))
        probe = cls(fs, np.zeros((1, len(names))), [0.0], [0.0], np.zeros((1, n_u)), names)
        absent = [c for c in probe.signal_columns() if c not in df.columns]
        if absent:
            raise ValueError(f"df lacks the signal columns {absent}")
        t = np.asarray(df.index, dtype=float)
        if not np.allclose(t, np.arange(len(df)) / fs, rtol=0.0, atol=1e-9 / fs):
            raise ValueError(f"df.index must be the sample times k / {fs} s (t_s)")
        truth = None
        if "truth" in attrs and "fault_active" in df.columns:
            info = attrs["truth"]
            truth = GroundTruth(df["fault_active"].to_numpy(dtype=bool), str(info["fault_type"]),
                                float(info["onset_s"]), float(info["magnitude"]),
                                dict(info.get("params", {})))
        y = df[[f"{s}_m" for s in names]].to_numpy(dtype=float)
        u = df[[f"u{j}_V" for j in range(n_u)]].to_numpy(dtype=float).reshape(len(df), n_u)
        return cls(fs, y, df["speed_rad_s"].to_numpy(dtype=float),
                   df["angle_rad"].to_numpy(dtype=float), u, names, truth,
                   dict(attrs.get("meta", {})))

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
            arrays["truth_json"] = np.array(json.dumps(_truth_dict(self.truth)))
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


def _truth_dict(truth: GroundTruth) -> dict:
    """The scalar labels of ``truth`` as plain JSON types (NaN onset kept as float)."""
    info = {"fault_type": truth.fault_type, "onset_s": float(truth.onset_s),
            "magnitude": float(truth.magnitude), "params": truth.params}
    return json.loads(json.dumps(info, default=json_default))
