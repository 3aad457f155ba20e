"""How visible a suite's unbalance fault is in the raw sensor signals, rig by rig.

The fault of the paper's studies is an added unbalance; whether it shows in the raw
displacements depends on the rig's initial unbalance layout (its ``rig_seed``). For one
rig, the *raw amplitude ratio* at speed Omega and sensor j is

.. math::

    \\rho_j(\\Omega) = |Y_{1,j}(\\Omega)| / |Y_{0,j}(\\Omega)|,

the steady-state amplitude with the fault over that without it (noise-free, the
scenario's truth model of the nominal rig, :func:`rotorfdi_bench.paper.reproduce.
steady_state_outputs`). ``rho = 1`` means invisible in the amplitudes; the paper's Fig. 6
shows curves nearly on top of each other. The fault can also turn the phase of the
synchronous response without changing its amplitude (or even lower the amplitude), so the
relative change of the complex response,
``c_j(Omega) = |Y_{1,j} - Y_{0,j}| / |Y_{0,j}|``, is reported too (what a detector that
knows the phase could see at best).

* ``disc_unbalance`` (paper Sec. 4.3): the scenario's disc fault at its nominal size
  (``fault_magnitudes`` or the default, relative to that disc's initial unbalance, scale 1)
  and ``fault_angle_deg`` relative to it.
* ``shaft_unbalance`` (paper Sec. 5, 14.3 g mm at the left disc): its nominal m e at
  ``fault_position_m``; its angle is drawn per episode, so ``rho`` is taken over
  :data:`N_SHAFT_ANGLES` equally spaced angles as well.

Speeds: the scenario's constant speed, or :data:`N_SPEEDS` equally spaced speeds over its
range (from 1 Hz up: at standstill there is no unbalance force). Per rig,
:func:`rig_fault_ratios` reports the median, minimum and maximum of ``rho`` over the speeds,
sensors (and angles), the median of ``c``, and the left disc's share of the total
initial m e.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["N_SPEEDS", "N_SHAFT_ANGLES", "RIG_RATIO_COLUMNS", "fault_ratio_speeds_rad_s",
           "raw_fault_ratios", "rig_fault_ratios"]

#: Speeds of a suite whose speed varies.
N_SPEEDS = 64
#: Angles of a shaft-unbalance fault (its angle is random per episode).
N_SHAFT_ANGLES = 12
#: Columns of ``rig_fault_ratios.csv``.
RIG_RATIO_COLUMNS = ("suite", "rig", "fault_type", "left_disc_share", "speed_min_hz",
                     "speed_max_hz", "n_points", "ratio_median", "ratio_min", "ratio_max",
                     "change_median")


def fault_ratio_speeds_rad_s(scenario, n_speeds: int = N_SPEEDS) -> np.ndarray:
    """Speeds (rad/s) at which the ratio is evaluated (see the module docstring)."""
    lo, hi = float(scenario.speed_min_rad_s), float(scenario.speed_max_rad_s)
    if hi == lo:
        return np.array([hi])
    lo = max(lo, 2 * np.pi * 1.0)
    return np.linspace(lo, max(hi, lo), int(n_speeds))


def _fault_unbalances(scenario, layout, disc_position_m: float) -> list:
    """The added unbalance(s) of the scenario's fault (several angles for a shaft fault)."""
    from ..physics.rotor import Unbalance
    from ..sim.faults import DEFAULT_MAGNITUDES, disc_fault_unbalance

    ftype = scenario.fault_types[0]
    size = scenario.fault_magnitudes.get(ftype, DEFAULT_MAGNITUDES.get(ftype, math.nan))
    if ftype == "disc_unbalance":
        return [disc_fault_unbalance(layout, disc_position_m, size,
                                     math.radians(scenario.fault_angle_deg))]
    if ftype == "shaft_unbalance":
        z = scenario.fault_position_m if scenario.fault_position_m >= 0 else disc_position_m
        angles = 2 * np.pi * np.arange(N_SHAFT_ANGLES) / N_SHAFT_ANGLES
        return [Unbalance(float(z), size * 1e-6, float(a)) for a in angles]
    raise ValueError(f"fault_types[0] must be 'disc_unbalance' or 'shaft_unbalance' for a raw "
                     f"amplitude ratio, got {ftype!r}")


def raw_fault_ratios(scenario, omegas_rad_s) -> tuple[np.ndarray, np.ndarray]:
    """``(rho, c)`` of the scenario's rig, each of shape (n_faults, n_speeds, n_sensors)."""
    from ..episodes.assembly import truth_state_space
    from ..episodes.sampling import rig_unbalances
    from .reproduce import steady_state_outputs

    truth = truth_state_space(scenario.nominal_config(), scenario.truth_model)
    layout = rig_unbalances(scenario)
    disc = truth.rotor.disc(scenario.fault_disc if scenario.fault_disc != "random" else "left")
    y0 = steady_state_outputs(truth, layout, omegas_rad_s)
    a0 = np.maximum(np.abs(y0), np.finfo(float).tiny)
    rho, change = [], []
    for added in _fault_unbalances(scenario, layout, disc.position_m):
        y1 = steady_state_outputs(truth, [*layout, added], omegas_rad_s)
        rho.append(np.abs(y1) / a0)
        change.append(np.abs(y1 - y0) / a0)
    return np.array(rho), np.array(change)


def rig_fault_ratios(suite, n_speeds: int = N_SPEEDS) -> list[dict]:
    """One row (:data:`RIG_RATIO_COLUMNS`) per rig of ``suite`` (``rig`` = its ``rig_seed``)."""
    from ..episodes.sampling import rig_unbalances

    rows = []
    for rig in suite.rigs():
        sc = suite.rig_suite(rig.index).build_scenario()
        omegas = fault_ratio_speeds_rad_s(sc, n_speeds)
        rho, change = raw_fault_ratios(sc, omegas)
        layout = rig_unbalances(sc)
        left_z = next(d.position_m for d in sc.nominal_config().discs if d.name == "left")
        total = sum(u.magnitude_kg_m for u in layout)
        left_me = sum(u.magnitude_kg_m for u in layout if abs(u.position_m - left_z) < 1e-9)
        rows.append({
            "suite": suite.name, "rig": rig.rig_seed, "fault_type": sc.fault_types[0],
            "left_disc_share": left_me / total if total > 0 else math.nan,
            "speed_min_hz": float(omegas[0] / (2 * np.pi)),
            "speed_max_hz": float(omegas[-1] / (2 * np.pi)),
            "n_points": int(rho.size), "ratio_median": float(np.median(rho)),
            "ratio_min": float(rho.min()), "ratio_max": float(rho.max()),
            "change_median": float(np.median(change)),
        })
    return rows
