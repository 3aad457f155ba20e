"""Breathing transverse crack: a periodic stiffness loss, opened and closed by the rotor's weight.

Model
-----
A straight-fronted crack of depth ``a = depth_ratio * D`` cuts a solid shaft section of
diameter D. Open, it removes the circular segment beyond the crack front from the section,
so the second moments of area of the remaining section about its own centroidal axes drop
from :math:`I_0 = \\pi D^4 / 64` to :math:`I_\\xi` (bending towards the crack mouth, axis
along the front) and :math:`I_\\eta` (bending along the front). The relative losses

.. math::

    \\Delta_\\xi = 1 - I_\\xi / I_0, \\qquad \\Delta_\\eta = 1 - I_\\eta / I_0

(:func:`crack_stiffness_loss`, exact segment integrals with the neutral-axis shift) scale
the bending stiffness of the FE element that contains the crack (the reduced-section
crack-zone model in the spirit of Mayes & Davies 1984; the loss is spread over that one
element, about one diameter long on the default meshes). In the fixed frame, with the crack
mouth at angle :math:`\\theta = \\phi + \\beta` from +x (phi the rotation angle, beta the
crack angle relative to the rotor key), the cracked element's stiffness is

.. math::

    K_e(\\theta) = K_e - f(\\theta)\\, k_e \\otimes R(\\theta)
    \\operatorname{diag}(\\Delta_\\xi, \\Delta_\\eta) R(\\theta)^T,

:math:`k_e` the 4x4 single-plane element stiffness and R the rotation by theta (both
translations and slopes of this package's DOF mix the same way). **Breathing**: the
Mayes-Davies cosine function :math:`f(\\theta) = (1 - \\sin\\theta)/2` (1 fully open when
the mouth points down, -y, the tension side of a shaft sagging under its weight; 0 closed
when it points up): weight-dominated breathing, valid while the static sag exceeds the
vibration, as in most horizontal machines.

Gravity (g = 9.81 m/s^2 along -y) acts on the rig; the simulated displacement is measured
from the *healthy* rig's static equilibrium under gravity (probes zeroed at rest), so an
uncracked rotor gives the same signals as without gravity, and the crack adds
``-f(theta) dK(theta) (q_s + q)`` with q_s the healthy static sag: a forcing at 1x, 2x, 3x
(the harmonics of f dK) plus a parametric term. A forward 2x force resonates where the 2x
line crosses the forward whirl branch (half the first critical speed when gyroscopic
effects are small), the 3x one near a third.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics.fe import DOF_PER_NODE, timoshenko_plane_matrices
from ..physics.statespace import RotorStateSpace
from ..utils.validation import check_finite, check_int, check_range

__all__ = [
    "GRAVITY_M_S2",
    "BreathingCrack",
    "crack_stiffness_loss",
    "breathing_function",
    "gravity_sag",
    "CrackForce",
    "CrackHarmonicBalance",
]

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class BreathingCrack:
    """A transverse crack at ``position_m`` (m) of depth ``depth_ratio`` x diameter, in [0, 0.9];
    ``angle_rad`` is the crack mouth's angle relative to the rotor key (rad)."""

    position_m: float
    depth_ratio: float
    angle_rad: float = 0.0

    def __post_init__(self) -> None:
        check_range("BreathingCrack.position_m", self.position_m, 0.0, unit="m")
        check_range("BreathingCrack.depth_ratio", self.depth_ratio, 0.0, 0.9)
        check_finite("BreathingCrack.angle_rad", self.angle_rad, "rad")


def crack_stiffness_loss(depth_ratio: float) -> tuple[float, float]:
    """Relative bending-stiffness losses ``(Delta_xi, Delta_eta)`` of a solid section with an
    open straight crack of depth ``depth_ratio`` x diameter (in [0, 0.9]).

    ``Delta_xi``: bending that moves the section towards the crack mouth (about the axis
    along the front, neutral-axis shift included); ``Delta_eta``: bending along the front.
    Computed on the unit radius: the remaining region is ``xi <= h = 1 - 2 depth_ratio``.
    """
    mu = check_range("depth_ratio", depth_ratio, 0.0, 0.9)
    if mu == 0.0:
        return 0.0, 0.0
    from scipy import integrate  # here: importing it (scipy.optimize, .special) costs 0.7 s

    h = 1.0 - 2.0 * mu
    chord = lambda xi: 2.0 * math.sqrt(max(1.0 - xi * xi, 0.0))  # noqa: E731
    # removed segment xi in [h, 1]: area, first and second moments
    a_s = integrate.quad(chord, h, 1.0, epsabs=1e-14, epsrel=1e-13)[0]
    s_s = integrate.quad(lambda xi: xi * chord(xi), h, 1.0, epsabs=1e-14, epsrel=1e-13)[0]
    j_xi = integrate.quad(lambda xi: xi**2 * chord(xi), h, 1.0, epsabs=1e-14, epsrel=1e-13)[0]
    j_eta = integrate.quad(lambda xi: chord(xi) ** 3 / 12.0, h, 1.0, epsabs=1e-14,
                           epsrel=1e-13)[0]
    i0 = math.pi / 4.0
    area = math.pi - a_s
    centroid = -s_s / area
    i_xi = (i0 - j_xi) - area * centroid**2
    i_eta = i0 - j_eta
    return 1.0 - i_xi / i0, 1.0 - i_eta / i0


