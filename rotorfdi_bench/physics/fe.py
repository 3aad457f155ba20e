"""Finite-element matrices for lateral rotor vibration.

Degrees of freedom
------------------
Every node carries four lateral DOF, in this order::

    q_node = [x, y, phi_x, phi_y]

``x`` and ``y`` are translations in m; ``phi_x`` and ``phi_y`` are the
cross-section rotations in rad, measured like slopes: ``phi_x`` is the
rotation in the x-z plane (positive like dx/dz, i.e. a rotation about +y) and
``phi_y`` the rotation in the y-z plane (positive like dy/dz, i.e. a rotation
about -x).  With this convention the x-z and the y-z plane use *identical*
4x4 beam matrices, and the equations of motion read

.. math::

    M \\ddot q + (D + \\Omega G) \\dot q + K q = f,

with the spin speed :math:`\\Omega` in rad/s about +z, M and K symmetric and
G skew-symmetric.

Element formulas are the standard Timoshenko beam element with shear
deformation and rotary inertia (Przemieniecki; Nelson 1980; Friswell et al.
2010, Section 5.4), with Cowper's shear coefficient for circular and annular
sections.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..utils.validation import check_fields, check_positive, check_range, positive_field

__all__ = [
    "DOF_PER_NODE",
    "plane_dofs",
    "plane_block_products_exact",
    "X_PLANE",
    "Y_PLANE",
    "Material",
    "STEEL",
    "shear_coefficient",
    "timoshenko_plane_matrices",
    "timoshenko_element",
    "rigid_disc_matrices",
    "hermite_shape_functions",
]

DOF_PER_NODE = 4
#: Local DOF indices of the x-z plane within an 8-DOF element: [x1, phi_x1, x2, phi_x2].
X_PLANE = np.array([0, 2, 4, 6])
#: Local DOF indices of the y-z plane within an 8-DOF element: [y1, phi_y1, y2, phi_y2].
Y_PLANE = np.array([1, 3, 5, 7])


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material.

    Parameters
    ----------
    youngs_modulus_pa : float
        Young's modulus E in Pa, > 0.
    shear_modulus_pa : float
        Shear modulus G in Pa, > 0 (use :meth:`from_poisson` to give nu instead).
    density_kg_m3 : float
        Density rho in kg/m^3, > 0.
    name : str
        Label used in summaries.
    """

    youngs_modulus_pa: float = positive_field("Pa")
    shear_modulus_pa: float = positive_field("Pa")
    density_kg_m3: float = positive_field("kg/m^3")
    name: str = "material"

    def __post_init__(self) -> None:
        check_fields(self, prefix="")
        nu = self.poisson_ratio
        if not -1.0 < nu < 0.5:
            raise ValueError(
                "shear_modulus_pa implies a Poisson ratio E/(2G) - 1 outside (-1, 0.5): "
                f"got {nu:.4f}"
            )

    @classmethod
    def from_poisson(
        cls,
        youngs_modulus_pa: float,
        poisson_ratio: float,
        density_kg_m3: float,
        name: str = "material",
    ) -> "Material":
        """Build from E, Poisson ratio nu in (-1, 0.5) and rho."""
        check_range("poisson_ratio", poisson_ratio, -1.0, 0.5, lo_open=True, hi_open=True)
        shear = float(youngs_modulus_pa) / (2.0 * (1.0 + float(poisson_ratio)))
        return cls(float(youngs_modulus_pa), shear, float(density_kg_m3), name)

    @property
    def poisson_ratio(self) -> float:
        """nu = E / (2 G) - 1."""
        return self.youngs_modulus_pa / (2.0 * self.shear_modulus_pa) - 1.0


#: Structural steel, E = 210 GPa, nu = 0.3, rho = 7850 kg/m^3.
STEEL = Material.from_poisson(210e9, 0.3, 7850.0, name="steel")


def shear_coefficient(poisson_ratio: float, diameter_ratio: float = 0.0) -> float:
    """Cowper's shear coefficient kappa of a circular or annular section.

    .. math::

        \\kappa = \\frac{6 (1+\\nu)(1+m^2)^2}{(7+6\\nu)(1+m^2)^2 + (20+12\\nu) m^2},
        \\quad m = d_i / d_o

    For a solid section (m = 0) this is 6(1+nu)/(7+6nu).
    """
    m2 = float(diameter_ratio) ** 2
    nu = float(poisson_ratio)
    return (
        6.0
        * (1.0 + nu)
        * (1.0 + m2) ** 2
        / ((7.0 + 6.0 * nu) * (1.0 + m2) ** 2 + (20.0 + 12.0 * nu) * m2)
    )


