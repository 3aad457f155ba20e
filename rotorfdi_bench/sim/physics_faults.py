"""The fault-physics entries of the fault library: crack, misalignment, rub.

Names (:data:`~rotorfdi_bench.sim.faults.PHYSICS_FAULTS`), magnitude units and defaults,
and :func:`physics_fault_force`, which turns ``(fault_type, magnitude, params, onset_s,
ramp_s)`` into the state-space force of :mod:`rotorfdi_bench.sim.crack`,
:mod:`rotorfdi_bench.sim.misalignment` or :mod:`rotorfdi_bench.sim.rub` for
:func:`~rotorfdi_bench.sim.nonlinear.simulate_forced`. The time course is that of every
fault of the library: nothing before the onset, then abrupt (``ramp_s = 0``) or incipient
(level ``r(t) = clip((t - onset_s) / ramp_s, 0, 1)``): the crack grows in depth from 0,
the misalignment grows linearly, the rub's clearance closes from twice its value (no
contact at all before the onset).

=============  ===================================  =======  ======================================
fault          magnitude (unit)                     default  parameters (defaults)
=============  ===================================  =======  ======================================
crack          depth / shaft diameter, [0, 0.9]     0.3      position_m (required), angle_rad (0)
misalignment   parallel offset delta in m           5e-5     position_m (required), alpha_rad (0),
                                                             psi_rad, stiffness_n_m,
                                                             angular_stiffness_n_m_rad, eps1, eps2
rub            radial clearance in m, (0, 1e-2]     4e-5     position_m (required), the other
                                                             fields of RotorStatorRub
=============  ===================================  =======  ======================================
"""

from __future__ import annotations

import dataclasses

from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_nonnegative, check_range
from .crack import BreathingCrack, CrackForce
from .misalignment import CouplingMisalignment, MisalignmentForce
from .rub import RotorStatorRub, RubForce

__all__ = ["PHYSICS_FAULT_UNITS", "PHYSICS_FAULT_MAGNITUDES", "PHYSICS_MAGNITUDE_RANGES",
           "check_physics_magnitude", "physics_fault_params", "fault_level",
           "physics_fault_force"]

PHYSICS_FAULT_UNITS = {
    "crack": "crack depth / shaft diameter",
    "misalignment": "m (parallel offset)",
    "rub": "m (radial clearance)",
}
PHYSICS_FAULT_MAGNITUDES = {"crack": 0.3, "misalignment": 5e-5, "rub": 4e-5}
#: Allowed magnitude ranges ``(lo, hi, lo_open)`` (those of the dataclass fields they set).
PHYSICS_MAGNITUDE_RANGES = {"crack": (0.0, 0.9, False), "misalignment": (0.0, 1e-2, False),
                            "rub": (0.0, 1e-2, True)}
_MAGNITUDE_UNIT = {"crack": "", "misalignment": "m", "rub": "m"}

# the dataclass field that the magnitude sets, per fault type
_MAGNITUDE_FIELD = {"crack": "depth_ratio", "misalignment": "delta_m", "rub": "clearance_m"}
_CLASSES = {"crack": (BreathingCrack, CrackForce),
            "misalignment": (CouplingMisalignment, MisalignmentForce),
            "rub": (RotorStatorRub, RubForce)}


def check_physics_magnitude(fault_type: str, magnitude: float, name: str = "magnitude") -> float:
    """``magnitude`` if it lies in the fault's range (:data:`PHYSICS_MAGNITUDE_RANGES`),
    else a ValueError naming ``name``, the value and the range."""
    lo, hi, lo_open = PHYSICS_MAGNITUDE_RANGES[fault_type]
    return check_range(name, magnitude, lo, hi, lo_open=lo_open, unit=_MAGNITUDE_UNIT[fault_type])


def physics_fault_params(fault_type: str, params: dict) -> dict:
    """The entries of a drawn fault's ``params`` that are fields of the fault's dataclass
    (the draw also records ``unit`` and ``ramp_s``, which are not)."""
    spec_cls = _CLASSES[fault_type][0]
    allowed = {f.name for f in dataclasses.fields(spec_cls)} - {_MAGNITUDE_FIELD[fault_type]}
    return {k: v for k, v in params.items() if k in allowed}


def fault_level(onset_s: float, ramp_s: float = 0.0):
    """``t -> r(t)``: 0 before ``onset_s`` (s), then 1 (abrupt) or a ramp over ``ramp_s``."""
    onset = check_nonnegative("onset_s", onset_s, "s")
    ramp = check_nonnegative("ramp_s", ramp_s, "s")
    if ramp == 0.0:
        return lambda t: 1.0 if t >= onset else 0.0
    return lambda t: min(max((t - onset) / ramp, 0.0), 1.0)


def physics_fault_force(model: RotorStateSpace, fault_type: str, magnitude: float,
                        params: dict, onset_s: float = 0.0, ramp_s: float = 0.0):
    """State-space force of a physics fault (see the module table) on ``model``.

    ``params`` holds the fault's fields (``position_m`` required); unknown keys and bad
    values are ValueErrors naming them.
    """
    if fault_type not in _CLASSES:
        raise ValueError(f"fault_type must be one of {sorted(_CLASSES)}, got {fault_type!r}")
    spec_cls, force_cls = _CLASSES[fault_type]
    params = dict(params)
    if "position_m" not in params:
        raise ValueError(f"{fault_type}: params must give position_m (m)")
    allowed = {f.name for f in dataclasses.fields(spec_cls)} - {_MAGNITUDE_FIELD[fault_type]}
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ValueError(f"{fault_type}: unknown parameter(s) {unknown}; allowed: "
                         f"{sorted(allowed)}")
    spec = spec_cls(**{_MAGNITUDE_FIELD[fault_type]: float(magnitude)}, **params)
    if fault_type == "rub":  # no stator contact at all before the onset
        return force_cls(model, spec, fault_level(onset_s, ramp_s), active_from_s=onset_s)
    return force_cls(model, spec, fault_level(onset_s, ramp_s))
