"""Coupling misalignment (parallel and angular) as a forcing model with 1x and 2x components.

Model
-----
A flexible coupling at a node ``z_c`` (a shaft end or another node of the mesh) joins the
rotor to a driver whose axis is offset by the parallel misalignment ``delta_m`` (m) and
tilted by the angular misalignment ``alpha_rad`` (rad), both in the direction ``psi_rad``
from +x. The coupling has lateral stiffness ``k_c`` (N/m) and angular stiffness
``kappa_c`` (N m/rad). Its flexible element is not axisymmetric: two principal stiffness
axes fixed in the coupling (the usual two-bolt or jaw pattern) make it stiffer by
``eps2`` along one and softer along the other, and the hub runs out by a relative
``eps1``. Seen from the fixed frame, the misalignment preload is then transmitted through

.. math::

    S(\\phi) = I + \\epsilon_1 R_1(\\phi) + \\epsilon_2 R_2(\\phi), \\qquad
    R_n(\\phi) = \\begin{bmatrix} \\cos n\\phi & \\sin n\\phi \\\\
                                 \\sin n\\phi & -\\cos n\\phi \\end{bmatrix},

and the coupling exerts on the rotor node the force and slope moment

.. math::

    F(\\phi) = k_c \\delta\\, S(\\phi) u_\\psi, \\qquad
    Q(\\phi) = \\kappa_c \\alpha\\, S(\\phi) u_\\psi, \\qquad u_\\psi = (\\cos\\psi, \\sin\\psi),

where Q acts on the slopes ``(phi_x, phi_y)`` of :mod:`rotorfdi_bench.physics.fe` (a
moment that turns the shaft end towards the driver's tilt). :math:`R_n(\\phi) u_\\psi =
(\\cos(n\\phi - \\psi), \\sin(n\\phi - \\psi))` is a forward-rotating unit vector at n x,
so the forcing has a static preload (0x, the shaft is pulled towards the driver axis) and
forward 1x and 2x components of amplitudes ``eps1 k_c delta`` and ``eps2 k_c delta``
(moments alike): the 2x line that identifies misalignment in practice, linear in the
misalignment, and nothing at 3x or above. Defaults ``eps1 = 0.1`` and ``eps2 = 0.3``:
2x above 1x, the typical misalignment signature. The force does not depend on the rotor
state, so it is an input of the linear truth model (exact steady state:
:func:`misalignment_steady_state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics.fe import DOF_PER_NODE
from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_fields, checked_field, nonnegative_field, positive_field

__all__ = ["CouplingMisalignment", "MisalignmentForce", "misalignment_steady_state"]


@dataclass(frozen=True)
class CouplingMisalignment:
    """Misaligned flexible coupling at node ``position_m`` (m); see the module docstring.

    ``delta_m`` parallel offset (m, >= 0), ``alpha_rad`` angular misalignment (rad, in
    [0, 0.1]), ``psi_rad`` their direction, ``stiffness_n_m`` k_c (> 0),
    ``angular_stiffness_n_m_rad`` kappa_c (>= 0), ``eps1`` and ``eps2`` in [0, 1].
    """

    position_m: float = nonnegative_field("m")
    delta_m: float = checked_field(0.0, lo=0.0, hi=1e-2, unit="m")
    alpha_rad: float = checked_field(0.0, lo=0.0, hi=0.1, unit="rad")
    psi_rad: float = checked_field(0.0, unit="rad")
    stiffness_n_m: float = positive_field("N/m", 1e5)
    angular_stiffness_n_m_rad: float = nonnegative_field("N m/rad", 50.0)
    eps1: float = checked_field(0.1, lo=0.0, hi=1.0)
    eps2: float = checked_field(0.3, lo=0.0, hi=1.0)

    def __post_init__(self) -> None:
        check_fields(self)

    def harmonic_vectors(self) -> dict[int, np.ndarray]:
        """Complex 4-vectors ``V_n`` (force x, y in N; slope moments in N m) with the nodal
        load ``Re(V_0 + sum_{n=1,2} V_n e^{i n phi})``."""
        u = np.array([math.cos(self.psi_rad), math.sin(self.psi_rad)])
        scale = np.array([self.stiffness_n_m * self.delta_m,
                          self.angular_stiffness_n_m_rad * self.alpha_rad])
        # R_n(phi) u = Re[(1, -i) e^{-i psi} e^{i n phi}]
        rot = np.array([1.0, -1.0j]) * np.exp(-1j * self.psi_rad)
        out = {0: np.concatenate([scale[0] * u, scale[1] * u]).astype(complex)}
        for n, eps in ((1, self.eps1), (2, self.eps2)):
            out[n] = eps * np.concatenate([scale[0] * rot, scale[1] * rot])
        return out


class MisalignmentForce:
    """State-space force of a misaligned coupling on ``model`` (a ``StateForce``).

    ``level`` (a number in [0, 1] or a function of t in s) scales the misalignment (an
    incipient one grows linearly).
    """

    def __init__(self, model: RotorStateSpace, mis: CouplingMisalignment, level=1.0):
        rotor = model.rotor
        node = rotor.node_index(mis.position_m)  # raises unless the coupling sits on a node
        self.locator = np.zeros((rotor.n_dof, 4))
        self.locator[DOF_PER_NODE * node + np.arange(4), np.arange(4)] = 1.0
        self.inputs = model.force_input(self.locator)  # (n, 4): Fx, Fy, Q_phix, Q_phiy
        self.level = level if callable(level) else (lambda t, v=float(level): v)
        self.vectors = mis.harmonic_vectors()

    def load(self, angle_rad: float) -> np.ndarray:
        """Nodal load ``[F_x, F_y, Q_phix, Q_phiy]`` (N, N m) at rotation angle ``angle_rad``."""
        out = self.vectors[0].real.copy()
        for n in (1, 2):
            # e^{i n phi} from libm's cos and sin: the value numpy's complex exp gives for
            # a purely imaginary argument (the same bits), without a numpy scalar call
            y = n * angle_rad
            out += (self.vectors[n] * complex(math.cos(y), math.sin(y))).real
        return out

    def __call__(self, t, angle_rad, speed_rad_s, x):
        return self.inputs @ (float(self.level(t)) * self.load(angle_rad))


def misalignment_steady_state(
    model: RotorStateSpace, mis: CouplingMisalignment, speed_rad_s: float
) -> dict[int, np.ndarray]:
    """Exact steady-state state phasors at constant speed: ``{n: X_n}`` (n_states,) complex
    for n = 0, 1, 2, with ``x(t) = Re(X_0 + X_1 e^{i phi} + X_2 e^{2 i phi})``; the outputs
    are ``C X_n`` (m).

    Each harmonic is the frequency response ``(i n Omega - A_G)^{-1} B V_n``.
    """
    force = MisalignmentForce(model, mis)
    A = model.A(speed_rad_s)
    eye = np.eye(model.n_states)
    return {n: np.linalg.solve(1j * n * speed_rad_s * eye - A, force.inputs @ v)
            for n, v in force.vectors.items()}