def breathing_function(theta_rad):
    """Mayes-Davies breathing ``f = (1 - sin theta) / 2`` (1: open, mouth down; 0: closed)."""
    return 0.5 * (1.0 - np.sin(theta_rad))


def gravity_sag(model: RotorStateSpace) -> np.ndarray:
    """Static FE deflection (m, rad) of the healthy rotor under gravity along -y."""
    rotor = model.rotor
    unit_y = np.zeros(rotor.n_dof)
    unit_y[1::DOF_PER_NODE] = 1.0
    weight = -GRAVITY_M_S2 * (rotor.M @ unit_y)
    Ks = 0.5 * (rotor.K + rotor.K.T)
    return np.linalg.solve(Ks, weight)


def _element_parts(model: RotorStateSpace, position_m: float):
    """FE stiffness blocks k_e (x) S of the cracked element for S = I, diag(1,-1), [[0,1],[1,0]]."""
    rotor = model.rotor
    z = rotor._check_position(position_m)
    nodes = rotor.nodes_m
    e = int(np.clip(np.searchsorted(nodes, z, side="right") - 1, 0, nodes.size - 2))
    section = rotor.config.sections[rotor._section_of_element[e]]
    if section.inner_diameter_m != 0.0 or section.layers:
        raise ValueError("BreathingCrack.position_m: the crack model needs a solid shaft "
                         f"section without layers, got the section {section}")
    _, k4, _ = timoshenko_plane_matrices(nodes[e + 1] - nodes[e], section.outer_diameter_m,
                                         0.0, section.material)
    dofs = DOF_PER_NODE * e + np.arange(8)
    parts = []
    for s in (np.eye(2), np.diag([1.0, -1.0]), np.array([[0.0, 1.0], [1.0, 0.0]])):
        K = np.zeros((rotor.n_dof, rotor.n_dof))
        K[np.ix_(dofs, dofs)] = np.kron(k4, s)  # element DOF 2 j + d: plane DOF j, direction d
        parts.append(K)
    return parts


class CrackForce:
    """State-space force of a breathing crack on ``model`` (a ``StateForce`` of
    :mod:`rotorfdi_bench.sim.nonlinear`).

    ``level`` (a number in [0, 1] or a function of t in s) is the grown fraction of the
    crack's depth: an incipient crack grows from 0 to its depth (losses interpolated on 41
    depths, piecewise linear). ``self.parts`` holds the reduced blocks so that the stiffness loss is
    ``f(theta) [a0 P_I + a2 (cos 2theta P_c + sin 2theta P_s)]`` with a0 and a2 the mean and
    half-difference of the two losses.
    """

    def __init__(self, model: RotorStateSpace, crack: BreathingCrack, level=1.0):
        self.model, self.crack = model, crack
        self.level = level if callable(level) else (lambda t, v=float(level): v)
        # losses versus the grown depth (a crack grows by depth: losses are not linear in it)
        self._depths = np.linspace(0.0, crack.depth_ratio, 41)
        losses = np.array([crack_stiffness_loss(d) for d in self._depths])
        self._mean = 0.5 * (losses[:, 0] + losses[:, 1])
        self._half_diff = 0.5 * (losses[:, 0] - losses[:, 1])
        self.a0, self.a2 = float(self._mean[-1]), float(self._half_diff[-1])
        self.half = model.n_states // 2
        basis = model.position_basis
        parts_fe = _element_parts(model, crack.position_m)
        q_s = gravity_sag(model)
        # reduced stiffness blocks (velocity rows, position states) and their static loads
        self.P = [model.force_map @ K @ basis for K in parts_fe]
        self.p_static = [model.force_map @ (K @ q_s) for K in parts_fe]
        self._P_rows = np.ascontiguousarray(np.vstack(self.P))  # (3 half, half)
        self._p_stack = np.ascontiguousarray(np.stack(self.p_static))

    def _losses_at(self, t: float) -> tuple[float, float]:
        lv = float(self.level(t))
        if lv >= 1.0:
            return self.a0, self.a2
        d = lv * self.crack.depth_ratio
        return (float(np.interp(d, self._depths, self._mean)),
                float(np.interp(d, self._depths, self._half_diff)))

    def stiffness_coefficients(self, angle_rad: float, t: float | None = None
                               ) -> tuple[float, float, float]:
        """Weights of the blocks ``(P_I, P_c, P_s)`` at rotation angle ``angle_rad`` (and time
        t in s for a growing crack; None: the full depth)."""
        a0, a2 = (self.a0, self.a2) if t is None else self._losses_at(t)
        theta = float(angle_rad) + self.crack.angle_rad
        f = 0.5 * (1.0 - math.sin(theta))  # breathing_function, on a scalar
        return f * a0, f * a2 * math.cos(2 * theta), f * a2 * math.sin(2 * theta)

    def __call__(self, t, angle_rad, speed_rad_s, x):
        c = self.stiffness_coefficients(angle_rad, t)
        out = np.zeros(2 * self.half)
        if c == (0.0, 0.0, 0.0):
            return out
        # sum_b w_b (P_b pos + p_b), i.e. the loss f dK (q_s + q), in two products
        per_block = (self._P_rows @ x[: self.half]).reshape(3, self.half) + self._p_stack
        out[self.half:] = -(np.array(c) @ per_block)
        return out


