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
    check_choice,
    check_finite,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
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

    outer_diameter_m: float
    inner_diameter_m: float = 0.0
    material: Material = STEEL

    def __post_init__(self) -> None:
        check_positive("ShaftLayer.outer_diameter_m", self.outer_diameter_m, "m")
        check_range("ShaftLayer.inner_diameter_m", self.inner_diameter_m, 0.0,
                    self.outer_diameter_m, hi_open=True, unit="m", hi_name="outer_diameter_m")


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

    length_m: float
    outer_diameter_m: float
    inner_diameter_m: float = 0.0
    material: Material = STEEL
    n_elements: int = 1
    layers: tuple[ShaftLayer, ...] = ()

    def __post_init__(self) -> None:
        check_positive("ShaftSection.length_m", self.length_m, "m")
        check_positive("ShaftSection.outer_diameter_m", self.outer_diameter_m, "m")
        check_range("ShaftSection.inner_diameter_m", self.inner_diameter_m, 0.0,
                    self.outer_diameter_m, hi_open=True, unit="m", hi_name="outer_diameter_m")
        check_int("ShaftSection.n_elements", self.n_elements, 1)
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

    position_m: float
    mass_kg: float
    polar_inertia_kg_m2: float
    diametral_inertia_kg_m2: float
    name: str = "disc"

    def __post_init__(self) -> None:
        check_nonnegative("Disc.position_m", self.position_m, "m")
        check_positive("Disc.mass_kg", self.mass_kg, "kg")
        check_nonnegative("Disc.polar_inertia_kg_m2", self.polar_inertia_kg_m2, "kg m^2")
        check_nonnegative("Disc.diametral_inertia_kg_m2", self.diametral_inertia_kg_m2, "kg m^2")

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

    position_m: float
    kxx: float
    kyy: float
    kxy: float = 0.0
    kyx: float = 0.0
    cxx: float = 0.0
    cyy: float = 0.0
    cxy: float = 0.0
    cyx: float = 0.0
    mass_kg: float = 0.0
    name: str = "bearing"

    def __post_init__(self) -> None:
        check_nonnegative("Bearing.position_m", self.position_m, "m")
        check_positive("Bearing.kxx", self.kxx, "N/m")
        check_positive("Bearing.kyy", self.kyy, "N/m")
        for attr in ("kxy", "kyx", "cxy", "cyx"):
            check_finite(f"Bearing.{attr}", getattr(self, attr))
        check_nonnegative("Bearing.cxx", self.cxx, "N s/m")
        check_nonnegative("Bearing.cyy", self.cyy, "N s/m")
        check_nonnegative("Bearing.mass_kg", self.mass_kg, "kg")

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

    def __post_init__(self) -> None:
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

    position_m: float
    stack_stiffness_n_m: float
    preload_stiffness_n_m: float
    damping_n_s_m: float = 0.0
    free_stroke_m: float = 60e-6
    max_voltage_v: float = 150.0
    mass_kg: float = 0.0
    name: str = "active_bearing"

    def __post_init__(self) -> None:
        check_nonnegative("ActiveBearing.position_m", self.position_m, "m")
        check_positive("ActiveBearing.stack_stiffness_n_m", self.stack_stiffness_n_m, "N/m")
        check_nonnegative("ActiveBearing.preload_stiffness_n_m", self.preload_stiffness_n_m, "N/m")
        check_nonnegative("ActiveBearing.damping_n_s_m", self.damping_n_s_m, "N s/m")
        check_positive("ActiveBearing.free_stroke_m", self.free_stroke_m, "m")
        check_positive("ActiveBearing.max_voltage_v", self.max_voltage_v, "V")
        check_nonnegative("ActiveBearing.mass_kg", self.mass_kg, "kg")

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
    position_m: float
    direction: str

    def __post_init__(self) -> None:
        check_nonnegative("Sensor.position_m", self.position_m, "m")
        check_choice("Sensor.direction", self.direction, DIRECTIONS)


@dataclass(frozen=True)
class Unbalance:
    """Point unbalance: ``magnitude_kg_m`` = m*e (kg m), angle (rad) relative to the rotor key.

    A mass m at radius e and angle beta rotating with angle phi(t) exerts on the shaft

    .. math::

        F_x = m e (\\dot\\phi^2 \\cos(\\phi+\\beta) + \\ddot\\phi \\sin(\\phi+\\beta)), \\quad
        F_y = m e (\\dot\\phi^2 \\sin(\\phi+\\beta) - \\ddot\\phi \\cos(\\phi+\\beta)).
    """

    position_m: float
    magnitude_kg_m: float
    angle_rad: float = 0.0

    def __post_init__(self) -> None:
        check_nonnegative("Unbalance.position_m", self.position_m, "m")
        check_nonnegative("Unbalance.magnitude_kg_m", self.magnitude_kg_m, "kg m")
        check_finite("Unbalance.angle_rad", self.angle_rad, "rad")

    @property
    def complex_kg_m(self) -> complex:
        """m e exp(i beta) in kg m."""
        return complex(self.magnitude_kg_m * np.exp(1j * self.angle_rad))