def timoshenko_plane_matrices(
    length_m: float,
    outer_diameter_m: float,
    inner_diameter_m: float,
    material: Material,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single-plane Timoshenko beam matrices for DOF ``[w1, phi1, w2, phi2]``.

    Returns
    -------
    mass : (4, 4) ndarray
        Translational plus rotary inertia, kg and kg m^2 entries.
    stiffness : (4, 4) ndarray
        Bending stiffness with shear deformation, N/m entries.
    rotary_polar : (4, 4) ndarray
        Rotary-inertia matrix built with the *polar* area moment; the element
        gyroscopic matrix couples the two planes with it (see
        :func:`timoshenko_element`).

    Notes
    -----
    With the shear parameter :math:`\\Phi = 12 E I / (\\kappa G A L^2)`, the
    stiffness is

    .. math::

        K = \\frac{EI}{L^3 (1+\\Phi)}
        \\begin{bmatrix} 12 & 6L & -12 & 6L \\\\ & (4+\\Phi)L^2 & -6L & (2-\\Phi)L^2 \\\\
        & & 12 & -6L \\\\ \\text{sym} & & & (4+\\Phi)L^2 \\end{bmatrix}.

    The matrices are written out entry by entry, in the layout of the references,
    so that each can be checked against them; that is what makes the function long.
    """
    L = check_positive("length_m", length_m, "m")
    do = check_positive("outer_diameter_m", outer_diameter_m, "m")
    di = check_range("inner_diameter_m", inner_diameter_m, 0.0, do, hi_open=True, unit="m",
                     hi_name="outer_diameter_m")
    E, G, rho = material.youngs_modulus_pa, material.shear_modulus_pa, material.density_kg_m3
    area = np.pi / 4.0 * (do**2 - di**2)
    inertia = np.pi / 64.0 * (do**4 - di**4)
    kappa = shear_coefficient(material.poisson_ratio, di / do)
    phi = 12.0 * E * inertia / (kappa * G * area * L**2)

    k = E * inertia / (L**3 * (1.0 + phi))
    stiffness = k * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, (4 + phi) * L**2, -6 * L, (2 - phi) * L**2],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, (2 - phi) * L**2, -6 * L, (4 + phi) * L**2],
        ]
    )

    p2 = phi * phi
    m1 = 13 / 35 + 7 * phi / 10 + p2 / 3
    m2 = (11 / 210 + 11 * phi / 120 + p2 / 24) * L
    m3 = 9 / 70 + 3 * phi / 10 + p2 / 6
    m4 = -(13 / 420 + 3 * phi / 40 + p2 / 24) * L
    m5 = (1 / 105 + phi / 60 + p2 / 120) * L**2
    m6 = -(1 / 140 + phi / 60 + p2 / 120) * L**2
    translational = (
        rho
        * area
        * L
        / (1.0 + phi) ** 2
        * np.array(
            [
                [m1, m2, m3, m4],
                [m2, m5, -m4, m6],
                [m3, -m4, m1, -m2],
                [m4, m6, -m2, m5],
            ]
        )
    )

    r1 = 6 / 5
    r2 = (1 / 10 - phi / 2) * L
    r3 = (2 / 15 + phi / 6 + p2 / 3) * L**2
    r4 = (-1 / 30 - phi / 6 + p2 / 6) * L**2
    shape = np.array(
        [
            [r1, r2, -r1, r2],
            [r2, r3, -r2, r4],
            [-r1, -r2, r1, -r2],
            [r2, r4, -r2, r3],
        ]
    ) / (L * (1.0 + phi) ** 2)
    rotary = rho * inertia * shape
    rotary_polar = rho * 2.0 * inertia * shape  # polar area moment J = 2 I
    return translational + rotary, stiffness, rotary_polar


def timoshenko_element(
    length_m: float,
    outer_diameter_m: float,
    inner_diameter_m: float,
    material: Material,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """8-DOF Timoshenko shaft element ``[x1, y1, phi_x1, phi_y1, x2, y2, phi_x2, phi_y2]``.

    Returns
    -------
    mass, stiffness, gyroscopic : (8, 8) ndarrays
        ``mass`` and ``stiffness`` are symmetric; ``gyroscopic`` is
        skew-symmetric and multiplies the spin speed Omega (rad/s).
        Fresh copies of memoised matrices (the shaft of every episode's varied rig is
        the same, so its elements are computed once per process).
    """
    mass, stiffness, gyro = _timoshenko_element_memo(
        float(length_m), float(outer_diameter_m), float(inner_diameter_m), material
    )
    return mass.copy(), stiffness.copy(), gyro.copy()


@functools.lru_cache(maxsize=4096)
def _timoshenko_element_memo(
    length_m: float, outer_diameter_m: float, inner_diameter_m: float, material: Material
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m4, k4, g4 = timoshenko_plane_matrices(length_m, outer_diameter_m, inner_diameter_m, material)
    mass = np.zeros((8, 8))
    stiffness = np.zeros((8, 8))
    gyro = np.zeros((8, 8))
    for plane in (X_PLANE, Y_PLANE):
        mass[np.ix_(plane, plane)] = m4
        stiffness[np.ix_(plane, plane)] = k4
    # Angular momentum of the spinning slice: J*Omega*phi_y' acts on the phi_x
    # equation and -J*Omega*phi_x' on the phi_y equation (see rigid_disc_matrices).
    gyro[np.ix_(X_PLANE, Y_PLANE)] = g4
    gyro[np.ix_(Y_PLANE, X_PLANE)] = -g4
    return mass, stiffness, gyro


def rigid_disc_matrices(
    mass_kg: float, polar_inertia_kg_m2: float, diametral_inertia_kg_m2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mass and gyroscopic matrices (4x4, one node) of a rigid disc.

    With the slope-like rotations of this module, Euler's equations of a disc
    spinning at Omega give

    .. math::

        I_d \\ddot\\phi_x + \\Omega I_p \\dot\\phi_y = M_{\\phi_x}, \\qquad
        I_d \\ddot\\phi_y - \\Omega I_p \\dot\\phi_x = M_{\\phi_y},

    so ``G[phi_x, phi_y] = I_p`` and ``G[phi_y, phi_x] = -I_p``.
    """
    mass = np.diag([mass_kg, mass_kg, diametral_inertia_kg_m2, diametral_inertia_kg_m2])
    gyro = np.zeros((4, 4))
    gyro[2, 3] = polar_inertia_kg_m2
    gyro[3, 2] = -polar_inertia_kg_m2
    return mass, gyro


def hermite_shape_functions(xi: float, length_m: float) -> np.ndarray:
    """Cubic Hermite shape functions at ``xi = s / L`` in [0, 1] of an element.

    Returns the 4 weights for ``[w1, phi1, w2, phi2]``: ``w(s) = N @ [w1, phi1, w2, phi2]``.
    Used to place sensors and point forces anywhere inside an element (the
    consistent nodal load of a point force F at s is ``N.T * F``).
    """
    L = float(length_m)
    x = float(xi)
    return np.array(
        [
            1 - 3 * x**2 + 2 * x**3,
            L * (x - 2 * x**2 + x**3),
            3 * x**2 - 2 * x**3,
            L * (-(x**2) + x**3),
        ]
    )


def plane_dofs(n_dof: int) -> tuple[np.ndarray, np.ndarray]:
    """Ascending indices of the x-plane DOFs (0 and 2 of each node) and of the y-plane
    DOFs (1 and 3) of an ``n_dof`` model."""
    x = np.sort(np.concatenate([np.arange(i, n_dof, DOF_PER_NODE) for i in (0, 2)]))
    y = np.sort(np.concatenate([np.arange(i, n_dof, DOF_PER_NODE) for i in (1, 3)]))
    return x, y


_PLANE_PROBES: dict[int, bool] = {}


def plane_block_products_exact(n_dof: int) -> bool:
    """Whether this BLAS gives the modal damping products of a rotor with uncoupled planes
    (``RotorModel._modal_damping``) by plane blocks bit for bit.

    Checked once per DOF count on random matrices of the same zero
    pattern (:func:`plane_dofs`, each mode on one plane); the order
    of a BLAS's operations does not depend on the values, so a probe that agrees shows
    that the terms left out (exact zeros) change nothing.
    """
    ok = _PLANE_PROBES.get(n_dof)
    if ok is None:
        rng = np.random.default_rng(0)
        x, y = plane_dofs(n_dof)
        plane = rng.permutation(np.repeat([0, 1], [x.size, y.size]))
        M = np.zeros((n_dof, n_dof))
        phi = np.zeros((n_dof, n_dof))
        for p, dofs in enumerate((x, y)):
            M[np.ix_(dofs, dofs)] = rng.standard_normal((dofs.size, dofs.size))
            phi[np.ix_(dofs, np.flatnonzero(plane == p))] = rng.standard_normal(
                (dofs.size, int(np.sum(plane == p))))
        d = rng.uniform(0.5, 2.0, n_dof)
        MP = M @ phi
        full = (MP * d) @ MP.T
        blocks = np.zeros_like(full)
        ok = True
        for p, dofs in enumerate((x, y)):
            modes = np.flatnonzero(plane == p)
            B = M[np.ix_(dofs, dofs)] @ phi[np.ix_(dofs, modes)]
            ok = ok and B.tobytes() == MP[np.ix_(dofs, modes)].tobytes()
            blocks[np.ix_(dofs, dofs)] = (B * d[modes]) @ B.T
        ok = bool(ok and blocks.tobytes() == full.tobytes())
        _PLANE_PROBES[n_dof] = ok
    return ok
