"""``render_mode="rgb_array"``: sensor traces of the current frame and the orbit of one plane.

The picture (``WIDTH`` x ``HEIGHT`` pixels, RGB uint8) has two panels:

* left: the displacement sensors over the current frame in um against time in ms
  (one line per sensor, legend outside the axes);
* right: the orbit of the first sensor plane (the first x sensor against the y
  sensor at the same axial position) over the frames played so far, the current
  frame highlighted.

Drawn with matplotlib's Agg canvas (no display needed); one figure per
environment, reused for every frame, so a :class:`gymnasium.wrappers.RecordVideo`
recording costs a few tens of ms per frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameRenderer", "WIDTH", "HEIGHT", "orbit_pair"]

WIDTH, HEIGHT = 800, 360
_DPI = 100


def orbit_pair(sensors) -> tuple[int, int] | None:
    """Indices (x, y) of the first sensor plane with an x and a y sensor, or None.

    ``sensors``: the rig's :class:`~rotorfdi_bench.physics.components.Sensor` objects
    (attributes ``position_m`` and ``direction``).
    """
    for i, s in enumerate(sensors):
        if s.direction != "x":
            continue
        for j, t in enumerate(sensors):
            if t.direction == "y" and abs(t.position_m - s.position_m) < 1e-9:
                return i, j
    return None


class FrameRenderer:
    """Draws frames of one environment into RGB arrays (see the module docstring).

    Parameters
    ----------
    sensor_names : sequence of str
        Names of the displacement columns (legend).
    pair : (int, int) or None
        Sensor columns of the orbit (x, y); None draws no orbit panel content.
    sample_rate_hz : float
        Sample rate (Hz) for the time axis.
    """

    def __init__(self, sensor_names, pair, sample_rate_hz: float):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.sensor_names = list(sensor_names)
        self.pair = pair
        self.fs = float(sample_rate_hz)
        self.fig = Figure(figsize=(WIDTH / _DPI, HEIGHT / _DPI), dpi=_DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax_t = self.fig.add_axes((0.08, 0.15, 0.45, 0.72))
        self.ax_o = self.fig.add_axes((0.72, 0.15, 0.26, 0.72))

    def draw(self, frames: np.ndarray, t_s: float, status: str) -> np.ndarray:
        """RGB image (HEIGHT, WIDTH, 3) uint8 of ``frames`` (frames so far, samples, columns)
        in physical units (m); ``t_s`` is the time (s) of the last sample, ``status`` a title."""
        n_s = len(self.sensor_names)
        cur = frames[-1]
        k = cur.shape[0]
        t_ms = (t_s - (k - 1 - np.arange(k)) / self.fs) * 1e3
        ax = self.ax_t
        ax.clear()
        for j in range(n_s):
            ax.plot(t_ms, cur[:, j] * 1e6, lw=0.8, label=self.sensor_names[j])
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("displacement (um)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
        ax.set_title(status, fontsize=9, loc="left")
        ax = self.ax_o
        ax.clear()
        if self.pair is not None:
            i, j = self.pair
            hist = frames.reshape(-1, frames.shape[-1])
            ax.plot(hist[:, i] * 1e6, hist[:, j] * 1e6, lw=0.5, color="0.7")
            ax.plot(cur[:, i] * 1e6, cur[:, j] * 1e6, lw=1.2, color="C3")
            ax.set_xlabel(f"{self.sensor_names[i]} (um)")
            ax.set_ylabel(f"{self.sensor_names[j]} (um)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title("orbit", fontsize=9)
        self.canvas.draw()
        rgba = np.asarray(self.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3])

    def close(self) -> None:
        self.fig.clear()
