"""Measurement chain: sensor faults, sensor noise, optional anti-alias low-pass, tachometer.

Order of operations for the displacement channels (all in m):

1. the truth model's sensed displacement ``C x(t_k)``;
2. a sensor fault, if the episode has one (:func:`rotorfdi_bench.sim.faults.apply_sensor_fault`);
3. additive white Gaussian noise, std ``noise_std_m`` per sample
   (default 1e-7 m = 0.1 um, the order of the resolution of eddy-current
   displacement probes at 10 kHz bandwidth; the rig's unbalance response is
   about 1-30 um away from the resonances and some 100 um at them);
4. optionally a causal Butterworth low-pass of order ``lowpass_order`` at
   ``lowpass_hz`` (the paper's test rig: 300 Hz). The filter starts from its
   steady state for the first sample (its transient decays within a few ms).

The tachometer gives the speed (rad/s) and the unwrapped rotation angle
(rad), each with optional white Gaussian noise.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ..utils.validation import check_int, check_nonnegative
from .faults import SENSOR_FAULTS, Fault, apply_sensor_fault

__all__ = ["MeasurementChain", "DisplacementNoise", "DEFAULT_NOISE_STD_M"]

#: Default displacement noise std, m.
DEFAULT_NOISE_STD_M = 1e-7


@dataclass(frozen=True)
class MeasurementChain:
    """Sensor noise, optional low-pass and tachometer noise.

    Parameters
    ----------
    noise_std_m : float
        Displacement noise std per sample, m (>= 0).
    lowpass_hz : float
        Cut-off of the low-pass in Hz; 0 disables it. Must lie below Nyquist.
    lowpass_order : int
        Butterworth order (>= 1).
    tach_speed_noise_std_rad_s : float
        Tachometer speed noise std, rad/s.
    tach_angle_noise_std_rad : float
        Tachometer angle noise std, rad.
    """

    noise_std_m: float = DEFAULT_NOISE_STD_M
    lowpass_hz: float = 0.0
    lowpass_order: int = 2
    tach_speed_noise_std_rad_s: float = 0.0
    tach_angle_noise_std_rad: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (
            ("noise_std_m", "m"),
            ("lowpass_hz", "Hz"),
            ("tach_speed_noise_std_rad_s", "rad/s"),
            ("tach_angle_noise_std_rad", "rad"),
        ):
            check_nonnegative(name, getattr(self, name), unit)
        check_int("lowpass_order", self.lowpass_order, 1)

    def check(self, sample_rate_hz: float) -> None:
        if self.lowpass_hz and not self.lowpass_hz < 0.5 * sample_rate_hz:
            raise ValueError(
                f"lowpass_hz must lie in (0, {0.5 * sample_rate_hz:g}) Hz (below Nyquist of "
                f"sample_rate_hz={sample_rate_hz:g}) or be 0 (off), got {self.lowpass_hz!r}"
            )

    def lowpass(self, y: np.ndarray, sample_rate_hz: float) -> np.ndarray:
        """Causal Butterworth low-pass along axis 0, started in its steady state for y[0]."""
        if not self.lowpass_hz:
            return y
        self.check(sample_rate_hz)
        import scipy.signal as ss  # here: importing scipy.signal costs about 1 s (scipy.stats)

        sos = ss.butter(int(self.lowpass_order), self.lowpass_hz, fs=sample_rate_hz, output="sos")
        zi = ss.sosfilt_zi(sos)  # (n_sections, 2), unit-step steady state
        zi = zi[:, :, None] * y[0][None, None, :]
        out, _ = ss.sosfilt(sos, y, axis=0, zi=zi)
        return out

    def can_defer_noise(self, fault: Fault | None = None) -> bool:
        """Whether :meth:`measure_deferred` applies: no low-pass (it needs the whole noisy
        signal), no tachometer noise (its draws follow the displacement draws) and no
        frozen sensor (it holds a noisy value)."""
        return (
            not self.lowpass_hz
            and not self.tach_speed_noise_std_rad_s
            and not self.tach_angle_noise_std_rad
            and (fault is None or fault.fault_type != "sensor_frozen")
        )

    def measure_deferred(
        self,
        y_true: np.ndarray,
        speed_rad_s: np.ndarray,
        angle_rad: np.ndarray,
        sample_rate_hz: float,
        rng: np.random.Generator,
        fault: Fault | None = None,
        fault_rng: np.random.Generator | None = None,
    ):
        """:meth:`measure` with the displacement noise left to draw.

        Returns ``(y_noise_free, speed, angle, noise)``: the sensed signals with the sensor
        fault but without noise, the (noise-free) tachometer signals and a
        :class:`DisplacementNoise` that adds the noise rows on demand, in sample order;
        with all rows added, ``y`` equals :meth:`measure`'s bit for bit. An environment
        whose episodes end after a few frames so draws a few frames' noise instead of
        the whole episode's. Only when :meth:`can_defer_noise`.
        """
        if not self.can_defer_noise(fault):
            raise ValueError("measure_deferred needs lowpass_hz = 0, no tachometer noise and "
                             "no sensor_frozen fault (can_defer_noise)")
        self.check(sample_rate_hz)
        y = np.asarray(y_true, dtype=float)
        if fault is not None and fault.fault_type in SENSOR_FAULTS:
            y = apply_sensor_fault(
                y,
                fault,
                sample_rate_hz,
                fault_rng if fault_rng is not None else np.random.default_rng(0),
            )
        noise = DisplacementNoise(rng, self.noise_std_m, y.shape)
        speed = np.array(speed_rad_s, dtype=float, copy=True)
        angle = np.array(angle_rad, dtype=float, copy=True)
        return y, speed, angle, noise

    def measure(
        self,
        y_true: np.ndarray,
        speed_rad_s: np.ndarray,
        angle_rad: np.ndarray,
        sample_rate_hz: float,
        rng: np.random.Generator,
        fault: Fault | None = None,
        fault_rng: np.random.Generator | None = None,
        overwrite_y_true: bool = False,
        reuse_tach_inputs: bool = False,
    ):
        """Return measured ``(y, speed, angle)`` from noise-free signals.

        ``rng`` draws the noise in this order: displacement (n * n_y numbers), speed
        (n), angle (n). Tachometer draws that no later draw follows are skipped when
        their std is 0 (nothing draws from ``rng`` afterwards, and ``x + 0 * noise ==
        x``), so the results equal those of drawing all of them. ``fault_rng`` draws
        the extra noise of a sensor fault. ``overwrite_y_true=True`` lets the noisy
        signal take ``y_true``'s memory (a float64 array the caller no longer needs):
        the same values without a fresh buffer, whose first touch costs more than the
        additions on a loaded machine. ``reuse_tach_inputs=True`` likewise returns a
        noise-free tachometer channel (std 0) as the given float64 array itself instead
        of a copy (the caller's own arrays, e.g. a simulation result's rows).
        """
        self.check(sample_rate_hz)
        y = np.asarray(y_true, dtype=float)
        n = y.shape[0]
        own = overwrite_y_true and y is y_true and y.flags.writeable and y.flags.c_contiguous
        if fault is not None and fault.fault_type in SENSOR_FAULTS:
            y = apply_sensor_fault(
                y,
                fault,
                sample_rate_hz,
                fault_rng if fault_rng is not None else np.random.default_rng(0),
            )
            own = True  # a new array
        # the draws scaled, then the signal added (x + s n: the same rounding in any form)
        if own:
            draws = _scratch(y.shape)
            rng.standard_normal(out=draws)
            draws *= self.noise_std_m
            y += draws
        else:
            noisy = rng.standard_normal(y.shape)
            noisy *= self.noise_std_m
            noisy += y
            y = noisy
        # the speed draws precede the angle draws: drawn whenever either channel is noisy
        angle_noisy = bool(self.tach_angle_noise_std_rad)
        speed = _tach(speed_rad_s, self.tach_speed_noise_std_rad_s, rng, n, angle_noisy,
                      reuse_tach_inputs)
        angle = _tach(angle_rad, self.tach_angle_noise_std_rad, rng, n, False, reuse_tach_inputs)
        if fault is not None and fault.fault_type == "sensor_frozen":
            # a stuck sensor output carries no noise either: hold the noisy onset value
            k0 = int(round(fault.onset_s * sample_rate_hz))
            j = int(fault.params.get("sensor", 0))
            if k0 < n:
                y[k0:, j] = y[k0, j]
        y = self.lowpass(y, sample_rate_hz)
        return y, speed, angle


_SCRATCH = threading.local()


def _scratch(shape: tuple[int, ...]) -> np.ndarray:
    """A float64 buffer of ``shape`` reused by the calls of this thread (its contents are
    overwritten by every user)."""
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.shape != shape:
        buf = np.empty(shape)
        _SCRATCH.buf = buf
    return buf


def _tach(signal, std: float, rng: np.random.Generator, n: int, draw: bool,
          reuse: bool = False) -> np.ndarray:
    """Tachometer channel ``signal + std * noise`` (a new array, or with ``reuse`` and
    ``std`` 0 the float64 ``signal`` itself); the n draws are skipped when ``std`` is 0
    unless ``draw`` (a later channel needs the stream)."""
    given = signal
    signal = np.asarray(signal, dtype=float)
    if not std:
        if draw:
            rng.standard_normal(n)
        return signal if reuse and signal is given else signal.copy()
    return signal + std * rng.standard_normal(n)


class DisplacementNoise:
    """The displacement noise ``noise_std_m * N(0, 1)`` of one episode, drawn on demand.

    The draws come from the episode's noise generator in sample order, exactly the
    numbers :meth:`MeasurementChain.measure` draws in one call (a Generator fills an
    array sequentially, so consecutive draws of rows give the same stream); adding them
    to the noise-free rows gives the same sums (``y + s n`` is commutative).

    Parameters
    ----------
    rng : numpy.random.Generator
        The episode's noise generator (nothing drawn from it yet).
    std_m : float
        Noise std per sample, m.
    shape : (n_samples, n_y)
        Shape of the displacement signals.
    """

    def __init__(self, rng: np.random.Generator, std_m: float, shape: tuple[int, int]):
        self._rng = rng
        self.std_m = float(std_m)
        self.shape = (int(shape[0]), int(shape[1]))
        #: First sample whose noise has not been drawn yet.
        self.next_sample = 0

    def add_to(self, rows: np.ndarray, start: int) -> None:
        """Add the noise of samples ``start .. start + len(rows) - 1`` to ``rows`` (m) in place.

        ``rows`` may be a strided view (e.g. the sensor columns of an observation buffer).
        ``start`` must be :attr:`next_sample` (the rows come in order, each once).
        """
        if start != self.next_sample:
            raise ValueError(f"start must be the next undrawn sample {self.next_sample}, "
                             f"got {start}")
        k = rows.shape[0]
        if rows.ndim != 2 or rows.shape[1] != self.shape[1] or start + k > self.shape[0]:
            raise ValueError(f"rows must have shape (k, {self.shape[1]}) with start + k <= "
                             f"{self.shape[0]}, got {rows.shape} at start {start}")
        draws = self._rng.standard_normal((k, self.shape[1]))
        draws *= self.std_m
        rows += draws
        self.next_sample = start + k
