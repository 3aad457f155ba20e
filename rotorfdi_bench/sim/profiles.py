"""Speed profiles: rotation angle, speed and angular acceleration as analytic functions of time.

A :class:`SpeedProfile` gives phi(t) (rad), Omega(t) = phi' (rad/s) and phi''
(rad/s^2) in closed form, so the unbalance forcing of the truth model and the
tachometer angle are exact at any time (no numerical integration of the speed).

* :class:`ConstantSpeed`: Omega constant (enables the exact constant-speed path
  of :mod:`rotorfdi_bench.sim.exact`);
* :class:`PiecewiseLinearSpeed`: Omega linear between knots (run-up, coast-down,
  speed steps with finite transitions);
* :class:`FluctuatingSpeed`: a mean plus a band-limited random fluctuation.

:meth:`SpeedProfile.to_dict` gives the parameters of a profile (an episode's
metadata records them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..utils.validation import check_nonnegative, check_positive

__all__ = ["SpeedProfile", "ConstantSpeed", "PiecewiseLinearSpeed", "FluctuatingSpeed"]


class SpeedProfile:
    """Rotation angle phi(t) (rad), speed Omega(t) = phi' (rad/s), acceleration phi'' (rad/s^2).

    Subclasses give all three analytically, so the unbalance forcing and the
    tachometer angle are exact at any time.
    """

    #: True when Omega is the same at all times (enables the exact path).
    is_constant: bool = False

    def evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(phi_rad, omega_rad_s, alpha_rad_s2)`` at times ``t_s`` (s)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError

    def speed_range(self, duration_s: float) -> tuple[float, float]:
        """(min, max) of Omega over [0, duration_s], rad/s (sampled, for grids and checks)."""
        t = np.linspace(0.0, duration_s, 2001)
        om = self.evaluate(t)[1]
        return float(om.min()), float(om.max())


@dataclass(frozen=True)
class ConstantSpeed(SpeedProfile):
    """Omega(t) = omega_rad_s, phi(t) = phase_rad + Omega t."""

    omega_rad_s: float
    phase_rad: float = 0.0
    is_constant: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        check_nonnegative("omega_rad_s", self.omega_rad_s, "rad/s")

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        return (
            self.phase_rad + self.omega_rad_s * t,
            np.full_like(t, self.omega_rad_s),
            np.zeros_like(t),
        )

    def to_dict(self) -> dict:
        return {"kind": "constant", "omega_rad_s": self.omega_rad_s, "phase_rad": self.phase_rad}


@dataclass(frozen=True)
class PiecewiseLinearSpeed(SpeedProfile):
    """Omega linear between knots ``(times_s[i], speeds_rad_s[i])``, constant outside.

    Covers run-up, coast-down and speed steps (steps with a finite transition
    time; a jump in speed would need an infinite torque). phi is the exact
    integral (piecewise quadratic), phi'' piecewise constant.
    """

    times_s: tuple[float, ...]
    speeds_rad_s: tuple[float, ...]
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        s = np.asarray(self.speeds_rad_s, dtype=float)
        if t.ndim != 1 or t.size < 1 or t.shape != s.shape:
            raise ValueError("times_s and speeds_rad_s must be 1-D sequences of equal length >= 1")
        if np.any(np.diff(t) <= 0.0) or not np.all(np.isfinite(t)):
            raise ValueError(
                f"times_s must be finite and strictly increasing, got {self.times_s!r}"
            )
        if np.any(s < 0.0) or not np.all(np.isfinite(s)):
            raise ValueError(
                f"speeds_rad_s must be finite and >= 0 rad/s, got {self.speeds_rad_s!r}"
            )
        object.__setattr__(self, "times_s", tuple(float(v) for v in t))
        object.__setattr__(self, "speeds_rad_s", tuple(float(v) for v in s))

    @property
    def is_constant(self) -> bool:  # type: ignore[override]
        return len(set(self.speeds_rad_s)) == 1

    def _antiderivative(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        kt = np.asarray(self.times_s)
        ks = np.asarray(self.speeds_rad_s)
        slopes = np.diff(ks) / np.diff(kt) if kt.size > 1 else np.zeros(0)
        # integral of Omega from the first knot to every knot (trapezoid is exact here)
        F_knots = np.concatenate([[0.0], np.cumsum(0.5 * (ks[1:] + ks[:-1]) * np.diff(kt))])
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 1)
        dt = t - kt[i]
        inside = (t >= kt[0]) & (t < kt[-1])
        slope = np.where(
            inside, slopes[np.minimum(i, max(slopes.size - 1, 0))] if slopes.size else 0.0, 0.0
        )
        omega = ks[i] + slope * dt
        F = F_knots[i] + ks[i] * dt + 0.5 * slope * dt**2
        return F, omega, slope

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        F, omega, alpha = self._antiderivative(t)
        F0 = self._antiderivative(np.array(0.0))[0]
        return F - F0 + self.phase_rad, omega, alpha * np.ones_like(t)

    def to_dict(self) -> dict:
        return {
            "kind": "piecewise_linear",
            "times_s": list(self.times_s),
            "speeds_rad_s": list(self.speeds_rad_s),
            "phase_rad": self.phase_rad,
        }


@dataclass(frozen=True)
class FluctuatingSpeed(SpeedProfile):
    """Band-limited random fluctuation around a mean speed.

    ``Omega(t) = mean + sum_i a_i sin(2 pi f_i t + theta_i)`` with a finite set of
    frequencies f_i (Hz) inside the band; phi and phi'' are the exact integral
    and derivative. Draw the components with :meth:`random`.
    """

    mean_rad_s: float
    amplitudes_rad_s: tuple[float, ...]
    frequencies_hz: tuple[float, ...]
    phases_rad: tuple[float, ...]
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.amplitudes_rad_s)
        if len(self.frequencies_hz) != n or len(self.phases_rad) != n:
            raise ValueError(
                "amplitudes_rad_s, frequencies_hz and phases_rad must have equal length"
            )
        if any(f <= 0 for f in self.frequencies_hz):
            raise ValueError(f"frequencies_hz must be > 0 Hz, got {self.frequencies_hz!r}")
        if self.mean_rad_s - sum(abs(a) for a in self.amplitudes_rad_s) < 0.0:
            raise ValueError(
                "mean_rad_s must exceed the sum of |amplitudes_rad_s| (speed stays >= 0)"
            )
        for name in ("amplitudes_rad_s", "frequencies_hz", "phases_rad"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        mean_rad_s: float,
        std_rad_s: float,
        bandwidth_hz: float,
        n_components: int = 16,
    ) -> "FluctuatingSpeed":
        """Random fluctuation with standard deviation ``std_rad_s`` in (0, bandwidth_hz] Hz.

        Frequencies uniform in the band, phases uniform, equal amplitudes
        ``std * sqrt(2 / n)``, so the variance is std^2. The amplitude sum is
        capped so that the speed stays non-negative.
        """
        check_nonnegative("fluctuation_std_rad_s", std_rad_s, "rad/s")
        check_positive("fluctuation_bandwidth_hz", bandwidth_hz, "Hz")
        f = rng.uniform(0.0, bandwidth_hz, n_components)
        f = np.maximum(f, 1e-3 * bandwidth_hz)
        th = rng.uniform(0.0, 2.0 * np.pi, n_components)
        a = np.full(n_components, std_rad_s * math.sqrt(2.0 / n_components))
        if a.sum() > 0.9 * mean_rad_s:
            a *= 0.9 * mean_rad_s / a.sum()
        return cls(float(mean_rad_s), tuple(a), tuple(f), tuple(th))

    @property
    def is_constant(self) -> bool:  # type: ignore[override]
        return not any(self.amplitudes_rad_s)

    def evaluate(self, t_s):
        t = np.asarray(t_s, dtype=float)
        a = np.asarray(self.amplitudes_rad_s)
        w = 2.0 * np.pi * np.asarray(self.frequencies_hz)
        th = np.asarray(self.phases_rad)
        arg = t[..., None] * w + th
        omega = self.mean_rad_s + np.sin(arg) @ a
        alpha = np.cos(arg) @ (a * w)
        phi = self.phase_rad + self.mean_rad_s * t + (np.cos(th) - np.cos(arg)) @ (a / w)
        return phi, omega, alpha

    def to_dict(self) -> dict:
        return {
            "kind": "fluctuating",
            "mean_rad_s": self.mean_rad_s,
            "amplitudes_rad_s": list(self.amplitudes_rad_s),
            "frequencies_hz": list(self.frequencies_hz),
            "phases_rad": list(self.phases_rad),
            "phase_rad": self.phase_rad,
        }
