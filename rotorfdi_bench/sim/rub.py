"""Rotor-stator rub at a clearance: contact stiffness and Coulomb friction, smoothed.

Model
-----
At the axial station ``z_r`` the rotor (radius ``rotor_radius_m``) turns inside a rigid
stator ring whose centre sits at ``stator_offset_m`` (x, y; m) from the rotor's rest
position, with radial clearance ``c``. With ``d = u - s`` the rotor centre relative to the
stator centre (u the rotor displacement at z_r), ``r = |d|``, ``n = d / r`` and the
forward tangent ``t = (-n_y, n_x)``, the contact force on the rotor is

.. math::

    F = -F_n n - \\mu F_n \\tanh(v_s / v_\\epsilon) t, \\qquad
    F_n = k_c\\, \\delta_\\epsilon(r - c), \\qquad
    v_s = \\Omega R + (d_x \\dot d_y - d_y \\dot d_x) / r,

with contact stiffness ``k_c`` (N/m), Coulomb friction coefficient mu, and v_s the sliding
speed of the rotor surface over the stator (spin plus whirl). **Smoothing**: the
penetration is the softplus :math:`\\delta_\\epsilon(p) = \\epsilon \\ln(1 + e^{p/\\epsilon})`
(``smoothing_m`` epsilon, default 1 % of the clearance) instead of max(p, 0), and the
friction sign is :math:`\\tanh(v_s / v_\\epsilon)` (``slip_velocity_m_s``, default
1 mm/s). Both make the right-hand side smooth, so the fixed-step RK4 of
:mod:`rotorfdi_bench.sim.nonlinear` converges at its order; the model differs from the
non-smooth one by at most ``k_c epsilon ln 2`` in normal force (at r = c) and only for
sliding speeds below a few v_eps in friction. Out of contact (r < c - 10 epsilon) the
force is below ``k_c epsilon e^-10``. The penetration depth ``r - c`` equals
``F_n / k_c`` up to epsilon, so a stiff stator (k_c well above the shaft stiffness) keeps
it a small fraction of the clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_fields, checked_field, nonnegative_field, positive_field

__all__ = ["RotorStatorRub", "RubForce"]

_LN2 = math.log(2.0)


def _softplus(p: float) -> float:
    """ln(1 + e^p) as ``numpy.logaddexp(0, p)`` computes it (the same libm calls, so the
    same bits) on a Python float."""
    if p == 0.0:
        return _LN2
    if p < 0.0:
        return math.log1p(math.exp(p))
    return p + math.log1p(math.exp(-p))


@dataclass(frozen=True)
class RotorStatorRub:
    """Rub station at ``position_m`` (m); see the module docstring for the parameters."""

    position_m: float = nonnegative_field("m")
    clearance_m: float = checked_field(lo=0.0, hi=1e-2, lo_open=True, unit="m")
    contact_stiffness_n_m: float = positive_field("N/m", 1e6)
    friction_coefficient: float = checked_field(0.1, lo=0.0, hi=1.0)
    rotor_radius_m: float = positive_field("m", 0.0045)
    stator_offset_x_m: float = checked_field(0.0, unit="m")
    stator_offset_y_m: float = checked_field(0.0, unit="m")
    smoothing_m: float = checked_field(0.0, lo=0.0, hi_field="clearance_m", unit="m")
    slip_velocity_m_s: float = positive_field("m/s", 1e-3)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def epsilon_m(self) -> float:
        """Softplus width (m): ``smoothing_m``, or 1 % of the clearance when 0."""
        return self.smoothing_m if self.smoothing_m > 0 else 0.01 * self.clearance_m

    def contact_force(self, d: np.ndarray, d_dot: np.ndarray, speed_rad_s: float,
                      clearance_m: float | None = None) -> np.ndarray:
        """Force (N, x and y) on the rotor for the relative position ``d`` and velocity (m, m/s)."""
        # scalar arithmetic on Python floats (the RK4 of a rub episode calls this 4 times
        # per step): the same IEEE operations, in the same order, as on numpy arrays
        c = self.clearance_m if clearance_m is None else clearance_m
        dx, dy = float(d[0]), float(d[1])
        r = math.hypot(dx, dy)
        eps = self.epsilon_m
        p = (r - c) / eps
        if p < -40.0 or r == 0.0:
            return np.zeros(2)
        fn = self.contact_stiffness_n_m * eps * _softplus(p)
        nx, ny = dx / r, dy / r  # n = d / r, t = (-n_y, n_x)
        v_s = speed_rad_s * self.rotor_radius_m + (dx * float(d_dot[1]) - dy * float(d_dot[0])) / r
        friction = self.friction_coefficient * fn * math.tanh(v_s / self.slip_velocity_m_s)
        return np.array([-fn * nx - friction * -ny, -fn * ny - friction * nx])


class RubForce:
    """State-space force of a rub on ``model`` (a ``StateForce``).

    ``level`` (a number in [0, 1] or a function of t in s) closes the clearance for an
    incipient rub: the effective clearance is ``c (2 - level)``, from twice the rub's
    clearance (level 0) to its own (level 1). Before ``active_from_s`` (s) there is no
    contact at all (the fault's onset: the stator is not yet in reach).
    """

    def __init__(self, model: RotorStateSpace, rub: RotorStatorRub, level=1.0,
                 active_from_s: float = -np.inf):
        self.rub = rub
        half = model.n_states // 2
        P = model.rotor.point_force_matrix(rub.position_m)  # (n_dof, 2), also displacement rows
        self.C_pos = P.T @ model.position_basis  # (2, half): displacement at the station
        self.B = model.point_force_input(rub.position_m)  # (n, 2)
        self.half = half
        self.offset = np.array([rub.stator_offset_x_m, rub.stator_offset_y_m])
        self.level = level if callable(level) else (lambda t, v=float(level): v)
        self.active_from_s = float(active_from_s)

    def relative_motion(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(d, d_dot)``: rotor centre relative to the stator centre at the station (m, m/s)."""
        return self.C_pos @ x[: self.half] - self.offset, self.C_pos @ x[self.half:]

    def __call__(self, t, angle_rad, speed_rad_s, x):
        if t < self.active_from_s:
            return np.zeros(2 * self.half)
        d, d_dot = self.relative_motion(x)
        clearance = self.rub.clearance_m * (2.0 - float(self.level(t)))
        return self.B @ self.rub.contact_force(d, d_dot, speed_rad_s, clearance)
