"""Rotor components: shaft sections, discs, bearings, active bearings, sensors, unbalances.

Plain, hashable, validated dataclasses in SI units; a
:class:`~rotorfdi_bench.physics.rotor.RotorConfig` combines them into a rotor and
:meth:`~rotorfdi_bench.physics.rotor.RotorConfig.build` assembles its FE model
(:mod:`rotorfdi_bench.physics.rotor`, which also exports these classes).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..utils.validation import (
    check_fields,
    check_finite,
    check_nonnegative,
    check_positive,
    check_range,
    checked_field,
    nonnegative_field,
    positive_field,
)
from .fe import STEEL, Material

__all__ = [
    "ShaftLayer",
    "ShaftSection",
    "Disc",
    "Bearing",
    "Seal",
    "ActiveBearing",
    "Sensor",
    "Unbalance",
    "DIRECTIONS",
]

#: Allowed sensor / actuator directions.
DIRECTIONS = ("x", "y")


@dataclass(frozen=True)
class ShaftLayer:
    """An extra coaxial tube on a shaft section (a sleeve, a shrink-fitted hub).

    It spans its section's length and adds its own Timoshenko element matrices (own
    shear parameter and material) to every element of the section, as stacked shaft
    elements on the same nodes do in ROSS. A layer of a very soft material adds mass and
    rotary inertia only.

    Parameters
    ----------
    outer_diameter_m : float
        Outer diameter in m, > 0.
    inner_diameter_m : float
        Bore in m, in [0, outer_diameter_m).
    material : Material
        Layer material.
    """

    outer_diameter_m: float = positive_field("m")
    inner_diameter_m: float = checked_field(0.0, lo=0.0, hi_field="outer_diameter_m",
                                            hi_open=True, unit="m")
    material: Material = STEEL

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ShaftSection:
    """A uniform piece of shaft.

    Parameters
    ----------
    length_m : float
        Axial length in m, > 0.
    outer_diameter_m : float
        Outer diameter in m, > 0.
    inner_diameter_m : float
        Bore in m, in [0, outer_diameter_m).
    material : Material
        Shaft material.
    n_elements : int
        Minimum number of Timoshenko elements for this section (>= 1); the
        mesher may split further at component positions or to respect
        ``RotorConfig.max_element_length_m``.
    layers : tuple of ShaftLayer
        Extra coaxial tubes over the whole section (default none).
    """

    length_m: float = positive_field("m")
    outer_diameter_m: float = positive_field("m")
    inner_diameter_m: float = checked_field(0.0, lo=0.0, hi_field="outer_diameter_m",
                                            hi_open=True, unit="m")
    material: Material = STEEL
    n_elements: int = checked_field(1, lo=1, integer=True)
    layers: tuple[ShaftLayer, ...] = ()

    def __post_init__(self) -> None:
        check_fields(self)
        object.__setattr__(self, "layers", tuple(self.layers))
        for layer in self.layers:
            if not isinstance(layer, ShaftLayer):
                raise ValueError(f"ShaftSection.layers must hold ShaftLayer objects, got {layer!r}")


@dataclass(frozen=True)
class Disc:
    """Rigid disc at an axial position.

    Parameters
    ----------
    position_m : float
        Axial position from the left shaft end, in m.
    mass_kg : float
        Mass in kg, > 0.
    polar_inertia_kg_m2 : float
        Polar moment of inertia I_p about the spin axis, kg m^2, >= 0.
    diametral_inertia_kg_m2 : float
        Diametral (transverse) moment of inertia I_d, kg m^2, >= 0.
    name : str
        Label, e.g. ``"left"``.
    """

    position_m: float = nonnegative_field("m")
    mass_kg: float = positive_field("kg")
    polar_inertia_kg_m2: float = nonnegative_field("kg m^2")
    diametral_inertia_kg_m2: float = nonnegative_field("kg m^2")
    name: str = "disc"

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_geometry(
        cls,
        position_m: float,
        outer_diameter_m: float,
        width_m: float,
        bore_diameter_m: float = 0.0,
        density_kg_m3: float = STEEL.density_kg_m3,
        name: str = "disc",
    ) -> "Disc":
        """Disc from an annular cylinder of the given size (m) and density (kg/m^3).

        ``m = rho pi/4 (D^2 - d^2) w``, ``I_p = m (R^2 + r^2) / 2``,
        ``I_d = I_p / 2 + m w^2 / 12``.
        """
        check_positive("outer_diameter_m", outer_diameter_m, "m")
        check_positive("width_m", width_m, "m")
        check_positive("density_kg_m3", density_kg_m3, "kg/m^3")
        check_range("bore_diameter_m", bore_diameter_m, 0.0, outer_diameter_m, hi_open=True,
                    unit="m", hi_name="outer_diameter_m")
        mass = density_kg_m3 * np.pi / 4.0 * (outer_diameter_m**2 - bore_diameter_m**2) * width_m
        r2 = (outer_diameter_m / 2.0) ** 2 + (bore_diameter_m / 2.0) ** 2
        polar = mass * r2 / 2.0
        diametral = polar / 2.0 + mass * width_m**2 / 12.0
        return cls(float(position_m), float(mass), float(polar), float(diametral), name)

    def scaled(self, factor: float) -> "Disc":
        """Copy with mass and inertias multiplied by ``factor`` (> 0)."""
        check_positive("factor", factor, "")
        return dataclasses.replace(
            self,
            mass_kg=self.mass_kg * factor,
            polar_inertia_kg_m2=self.polar_inertia_kg_m2 * factor,
            diametral_inertia_kg_m2=self.diametral_inertia_kg_m2 * factor,
        )


@dataclass(frozen=True)
class Bearing:
    """Linear bearing: stiffness (N/m) and damping (N s/m) in x and y, with cross terms.

    The bearing force on the shaft is ``-[[kxx, kxy], [kyx, kyy]] [x, y]`` (and the
    same with c for velocities). An optional lumped ``mass_kg`` adds the moving
    bearing parts (inner ring, sleeve) to the shaft node.
    """

    position_m: float = nonnegative_field("m")
    kxx: float = positive_field("N/m")
    kyy: float = positive_field("N/m")
    kxy: float = checked_field(0.0)  # cross terms: any finite number
    kyx: float = checked_field(0.0)
    cxx: float = nonnegative_field("N s/m", 0.0)
    cyy: float = nonnegative_field("N s/m", 0.0)
    cxy: float = checked_field(0.0)
    cyx: float = checked_field(0.0)
    mass_kg: float = nonnegative_field("kg", 0.0)
    name: str = "bearing"

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def stiffness(self) -> np.ndarray:
        """2x2 stiffness matrix in N/m."""
        return np.array([[self.kxx, self.kxy], [self.kyx, self.kyy]], dtype=float)

    @property
    def damping(self) -> np.ndarray:
        """2x2 damping matrix in N s/m."""
        return np.array([[self.cxx, self.cxy], [self.cyx, self.cyy]], dtype=float)


@dataclass(frozen=True)
class Seal(Bearing):
    """Annular seal (or another fluid-film element) acting on the shaft like a bearing.

    The same 2x2 stiffness (N/m) and damping (N s/m) as :class:`Bearing`, but the direct
    coefficients may have either sign: seals can have negative direct stiffness, and a
    seal need not carry the rotor (the bearings do). All coefficients must be finite.
    """

    name: str = "seal"

    def __post_init__(self) -> None:  # replaces the field ranges inherited from Bearing
        check_nonnegative("Seal.position_m", self.position_m, "m")
        for attr in ("kxx", "kyy", "kxy", "kyx", "cxx", "cyy", "cxy", "cyx"):
            check_finite(f"Seal.{attr}", getattr(self, attr))
        check_nonnegative("Seal.mass_kg", self.mass_kg, "kg")


@dataclass(frozen=True)
class ActiveBearing:
    """Bearing actuated by two orthogonal piezoelectric stacks (x and y).

    Each direction has a piezo stack of stiffness ``stack_stiffness_n_m`` that
    pushes the bearing against a preload spring of ``preload_stiffness_n_m``
    (the stack works in compression only, the spring keeps it loaded). Both
    act in parallel on the bearing, so the bearing stiffness per direction is
    ``k = k_stack + k_preload``.

    A voltage u (V) makes the stack expand freely by ``u / max_voltage_v *
    free_stroke_m``; held by the shaft this is a blocked force
    ``k_stack * free_stroke_m / max_voltage_v * u`` (N) on the bearing node.
    The default ``max_voltage_v`` = 150 V is the usual rating of low-voltage
    multilayer stacks; with the rig's 60 um free stroke this is 0.4 um/V.
    """

    position_m: float = nonnegative_field("m")
    stack_stiffness_n_m: float = positive_field("N/m")
    preload_stiffness_n_m: float = nonnegative_field("N/m")
    damping_n_s_m: float = nonnegative_field("N s/m", 0.0)
    free_stroke_m: float = positive_field("m", 60e-6)
    max_voltage_v: float = positive_field("V", 150.0)
    mass_kg: float = nonnegative_field("kg", 0.0)
    name: str = "active_bearing"

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def stiffness_n_m(self) -> float:
        """Bearing stiffness per direction, N/m."""
        return self.stack_stiffness_n_m + self.preload_stiffness_n_m

    @property
    def force_per_volt(self) -> float:
        """Blocked actuator force per volt, N/V."""
        return self.stack_stiffness_n_m * self.free_stroke_m / self.max_voltage_v

    def as_bearing(self) -> Bearing:
        k = self.stiffness_n_m
        c = self.damping_n_s_m
        return Bearing(self.position_m, k, k, cxx=c, cyy=c, mass_kg=self.mass_kg, name=self.name)


@dataclass(frozen=True)
class Sensor:
    """Displacement sensor measuring x or y (m) at an axial position (m)."""

    name: str
    position_m: float = nonnegative_field("m")
    direction: str = checked_field(choices=DIRECTIONS)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Unbalance:
    """Point unbalance: ``magnitude_kg_m`` = m*e (kg m), angle (rad) relative to the rotor key.

    A mass m at radius e and angle beta rotating with angle phi(t) exerts on the shaft

    .. math::

        F_x = m e (\\dot\\phi^2 \\cos(\\phi+\\beta) + \\ddot\\phi \\sin(\\phi+\\beta)), \\quad
        F_y = m e (\\dot\\phi^2 \\sin(\\phi+\\beta) - \\ddot\\phi \\cos(\\phi+\\beta)).
    """

    position_m: float = nonnegative_field("m")
    magnitude_kg_m: float = nonnegative_field("kg m")
    angle_rad: float = checked_field(0.0, unit="rad")

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def complex_kg_m(self) -> complex:
        """m e exp(i beta) in kg m."""
        return complex(self.magnitude_kg_m * np.exp(1j * self.angle_rad))
