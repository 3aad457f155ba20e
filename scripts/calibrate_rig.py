"""Calibrate the paper rig's free parameters to the published frequencies.

Targets (PAPER_NOTES section 1): non-rotating 1st/2nd bending eigenfrequencies
39 Hz and 97 Hz, forward-whirl critical speeds 47 Hz and 108 Hz.
Free parameters: disc positions, diameters and widths, and the two bearing
stiffnesses, within the feasible ranges of PAPER_NOTES (discs 0.10-0.15 m
diameter, 1-2.5 cm wide, one near each bearing; bearings 10^5.5-10^6.5 N/m).
A weak pull towards the middle of those ranges picks one solution among the
many that fit.

Usage::

    python scripts/calibrate_rig.py            # prints the fitted RigGeometry and the errors

The result is pasted into ``rotorfdi_bench/rig.py`` (PAPER_RIG_GEOMETRY) and the README.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from scipy.optimize import least_squares

from rotorfdi_bench.physics.campbell import critical_speeds
from rotorfdi_bench.physics.rig import RigGeometry, paper_rig_config

TARGETS_HZ = {"f1": 39.0, "f2": 97.0, "crit1": 47.0, "crit2": 108.0}
# name, lower, upper, nominal (x is scaled to [0, 1] within the bounds)
PARAMS = [
    ("left_disc_position_m", 0.03, 0.12, 0.07),
    ("right_disc_position_m", 0.20, 0.29, 0.25),
    ("left_disc_diameter_m", 0.10, 0.15, 0.125),
    ("right_disc_diameter_m", 0.10, 0.15, 0.125),
    ("left_disc_width_m", 0.010, 0.025, 0.018),
    ("right_disc_width_m", 0.010, 0.025, 0.018),
    ("log10_active", 5.5, 6.5, 6.0),
    ("log10_passive", 5.5, 6.5, 6.0),
]


def geometry_from(x: np.ndarray) -> RigGeometry:
    values = {}
    for (name, lo, hi, _), xi in zip(PARAMS, x, strict=True):
        values[name] = lo + (hi - lo) * float(xi)
    k_act = 10 ** values.pop("log10_active")
    k_pas = 10 ** values.pop("log10_passive")
    return RigGeometry(
        active_bearing_stiffness_n_m=k_act, passive_bearing_stiffness_n_m=k_pas, **values
    )


def rig_frequencies_hz(geom: RigGeometry) -> dict[str, float]:
    rotor = paper_rig_config(4, geometry=geom).build()
    f = rotor.natural_frequencies_hz()
    distinct = f[::2]  # x/y pairs are degenerate for the isotropic rig
    crit = critical_speeds(rotor, 2000.0) / (2 * np.pi)
    crit = np.concatenate([crit, [np.nan, np.nan]])
    return {"f1": distinct[0], "f2": distinct[1], "crit1": crit[0], "crit2": crit[1]}


def residuals(x: np.ndarray) -> np.ndarray:
    freqs = rig_frequencies_hz(geometry_from(x))
    r = [(freqs[k] - v) / v if np.isfinite(freqs[k]) else 1.0 for k, v in TARGETS_HZ.items()]
    nominal = np.array([(nom - lo) / (hi - lo) for _, lo, hi, nom in PARAMS])
    return np.concatenate([np.array(r) * 100.0, 0.02 * (x - nominal)])


def main() -> int:
    x0 = np.array([(nom - lo) / (hi - lo) for _, lo, hi, nom in PARAMS])
    sol = least_squares(residuals, x0, bounds=(0.0, 1.0), diff_step=1e-4, xtol=1e-12)
    geom = geometry_from(sol.x)
    freqs = rig_frequencies_hz(geom)
    out = {
        "geometry": {
            k: round(v, 6) if isinstance(v, float) else v
            for k, v in geom.__dict__.items()
            if k != "material"
        },
        "frequencies_hz": {k: round(v, 3) for k, v in freqs.items()},
        "targets_hz": TARGETS_HZ,
        "success": bool(sol.success),
    }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
