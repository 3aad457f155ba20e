"""Fault library: what can go wrong, in which unit, and how it enters the truth or the sensors.

Every fault has a name, a magnitude in the unit given below, a time course
(abrupt from the onset, or incipient: a linear ramp from 0 to the full
magnitude over ``ramp_s``) and type-specific parameters.

* ``disc_unbalance`` -- added point unbalance on a disc, relative to that
  disc's initial unbalance U_0: ``U_f = magnitude |U_0| e^{i(arg U_0 + angle)}``.
  Unit: relative to abs(U_0) (default 1.0). The paper's fault (magnitude 1,
  angle pi/2: same size, orthogonal) grows the disc's unbalance by
  sqrt(2) - 1 = 41 %.
* ``shaft_unbalance`` -- added point unbalance at an axial position. Unit: g mm (10.0).
* ``sensor_bias`` -- ``y_s + b``. Unit: m (2e-6).
* ``sensor_drift`` -- ``y_s + d (t - t_on)``. Unit: m/s (5e-6).
* ``sensor_gain`` -- ``(1 + g) y_s``. Unit: relative (0.1).
* ``sensor_frozen`` -- output held at its (noisy) value at the onset. Magnitude unused (1.0).
* ``sensor_noise`` -- extra white noise of std sigma. Unit: m (5e-7).
* ``bearing_stiffness`` -- stiffness loss of a bearing, ``k -> (1 - l) k``;
  changes the truth model A itself. Unit: relative loss in [0, 1) (0.2).
* ``crack`` -- breathing transverse crack (:mod:`rotorfdi_bench.sim.crack`). Unit: depth
  / shaft diameter in [0, 0.9] (0.3).
* ``misalignment`` -- misaligned flexible coupling (:mod:`rotorfdi_bench.sim.misalignment`).
  Unit: parallel offset in m, [0, 1e-2] (5e-5).
* ``rub`` -- rotor-stator rub (:mod:`rotorfdi_bench.sim.rub`). Unit: radial clearance in
  m, (0, 1e-2] (4e-5); a smaller clearance is the more severe rub.

The physics faults (:data:`PHYSICS_FAULTS`, table of parameters in
:mod:`rotorfdi_bench.sim.physics_faults`) act on the truth model through state- or
angle-dependent forces, simulated by the nonlinear branch of the episode assembly.

Unbalance and bearing faults change the truth dynamics (see
:mod:`rotorfdi_bench.sim.system`); sensor faults act on the sensed signal
before the measurement noise and the optional low-pass filter. For an
incipient fault the effect is scaled by the level r(t) = clip((t - t_on) /
ramp_s, 0, 1) (drift: the offset d (t - t_on) is scaled the same way; frozen
and noise faults ignore the ramp for freezing, noise std is scaled). An
incipient bearing fault changes A in a staircase of ``bearing_ramp_stages``
equal steps (default 20) over the ramp.

Isolation classes (where the fault is; the label an isolating detector reports):
:data:`ISOLATION_CLASSES` is the one list used by the fault library, the isolation
environment's action space, the runner and the isolation scoring.
:func:`isolation_class` maps a fault (type and parameters) to its class:

=====================  ======================================================
class                  faults
=====================  ======================================================
unbalance_left_disc    ``disc_unbalance`` with ``disc="left"``
unbalance_right_disc   ``disc_unbalance`` with ``disc="right"``
unbalance_shaft        ``shaft_unbalance`` (any axial position)
sensor_<i>             any sensor fault on sensor i (1-based, i <= 8); the sensor
                       fault type is the optional second level,
                       ``"sensor_3/sensor_bias"`` (:func:`isolation_label`)
bearing_active         ``bearing_stiffness`` with ``bearing="active"``
bearing_passive        ``bearing_stiffness`` with ``bearing="passive"`` (right)
crack_shaft            ``crack`` (breathing crack, any axial position)
misalignment_coupling  ``misalignment`` (the misaligned coupling)
rub_stator             ``rub`` (rotor-stator contact at the rub station)
=====================  ======================================================

The three physics-fault classes come last (appended after the 13 classes of issue 10, so
the action order of scenarios without them is unchanged). An isolator that has no
hypothesis for them can only report another class: scored as a wrong isolation (see
docs/SCORING.md, "Isolation").

A new fault type adds its rule to ``_ISOLATION_RULES`` (and, for a new location, its
class to :data:`ISOLATION_CLASSES`); a fault type without a rule is refused by
:func:`isolation_class` with a message naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..physics.rotor import Unbalance
from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_choice, check_int, check_nonnegative, check_range
from .physics_faults import (
    PHYSICS_FAULT_MAGNITUDES,
    PHYSICS_FAULT_UNITS,
    check_physics_magnitude,
)

__all__ = [
    "FAULT_TYPES",
    "UNBALANCE_FAULTS",
    "SENSOR_FAULTS",
    "MODEL_FAULTS",
    "PHYSICS_FAULTS",
    "DEFAULT_MAGNITUDES",
    "FAULT_UNITS",
    "Fault",
    "check_fault_type",
    "disc_fault_unbalance",
    "fault_unbalance_input",
    "bearing_stiffness_change",
    "apply_sensor_fault",
    "MAX_SENSORS",
    "ISOLATION_CLASSES",
    "isolation_class",
    "isolation_label",
    "top_level_class",
    "scenario_isolation_classes",
]

UNBALANCE_FAULTS = ("disc_unbalance", "shaft_unbalance")
SENSOR_FAULTS = ("sensor_bias", "sensor_drift", "sensor_gain", "sensor_frozen", "sensor_noise")
MODEL_FAULTS = ("bearing_stiffness",)
#: Fault physics of the truth model (units, defaults and forces in
#: :mod:`rotorfdi_bench.sim.physics_faults`): state- or angle-dependent forces, simulated
#: by the episode assembly's nonlinear branch
#: (:func:`rotorfdi_bench.sim.nonlinear.simulate_deviation`).
PHYSICS_FAULTS = ("crack", "misalignment", "rub")
#: All fault names (the physics faults last, added after the isolation env's v1 order).
FAULT_TYPES = UNBALANCE_FAULTS + SENSOR_FAULTS + MODEL_FAULTS + PHYSICS_FAULTS

DEFAULT_MAGNITUDES = {
    "disc_unbalance": 1.0,
    "shaft_unbalance": 10.0,
    "sensor_bias": 2e-6,
    "sensor_drift": 5e-6,
    "sensor_gain": 0.1,
    "sensor_frozen": 1.0,
    "sensor_noise": 5e-7,
    "bearing_stiffness": 0.2,
    **PHYSICS_FAULT_MAGNITUDES,
}
FAULT_UNITS = {
    "disc_unbalance": "relative to the disc's initial unbalance",
    "shaft_unbalance": "g mm",
    "sensor_bias": "m",
    "sensor_drift": "m/s",
    "sensor_gain": "relative gain change",
    "sensor_frozen": "unused",
    "sensor_noise": "m (std of the added noise)",
    "bearing_stiffness": "relative stiffness loss",
    **PHYSICS_FAULT_UNITS,
}


def check_fault_type(name: str, what: str = "fault_type", allow_none: bool = True) -> str:
    """``name`` if it is a fault type (or ``"none"`` when ``allow_none``); ``what`` names it."""
    return check_choice(what, name, (("none",) if allow_none else ()) + FAULT_TYPES)


@dataclass(frozen=True)
class Fault:
    """One drawn fault of an episode.

    Attributes
    ----------
    fault_type : str
        A name of :data:`FAULT_TYPES` or ``"none"``.
    onset_s : float
        Onset (s from the episode start), quantised to the sample grid; NaN if none.
    magnitude : float
        In the unit of :data:`FAULT_UNITS` (>= 0).
    ramp_s : float
        0 for an abrupt fault, else the ramp duration (s).
    params : dict
        ``disc`` and ``angle_rad`` (disc_unbalance), ``position_m`` and
        ``angle_rad`` (shaft_unbalance), ``sensor`` index (sensor faults),
        ``bearing`` (``"active"`` or ``"passive"``, bearing_stiffness).
    """

    fault_type: str = "none"
    onset_s: float = float("nan")
    magnitude: float = 0.0
    ramp_s: float = 0.0
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_fault_type(self.fault_type)
        if self.fault_type != "none":
            unit = f"({FAULT_UNITS[self.fault_type]})"
            if self.fault_type in PHYSICS_FAULTS:
                check_physics_magnitude(self.fault_type, self.magnitude,
                                        f"magnitude of {self.fault_type}")
            else:
                hi = 1.0 if self.fault_type == "bearing_stiffness" else None  # a loss < 100 %
                check_range(f"magnitude of {self.fault_type}", self.magnitude, 0.0, hi,
                            hi_open=True, unit=unit)
            check_nonnegative("onset_s", self.onset_s, "s")
            check_nonnegative("ramp_s", self.ramp_s, "s")

    @property
    def is_faulty(self) -> bool:
        return self.fault_type != "none"

    def as_dict(self) -> dict:
        return {
            "fault_type": self.fault_type,
            "onset_s": self.onset_s,
            "magnitude": self.magnitude,
            "ramp_s": self.ramp_s,
            "params": dict(self.params),
        }


def disc_fault_unbalance(
    initial: list[Unbalance],
    disc_position_m: float,
    magnitude: float,
    angle_rad: float,
    tol_m: float = 1e-9,
) -> Unbalance:
    """Added unbalance on a disc relative to the disc's initial unbalance.

    ``U_0`` = sum of the complex initial unbalances at the disc position,
    ``U_f = magnitude * U_0 * exp(i angle)`` (kg m). With magnitude 1 and
    angle pi/2 the disc's resulting unbalance abs(U_0 + U_f) = sqrt(2) abs(U_0).
    """
    U0 = sum(
        (u.complex_kg_m for u in initial if abs(u.position_m - disc_position_m) <= tol_m),
        0.0 + 0.0j,
    )
    if abs(U0) == 0.0:
        raise ValueError(
            f"disc at {disc_position_m} m has no initial unbalance; a relative disc_unbalance "
            "fault needs one (use shaft_unbalance with an absolute size instead)"
        )
    Uf = magnitude * U0 * np.exp(1j * angle_rad)
    return Unbalance(float(disc_position_m), float(abs(Uf)), float(np.angle(Uf)))


def fault_unbalance_input(
    model: RotorStateSpace, fault: Fault, initial: list[Unbalance]
) -> np.ndarray:
    """(n, 2) input E_F of an unbalance fault (driven by r(t) w(t)) for ``model``."""
    if fault.fault_type == "disc_unbalance":
        disc = model.rotor.disc(fault.params.get("disc", "left"))
        ub = disc_fault_unbalance(
            initial, disc.position_m, fault.magnitude, fault.params.get("angle_rad", math.pi / 2)
        )
    elif fault.fault_type == "shaft_unbalance":
        ub = Unbalance(
            float(fault.params["position_m"]),
            fault.magnitude * 1e-6,
            float(fault.params.get("angle_rad", 0.0)),
        )
    else:
        check_choice("fault_type", fault.fault_type, UNBALANCE_FAULTS)
    return model.unbalance_input([ub])


def bearing_stiffness_change(model: RotorStateSpace, bearing: str, loss: float) -> np.ndarray:
    """(n, n) change Delta A of the system matrix for a relative stiffness ``loss`` of a bearing.

    ``bearing`` is ``"active"`` (left, stack + preload) or ``"passive"`` (right).
    The FE stiffness change ``Delta K = -loss k P P^T`` (P the unit-force
    locator of the bearing node) is mapped into the model's coordinates:
    ``Delta A = [[0, 0], [-F Delta K Psi, 0]]`` with F = force_map and Psi =
    position_basis (for a modal model the projection on the retained modes).
    """
    cfg = model.rotor.config
    if bearing == "active":
        if not cfg.active_bearings:
            raise ValueError("fault bearing 'active': the rotor has no active bearing")
        brg = cfg.active_bearings[0]
        k = np.eye(2) * brg.stiffness_n_m
        z = brg.position_m
    elif bearing == "passive":
        if not cfg.bearings:
            raise ValueError("fault bearing 'passive': the rotor has no passive bearing")
        brg = cfg.bearings[0]
        k = brg.stiffness
        z = brg.position_m
    else:
        check_choice("fault bearing", bearing, ("active", "passive"))
    check_range("bearing stiffness loss", loss, 0.0, 1.0, hi_open=True)
    P = model.rotor.point_force_matrix(z)
    dK = -loss * P @ k @ P.T
    half = model.n_states // 2
    dA = np.zeros((model.n_states, model.n_states))
    dA[half:, :half] = -model.force_map @ dK @ model.position_basis
    return dA


def apply_sensor_fault(
    y: np.ndarray, fault: Fault, sample_rate_hz: float, rng: np.random.Generator
) -> np.ndarray:
    """Return a copy of sensed signals ``y`` (n, n_y), m, with a sensor fault applied.

    The fault acts on column ``fault.params["sensor"]`` from sample
    ``round(onset_s * fs)`` on, scaled by the ramp level (see the module docstring).
    ``rng`` draws the extra noise of ``sensor_noise`` (always the same number
    of draws, so other components are unaffected).
    """
    check_choice("fault_type", fault.fault_type, SENSOR_FAULTS)
    y = np.array(y, dtype=float, copy=True)
    n = y.shape[0]
    j = check_int("fault sensor", fault.params.get("sensor", 0), 0, y.shape[1] - 1)
    k0 = int(round(fault.onset_s * sample_rate_hz))
    t = np.arange(n) / sample_rate_hz
    t_on = k0 / sample_rate_hz
    if fault.ramp_s > 0:
        r = np.clip((t - t_on) / fault.ramp_s, 0.0, 1.0)
    else:
        r = (np.arange(n) >= k0).astype(float)
    extra = rng.standard_normal(n)
    if k0 >= n:
        return y
    col = y[:, j]
    m = fault.magnitude
    if fault.fault_type == "sensor_bias":
        col = col + r * m
    elif fault.fault_type == "sensor_drift":
        col = col + r * m * np.maximum(t - t_on, 0.0)
    elif fault.fault_type == "sensor_gain":
        col = col * (1.0 + r * m)
    elif fault.fault_type == "sensor_frozen":
        col = col.copy()
        col[k0:] = col[k0]
    elif fault.fault_type == "sensor_noise":
        col = col + r * m * extra
    y[:, j] = col
    return y


# -- isolation classes ----------------------------------------------------------------------
#: Largest sensor count of a rig (sensor classes ``sensor_1`` .. ``sensor_8``).
MAX_SENSORS = 8
#: Location-level isolation classes, in action order of ``RotorFDIIsolation-v0``
#: (action i + 1 <-> the i-th class of the scenario's classes, see
#: :func:`scenario_isolation_classes`).
ISOLATION_CLASSES = (
    "unbalance_left_disc",
    "unbalance_right_disc",
    "unbalance_shaft",
    *(f"sensor_{i}" for i in range(1, MAX_SENSORS + 1)),
    "bearing_active",
    "bearing_passive",
    "crack_shaft",
    "misalignment_coupling",
    "rub_stator",
)


def _sensor_class(params: dict) -> str:
    j = check_int("fault sensor", params.get("sensor", 0), 0, MAX_SENSORS - 1)
    return f"sensor_{j + 1}"


def _disc_class(params: dict) -> str:
    disc = check_choice("fault disc", params.get("disc", "left"), ("left", "right"))
    return f"unbalance_{disc}_disc"


def _bearing_class(params: dict) -> str:
    return "bearing_" + check_choice("fault bearing", params.get("bearing", "active"),
                                     ("active", "passive"))


#: fault type -> rule giving the class from the fault's parameters (defaults as in
#: :func:`fault_unbalance_input`, :func:`apply_sensor_fault`, the scenario's fault draw).
_ISOLATION_RULES = {
    "disc_unbalance": _disc_class,
    "shaft_unbalance": lambda params: "unbalance_shaft",
    **{name: _sensor_class for name in SENSOR_FAULTS},
    "bearing_stiffness": _bearing_class,
    "crack": lambda params: "crack_shaft",
    "misalignment": lambda params: "misalignment_coupling",
    "rub": lambda params: "rub_stator",
}


def isolation_class(fault_type: str, params: dict | None = None) -> str:
    """Isolation class (a name of :data:`ISOLATION_CLASSES`) of a fault; ``"none"`` if healthy.

    Parameters
    ----------
    fault_type : str
        A fault type of :data:`FAULT_TYPES` or ``"none"``.
    params : dict, optional
        The fault's parameters (``disc``, ``sensor`` (0-based), ``bearing``), as in
        :attr:`Fault.params` and the ground truth of a recording.
    """
    if fault_type == "none":
        return "none"
    rule = _ISOLATION_RULES.get(fault_type)
    if rule is None:
        raise ValueError(f"fault type {fault_type!r} has no isolation class; known: "
                         f"{sorted(_ISOLATION_RULES)}")
    return rule(dict(params or {}))


def isolation_label(fault_type: str, params: dict | None = None) -> str:
    """Class with the optional second level: ``"sensor_3/sensor_bias"`` for a sensor
    fault, else the class itself (see :func:`top_level_class`)."""
    cls = isolation_class(fault_type, params)
    return f"{cls}/{fault_type}" if fault_type in SENSOR_FAULTS else cls


def top_level_class(label: str) -> str:
    """The location-level class of a label (the part before ``/``); a ValueError for a
    label whose class is not in :data:`ISOLATION_CLASSES` (or ``"none"``)."""
    cls = str(label).split("/", 1)[0]
    return check_choice("isolation class", cls, ("none",) + ISOLATION_CLASSES)


def scenario_isolation_classes(fault_types, n_sensors: int) -> tuple[str, ...]:
    """The classes a scenario can produce, in :data:`ISOLATION_CLASSES` order.

    Every class of its fault types (both discs for ``disc_unbalance``, both bearings for
    ``bearing_stiffness``, ``sensor_1`` .. ``sensor_<n_sensors>`` for a sensor fault),
    whatever a fixed disc, bearing or sensor parameter of the scenario.
    """
    n_sensors = check_int("n_sensors", n_sensors, 1, MAX_SENSORS)
    reachable = set()
    for name in fault_types:
        check_fault_type(name, "fault_types entry", allow_none=False)
        if name in SENSOR_FAULTS:
            reachable.update(f"sensor_{i}" for i in range(1, n_sensors + 1))
        elif name == "disc_unbalance":
            reachable.update(("unbalance_left_disc", "unbalance_right_disc"))
        elif name == "bearing_stiffness":
            reachable.update(("bearing_active", "bearing_passive"))
        else:
            reachable.add(isolation_class(name, {}))
    return tuple(c for c in ISOLATION_CLASSES if c in reachable)
