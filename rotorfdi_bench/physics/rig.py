"""The paper's test rig (Wang, Wahrburg & Rinderknecht 2012, Section 2.1) as default rotor.

Flexible steel shaft (9 mm x 320 mm), two large discs mounted unsymmetrically,
an active bearing with two piezo stacks on the left (z = 0) and a passive
bearing on the right (z = 320 mm), displacement sensors in x/y pairs.

The disc sizes, disc positions and bearing stiffnesses in
:data:`PAPER_RIG_GEOMETRY` were calibrated by ``scripts/calibrate_rig.py`` so
that the model has the paper's non-rotating bending eigenfrequencies (39 Hz,
97 Hz) and forward-whirl critical speeds (47 Hz, 108 Hz); the README lists
them. Rerun the script to reproduce the numbers.

Sensor numbering follows the paper's Figure 5: sensors 1/2 (x/y) sit next to
the left disc and sensors 3/4 next to the right disc (the 4-sensor rig); the
8-sensor variant adds 5/6 between the left bearing and the left disc and 7/8
at the middle of the rotor, so sensor 1 sees the left disc and sensor 7 the
middle.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..utils.validation import (
    check_choice,
    check_fields,
    checked_field,
    nonnegative_field,
    positive_field,
)
from .fe import STEEL, Material
from .rotor import ActiveBearing, Bearing, Disc, RotorConfig, Sensor, ShaftSection

__all__ = [
    "RigGeometry",
    "PAPER_RIG_GEOMETRY",
    "SPEED_MAX_RAD_S",
    "paper_rig_config",
    "paper_rig",
    "SENSOR_COUNTS",
    "NOMINAL_MODAL_DOF",
    "TRUTH_MODAL_DOF",
]

#: Maximum motor speed of the rig, rad/s (250 W DC motor).
SPEED_MAX_RAD_S = 1000.0
#: Sensor layouts available.
SENSOR_COUNTS = (4, 8)
#: Modal DOF of the nominal model given to detector designers (16 states, as in the paper).
NOMINAL_MODAL_DOF = 8
#: Modal DOF of the default truth model used for simulation (32 states; highest mode ~4.6 kHz).
TRUTH_MODAL_DOF = 16


@dataclass(frozen=True)
class RigGeometry:
    """Calibratable parameters of the rig, SI units.

    Attributes
    ----------
    shaft_length_m, shaft_diameter_m : float
        320 mm x 9 mm in the paper.
    left_disc_position_m, right_disc_position_m : float
        Axial disc positions from the active (left) bearing.
    left_disc_diameter_m, right_disc_diameter_m, left_disc_width_m, right_disc_width_m : float
        Steel disc geometry; the bore equals the shaft diameter.
    active_bearing_stiffness_n_m : float
        Total stiffness per direction of the active bearing (stack + preload).
    stack_fraction : float
        Share of the active bearing stiffness that is the piezo stack (rest: preload spring).
    passive_bearing_stiffness_n_m : float
        Right bearing stiffness per direction.
    sensor_offset_m : float
        Distance of sensor planes 1/2 and 3/4 from their disc, towards mid-span.
    """

    shaft_length_m: float = positive_field("m", 0.32)
    shaft_diameter_m: float = positive_field("m", 0.009)
    left_disc_position_m: float = checked_field(0.0665, lo=0.0, hi_field="shaft_length_m",
                                                unit="m")
    right_disc_position_m: float = checked_field(0.283, lo=0.0, hi_field="shaft_length_m",
                                                 unit="m")
    left_disc_diameter_m: float = positive_field("m", 0.134)
    right_disc_diameter_m: float = positive_field("m", 0.133)
    left_disc_width_m: float = positive_field("m", 0.0197)
    right_disc_width_m: float = positive_field("m", 0.0185)
    active_bearing_stiffness_n_m: float = positive_field("N/m", 1.05e6)
    #: in (0, 1]: the stack stiffness must be > 0, the preload spring's >= 0
    stack_fraction: float = checked_field(0.8, lo=0.0, hi=1.0, lo_open=True)
    passive_bearing_stiffness_n_m: float = positive_field("N/m", 1.63e6)
    sensor_offset_m: float = nonnegative_field("m", 0.015)
    material: Material = STEEL

    def __post_init__(self) -> None:
        check_fields(self)

    def replace(self, **changes) -> "RigGeometry":
        return dataclasses.replace(self, **changes)


#: Calibrated geometry (see scripts/calibrate_rig.py and the README table).
PAPER_RIG_GEOMETRY = RigGeometry()


def _sensors(geom: RigGeometry, n_sensors: int) -> tuple[Sensor, ...]:
    check_choice("n_sensors", n_sensors, SENSOR_COUNTS)
    planes = [
        geom.left_disc_position_m + geom.sensor_offset_m,
        geom.right_disc_position_m - geom.sensor_offset_m,
    ]
    if n_sensors == 8:
        planes += [0.5 * geom.left_disc_position_m, 0.5 * geom.shaft_length_m]
    sensors = []
    for p, z in enumerate(planes):
        for d, direction in enumerate(("x", "y")):
            sensors.append(Sensor(f"s{2 * p + d + 1}", float(z), direction))
    return tuple(sensors)


def paper_rig_config(
    n_sensors: int = 4,
    geometry: RigGeometry = PAPER_RIG_GEOMETRY,
    modal_damping_ratio: float = 0.01,
    max_element_length_m: float = 0.01,
) -> RotorConfig:
    """:class:`RotorConfig` of the paper's rig with 4 or 8 displacement sensors."""
    g = geometry
    shaft = ShaftSection(g.shaft_length_m, g.shaft_diameter_m, 0.0, g.material)
    rho = g.material.density_kg_m3
    discs = (
        Disc.from_geometry(
            g.left_disc_position_m,
            g.left_disc_diameter_m,
            g.left_disc_width_m,
            g.shaft_diameter_m,
            rho,
            name="left",
        ),
        Disc.from_geometry(
            g.right_disc_position_m,
            g.right_disc_diameter_m,
            g.right_disc_width_m,
            g.shaft_diameter_m,
            rho,
            name="right",
        ),
    )
    k_act = g.active_bearing_stiffness_n_m
    active = ActiveBearing(
        0.0, g.stack_fraction * k_act, (1.0 - g.stack_fraction) * k_act, name="active_bearing"
    )
    passive = Bearing(
        g.shaft_length_m,
        g.passive_bearing_stiffness_n_m,
        g.passive_bearing_stiffness_n_m,
        name="passive_bearing",
    )
    return RotorConfig(
        sections=(shaft,),
        discs=discs,
        bearings=(passive,),
        active_bearings=(active,),
        sensors=_sensors(g, n_sensors),
        modal_damping_ratio=modal_damping_ratio,
        max_element_length_m=max_element_length_m,
        name=f"paper-rig-{n_sensors}sensor",
    )


def paper_rig(n_sensors: int = 4, **kwargs):
    """Assembled :class:`~rotorfdi_bench.physics.rotor.RotorModel` of the paper's rig."""
    return paper_rig_config(n_sensors, **kwargs).build()