class CrackHarmonicBalance:
    """Steady-state periodic response of a cracked rotor at constant speed (harmonic balance).

    The crack's stiffness loss ``f dK`` has harmonics 0..3 of theta, so the periodic solution
    ``x(t) = sum_k X_k e^{i k phi}`` (phi = Omega t; the crack angle enters the phases) solves
    the block system ``(i k Omega - A_G) X_k + sum_j H_j X_{k-j} = -h_k``, exact up to the
    truncation ``|k| <= n_harmonics``. Built once per (model, crack); :meth:`states` solves
    one speed. An independent check of the time integration (and fast for speed sweeps).
    """

    def __init__(self, model: RotorStateSpace, crack: BreathingCrack, n_harmonics: int = 8):
        self.model, self.crack = model, crack
        self.n_harmonics = check_int("n_harmonics", n_harmonics, 3)
        cf = CrackForce(model, crack)
        thetas = 2 * np.pi * np.arange(16) / 16
        # Fourier coefficients (in theta) of the block weights, exact for harmonics <= 3
        w = np.array([cf.stiffness_coefficients(th - crack.angle_rad) for th in thetas])
        coef = np.fft.fft(w, axis=0) / thetas.size  # coef[j] multiplies e^{i j theta}
        # in phi: e^{i j theta} = e^{i j beta} e^{i j phi}
        self._H = {j: sum(coef[j % 16, b] * np.exp(1j * j * crack.angle_rad) * cf.P[b]
                          for b in range(3)) for j in range(-3, 4)}
        self._h = {j: sum(coef[j % 16, b] * np.exp(1j * j * crack.angle_rad) * cf.p_static[b]
                          for b in range(3)) for j in range(-3, 4)}

    def states(self, speed_rad_s: float) -> np.ndarray:
        """State phasors ``X`` (2 N + 1, n_states) for k = -N..N at ``speed_rad_s`` (rad/s)."""
        model, N = self.model, self.n_harmonics
        n, half = model.n_states, model.n_states // 2
        A = model.A(speed_rad_s)
        ks = np.arange(-N, N + 1)
        L = np.zeros((ks.size * n, ks.size * n), dtype=complex)
        rhs = np.zeros(ks.size * n, dtype=complex)
        for row, k in enumerate(ks):
            r0 = row * n
            L[r0:r0 + n, r0:r0 + n] += 1j * k * speed_rad_s * np.eye(n) - A
            for j in range(-3, 4):
                col = row - j
                if 0 <= col < ks.size:
                    c0 = col * n
                    L[r0 + half:r0 + n, c0:c0 + half] += self._H[j]
            if abs(k) <= 3:
                rhs[r0 + half:r0 + n] -= self._h[int(k)]
        return np.linalg.solve(L, rhs).reshape(ks.size, n)

    def output_amplitudes(self, speed_rad_s: float) -> np.ndarray:
        """Amplitudes (m) of the k x output components, (N + 1, n_y) for k = 0..N (k = 0: mean)."""
        Y = self.states(speed_rad_s) @ self.model.C.T
        N = self.n_harmonics
        out = np.abs(Y[N:])
        out[1:] *= 2.0
        return out
