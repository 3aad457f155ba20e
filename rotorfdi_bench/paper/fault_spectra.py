"""Order spectra of the physics faults versus speed (issue 11): data, figure, files.

For each fault (crack, misalignment, rub) and each constant speed, an episode of the
benchmark's own truth model (:func:`~rotorfdi_bench.episodes.assembly.make_episode`, the
nonlinear branch) and its fault-free twin (same seed: same rig, unbalance and angle) are
simulated without noise; the fault's signature is their difference at one sensor,
``d(t) = y_fault(t) - y_healthy(t)`` (m). After ``settle_s`` (the start transient of the
fault decays; the fault grows over ``ramp_s`` so as to excite it little), the last
``n_revolutions`` whole revolutions give the one-sided
amplitude spectrum

.. math::

    A(o_k) = \\frac{2}{N} \\Bigl|\\sum_{j=0}^{N-1} d_j e^{-2\\pi i k j / N}\\Bigr|, \\qquad
    o_k = k / n_\\mathrm{rev}

over the *order* o (frequency / rotation frequency; resolution 1 / n_rev): with a whole
number of samples per revolution (each speed is moved to the nearest such speed,
:func:`revolution_locked_speed`) the integer orders fall on bins, so the 1x, 2x, 3x lines
have no leakage. What to expect: the breathing crack's 1x, 2x and 3x (its stiffness
``f(theta) dK(theta)`` has harmonics 0..3 of the rotation), the misalignment's 2x (with a
weaker 1x forcing, eps1 < eps2, and nothing above 2x), the rub's static line (the offset
stator's push) with, for a partial rub (one contact per revolution), a series of
super-harmonics. Non-synchronous content (sub-harmonics, the whirl of a full annular
rub) shows as lines between the integer orders; at the speeds of the published figure the
contact stays periodic (``tests/test_rotor_faults_spectra.py``).

:func:`fault_spectra` computes the data, :func:`plot_fault_spectra` draws it (top row:
the spectrum at one speed per fault; bottom row: the amplitudes of orders 1/2, 1, 2 and 3
versus speed, an order-tracking plot), :func:`write_fault_spectra` writes
``fault_spectra.png`` and ``fault_spectra.csv``; ``scripts/fault_spectra.py`` runs it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..episodes.assembly import make_episode
from ..episodes.scenario import Scenario, get_scenario
from ..sim.faults import PHYSICS_FAULTS
from ..utils.validation import check_choice, check_int, check_positive

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FaultSpectra", "revolution_locked_speed", "order_spectrum", "fault_spectra",
           "plot_fault_spectra", "write_fault_spectra", "DEFAULT_SPEEDS_RAD_S",
           "TRACKED_ORDERS"]

#: Default speeds (rad/s) of the figure: the paper rig's range, both critical speeds inside.
DEFAULT_SPEEDS_RAD_S = (120.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0, 900.0)
#: Orders drawn versus speed in the bottom row.
TRACKED_ORDERS = (0.5, 1.0, 2.0, 3.0)


@dataclass
class FaultSpectra:
    """Order spectra (module docstring) of several faults at several speeds.

    Attributes
    ----------
    orders : (m,) ndarray
        Orders 0, 1/n_rev, ..., up to ``max_order``.
    speeds_rad_s : (s,) ndarray
        The (revolution-locked) speeds, rad/s.
    amplitudes : dict
        Fault type -> (s, m) amplitude spectra of the deviation, m.
    sensor : int
        Sensor index (0-based) of the spectra.
    """

    orders: np.ndarray
    speeds_rad_s: np.ndarray
    amplitudes: dict = field(default_factory=dict)
    sensor: int = 0

    def amplitude_at(self, fault: str, order: float) -> np.ndarray:
        """(s,) amplitude (m) of the bin nearest ``order`` for each speed."""
        return self.amplitudes[fault][:, int(np.argmin(np.abs(self.orders - order)))]


def revolution_locked_speed(speed_rad_s: float, sample_rate_hz: float) -> tuple[float, int]:
    """``(speed, samples_per_rev)``: the speed nearest ``speed_rad_s`` (rad/s) at which a
    revolution takes a whole number of samples at ``sample_rate_hz`` (Hz)."""
    w = check_positive("speed_rad_s", speed_rad_s, "rad/s")
    fs = check_positive("sample_rate_hz", sample_rate_hz, "Hz")
    per_rev = max(int(round(2 * math.pi * fs / w)), 4)
    return 2 * math.pi * fs / per_rev, per_rev


def order_spectrum(signal: np.ndarray, samples_per_rev: int, n_revolutions: int,
                   max_order: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """``(orders, amplitude)`` of the last ``n_revolutions`` whole revolutions of ``signal``
    (module docstring), up to ``max_order``."""
    n = check_int("samples_per_rev", samples_per_rev, 4) * check_int("n_revolutions",
                                                                     n_revolutions, 1)
    x = np.asarray(signal, dtype=float)
    if x.shape[0] < n:
        raise ValueError(f"signal has {x.shape[0]} samples, n_revolutions x samples_per_rev "
                         f"needs {n}")
    spec = 2.0 * np.abs(np.fft.rfft(x[-n:])) / n
    spec[0] *= 0.5  # the mean is not doubled
    orders = np.arange(spec.size) / n_revolutions
    keep = orders <= max_order
    return orders[keep], spec[keep]


def _spectra_scenario(scenario) -> Scenario:
    base = get_scenario("rotor-faults") if scenario is None else get_scenario(scenario)
    return base.replace(noise_std_m=0.0, lowpass_hz=0.0, variation_bearing_stiffness=0.0,
                        variation_disc_mass=0.0, variation_damping=0.0,
                        speed_profile="constant", fault_free_probability=0.0,
                        incipient_probability=0.0, magnitude_scale_min=1.0,
                        magnitude_scale_max=1.0)


def fault_spectra(faults=PHYSICS_FAULTS, speeds_rad_s=DEFAULT_SPEEDS_RAD_S, sensor: int = 0,
                  n_revolutions: int = 16, settle_s: float = 1.0, scenario=None,
                  seed: int = 0, max_order: float = 5.0, onset_s: float = 0.05,
                  ramp_s: float = 0.5) -> FaultSpectra:
    """Order spectra of ``faults`` at ``speeds_rad_s`` (module docstring).

    Parameters
    ----------
    faults : sequence of str
        Physics fault types (magnitudes and parameters from the scenario).
    speeds_rad_s : sequence of float
        Constant speeds (rad/s), each moved to the nearest revolution-locked speed.
    sensor : int
        Sensor index (0-based).
    n_revolutions : int
        Revolutions analysed (the order resolution is 1 / n_revolutions).
    settle_s : float
        Time (s) between the end of the ramp and the analysed window.
    scenario : Scenario, name or dict, optional
        Rig, fault parameters and sample rate (default: the ``rotor-faults`` suite's); noise,
        rig variation and magnitude spread are switched off.
    seed : int
        Episode seed (rig draw and angles; the same for every fault and speed).
    max_order : float
        Highest order kept.
    onset_s : float
        Fault onset (s).
    ramp_s : float
        The fault grows over ``ramp_s`` (s; incipient, 0: abrupt): a slow growth hardly
        excites the lightly damped modes, whose ringing would otherwise show between the
        integer orders (1 % damping: time constants of about 0.4 s).
    """
    sc = _spectra_scenario(scenario)
    for f in faults:
        check_choice("faults entry", f, PHYSICS_FAULTS)
    check_int("sensor", sensor, 0, sc.n_sensors - 1)
    check_positive("settle_s", settle_s, "s")
    locked = [revolution_locked_speed(w, sc.sample_rate_hz) for w in speeds_rad_s]
    amps = {f: [] for f in faults}
    orders = None
    for w, per_rev in locked:
        duration = onset_s + ramp_s + settle_s + n_revolutions * per_rev / sc.sample_rate_hz
        sw = sc.replace(speed_min_rad_s=w, speed_max_rad_s=w, duration_s=duration,
                        onset_min_s=onset_s, onset_max_s=onset_s, fault_types=tuple(faults))
        healthy = make_episode(sw, seed, overrides={"fault_type": "none"}).y[:, sensor]
        for f in faults:
            y = make_episode(sw, seed, overrides={"fault_type": f, "ramp_s": ramp_s}).y[:, sensor]
            orders, a = order_spectrum(y - healthy, per_rev, n_revolutions, max_order)
            amps[f].append(a)
    return FaultSpectra(orders, np.array([w for w, _ in locked]),
                        {f: np.array(v) for f, v in amps.items()}, int(sensor))


def plot_fault_spectra(spectra: FaultSpectra, reference_speed_index: int | None = None
                       ) -> Figure:
    """Figure (module docstring): per fault, the spectrum at the reference speed (default:
    the middle one) on top and the :data:`TRACKED_ORDERS` versus speed below (um)."""
    from matplotlib.figure import Figure

    faults = list(spectra.amplitudes)
    i_ref = len(spectra.speeds_rad_s) // 2 if reference_speed_index is None else int(
        reference_speed_index)
    fig = Figure(figsize=(4.2 * len(faults), 7.0))
    axes = fig.subplots(2, len(faults), squeeze=False)
    floor = 1e-9  # um: keeps zero bins on the log axis
    for col, f in enumerate(faults):
        top, bottom = axes[0, col], axes[1, col]
        top.semilogy(spectra.orders, np.maximum(spectra.amplitudes[f][i_ref] * 1e6, floor),
                     lw=1.0, label=f"{f}, {spectra.speeds_rad_s[i_ref]:.0f} rad/s")
        for o in (1, 2, 3):
            top.axvline(o, color="0.7", lw=0.6, ls=":")
        top.set_xlabel("order (frequency / rotation frequency)")
        top.set_ylabel(f"deviation amplitude, sensor {spectra.sensor + 1} (um)")
        top.set_title(f"{f}: spectrum at {spectra.speeds_rad_s[i_ref]:.0f} rad/s")
        top.grid(True, which="both", alpha=0.3)
        for o in TRACKED_ORDERS:
            bottom.semilogy(spectra.speeds_rad_s,
                            np.maximum(spectra.amplitude_at(f, o) * 1e6, floor), "o-",
                            ms=3, label=f"{o:g}x")
        bottom.set_xlabel("speed (rad/s)")
        bottom.set_ylabel("order amplitude (um)")
        bottom.set_title(f"{f}: orders versus speed")
        bottom.legend(fontsize=8)
        bottom.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def write_fault_spectra(out_dir, **kwargs) -> dict[str, Path]:
    """Compute (:func:`fault_spectra` with ``kwargs``) and write ``fault_spectra.png`` and
    ``fault_spectra.csv`` (columns fault, speed_rad_s, order, amplitude_m) to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spectra = fault_spectra(**kwargs)
    png = out / "fault_spectra.png"
    plot_fault_spectra(spectra).savefig(png, dpi=110)
    table = out / "fault_spectra.csv"
    with table.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["fault", "speed_rad_s", "order", "amplitude_m"])
        for f, amp in spectra.amplitudes.items():
            for i, speed in enumerate(spectra.speeds_rad_s):
                for o, a in zip(spectra.orders, amp[i], strict=True):
                    w.writerow([f, f"{speed:.10g}", f"{o:.10g}", f"{a:.10g}"])
    return {"png": png, "csv": table}
