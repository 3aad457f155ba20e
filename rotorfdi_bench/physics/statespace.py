"""First-order rotor models affine in the spin speed: full FE and modal reduction.

Both kinds share one class, :class:`RotorStateSpace`,

.. math::

    \\dot x = (A_0 + \\Omega A_g) x + B u + B_f f, \\qquad y = C x,

with the spin speed :math:`\\Omega` in rad/s, u the actuator voltages (V), y
the sensor displacements (m) and f any force distribution mapped with
:meth:`RotorStateSpace.force_input`. There is no feed-through (D = 0).

Modal reduction (:func:`modal_state_space`) projects the FE model on its first
k non-rotating undamped mass-normalised modes Phi_k, ``q = Phi_k eta``,
``x = [eta, eta']``:

.. math::

    A_0 = \\begin{bmatrix} 0 & I \\\\ -\\Phi_k^T K \\Phi_k & -\\Phi_k^T D \\Phi_k \\end{bmatrix},
    \\quad
    A_g = \\begin{bmatrix} 0 & 0 \\\\ 0 & -\\Phi_k^T G \\Phi_k \\end{bmatrix}.

A(Omega) is exactly affine in Omega, as the paper's model (2) assumes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..utils.shapes import axis_length
from ..utils.validation import check_choice, check_int
from .fe import DOF_PER_NODE
from .rotor import RotorModel, Unbalance

__all__ = [
    "RotorStateSpace",
    "StateSpaceSizes",
    "modal_state_space",
    "full_state_space",
    "validate_state_space",
]


def validate_state_space(A0, Ag, B, C) -> tuple[np.ndarray, ...]:
    """Check shapes and finiteness; errors name the matrix and the expected shape."""
    A0 = np.asarray(A0, dtype=float)
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1]:
        raise ValueError(f"A0 must be a square 2-D array, got shape {A0.shape}")
    n = A0.shape[0]
    Ag = np.asarray(Ag, dtype=float)
    if Ag.shape != (n, n):
        raise ValueError(f"Ag must have shape ({n}, {n}) like A0, got {Ag.shape}")
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must have shape ({n}, n_inputs), got {B.shape}")
    C = np.asarray(C, dtype=float)
    if C.ndim != 2 or C.shape[1] != n:
        raise ValueError(f"C must have shape (n_outputs, {n}), got {C.shape}")
    for name, mat in (("A0", A0), ("Ag", Ag), ("B", B), ("C", C)):
        if not np.isfinite(mat).all():
            raise ValueError(f"{name} contains non-finite entries")
    return A0, Ag, B, C


class StateSpaceSizes:
    """Sizes of a state-space model with matrices ``A0`` (n, n), ``B`` (n, n_u) and
    ``C`` (n_y, n) (mixed into :class:`RotorStateSpace` and
    :class:`~rotorfdi_bench.sim.system.TruthSystem`)."""

    A0: np.ndarray
    B: np.ndarray
    C: np.ndarray

    n_states = axis_length("A0", 0, "Number of states n (rows of ``A0``).")
    n_inputs = axis_length("B", 1, "Number of inputs n_u (columns of ``B``).")
    n_outputs = axis_length("C", 0, "Number of outputs n_y (rows of ``C``).")


@dataclass
class RotorStateSpace(StateSpaceSizes):
    """Speed-affine first-order rotor model.

    Attributes
    ----------
    A0 : (n, n) ndarray
        Non-rotating system matrix A = A_G(0), 1/s.
    Ag : (n, n) ndarray
        Gyroscopic part, multiplied by Omega in rad/s (dimensionless).
    B : (n, n_u) ndarray
        Actuator voltage input (per V).
    C : (n_y, n) ndarray
        Displacement outputs in m.
    force_map : (n/2, n_dof) ndarray
        Maps a second-order force distribution to the velocity rows
        (Phi_k^T for modal models, M^-1 for the full model).
    position_basis : (n_dof, n/2) ndarray
        FE displacements from the position states: ``q = position_basis @ x[:n/2]``.
    rotor : RotorModel
        The FE model this was built from (for force locations).
    kind : str
        ``"modal"`` or ``"full"``.
    """

    A0: np.ndarray
    Ag: np.ndarray
    B: np.ndarray
    C: np.ndarray
    force_map: np.ndarray
    position_basis: np.ndarray
    rotor: RotorModel = field(repr=False)
    kind: str = "modal"

    def __post_init__(self) -> None:
        self.A0, self.Ag, self.B, self.C = validate_state_space(self.A0, self.Ag, self.B, self.C)
        if self.A0.shape[0] % 2:
            raise ValueError(
                f"A0 must have an even order [positions; velocities], got {self.A0.shape}"
            )

    @property
    def sensor_names(self) -> list[str]:
        return self.rotor.sensor_names

    @property
    def actuator_names(self) -> list[str]:
        return self.rotor.actuator_names

    def make_read_only(self) -> "RotorStateSpace":
        """Set ``writeable=False`` on A0, Ag, B, C, force_map, position_basis and the FE
        model's arrays (:meth:`RotorModel.make_read_only`); return the model.

        Cached models shared between users (design kits, episodes) are read-only, so a
        detector that writes into ``kit.nominal_model().A0`` gets an error instead of
        corrupting every other detector's kit; copy an array to modify it.
        """
        for arr in (self.A0, self.Ag, self.B, self.C, self.force_map, self.position_basis):
            arr.flags.writeable = False
        self.rotor.make_read_only()
        return self

    # -- matrices -----------------------------------------------------------------------
    def A(self, omega_rad_s: float) -> np.ndarray:
        """System matrix A_G(Omega) = A0 + Omega Ag at spin speed Omega (rad/s)."""
        return self.A0 + float(omega_rad_s) * self.Ag

    def force_input(self, force_distribution: np.ndarray) -> np.ndarray:
        """State input matrix of a second-order force distribution (n_dof, m) -> (n, m)."""
        Fq = np.asarray(force_distribution, dtype=float)
        if Fq.ndim == 1:
            Fq = Fq[:, None]
        if Fq.shape[0] != self.rotor.n_dof:
            raise ValueError(
                f"force_distribution must have shape ({self.rotor.n_dof}, m), got {Fq.shape}"
            )
        half = self.n_states // 2
        return np.vstack([np.zeros((half, Fq.shape[1])), self.force_map @ Fq])

    def point_force_input(self, position_m: float) -> np.ndarray:
        """(n, 2) input of unit forces (N) in x and y at an axial position (m)."""
        return self.force_input(self.rotor.point_force_matrix(position_m))

    def unbalance_input(self, unbalances: list[Unbalance] | tuple[Unbalance, ...]) -> np.ndarray:
        """(n, 2) input E_D of a layout of unbalances, driven by the signals w(t).

        See :meth:`RotorModel.unbalance_distribution`; the force is
        ``E_D @ [phi'^2 cos phi + phi'' sin phi, phi'^2 sin phi - phi'' cos phi]``.
        """
        return self.force_input(self.rotor.unbalance_distribution(unbalances))

    def disc_fault_input(self, disc: str | int) -> np.ndarray:
        """(n, 2) fault input F of an added unbalance on a disc.

        The fault signal is the added unbalance force ``f = [F_x, F_y]`` in N at
        the disc centre.
        """
        return self.point_force_input(self.rotor.disc(disc).position_m)

    def modal_frequencies_hz(self) -> np.ndarray:
        """Undamped non-rotating frequencies (Hz) of the retained modes."""
        half = self.n_states // 2
        lam = np.linalg.eigvals(-self.A0[half:, :half])
        return np.sort(np.sqrt(np.abs(lam.real))) / (2.0 * np.pi)

    def eigenvalues(self, omega_rad_s: float) -> np.ndarray:
        """Eigenvalues (1/s) of A_G(Omega), sorted by imaginary part."""
        ev = np.linalg.eigvals(self.A(omega_rad_s))
        return ev[np.argsort(ev.imag)]

    def translations(self, states: np.ndarray, direction: str) -> np.ndarray:
        """FE translations in x or y (m) at all nodes from a state (n,) or states (n, k)."""
        check_choice("direction", direction, ("x", "y"))
        half = self.n_states // 2
        q = self.position_basis @ np.asarray(states)[:half]
        start = 0 if direction == "x" else 1
        return q[start::DOF_PER_NODE]


def modal_state_space(rotor: RotorModel, n_modes: int = 8) -> RotorStateSpace:
    """Reduce ``rotor`` to ``n_modes`` non-rotating undamped modes (2 n_modes states).

    Parameters
    ----------
    rotor : RotorModel
        Assembled FE model.
    n_modes : int
        Number of modal DOF, in [1, rotor.n_dof]. The paper uses 8 (16 states).
    """
    n_modes = check_int("n_modes", n_modes, 1, rotor.n_dof)
    _, phi_all = rotor.undamped_modes()
    phi = phi_all[:, :n_modes]
    K_r = phi.T @ rotor.K @ phi
    D_r = phi.T @ rotor.D @ phi
    G_r = phi.T @ rotor.G @ phi
    Z = np.zeros((n_modes, n_modes))
    A0 = np.block([[Z, np.eye(n_modes)], [-K_r, -D_r]])
    Ag = np.block([[Z, Z], [Z, -G_r]])
    B = np.vstack([np.zeros((n_modes, rotor.n_inputs)), phi.T @ rotor.Bq])
    C = np.hstack([rotor.Cq @ phi, np.zeros((rotor.n_sensors, n_modes))])
    return RotorStateSpace(A0, Ag, B, C, phi.T.copy(), phi.copy(), rotor, kind="modal")


def full_state_space(rotor: RotorModel) -> RotorStateSpace:
    """First-order form of the complete FE model (2 n_dof states)."""
    n = rotor.n_dof
    Minv = sla.inv(rotor.M)
    Z = np.zeros((n, n))
    A0 = np.block([[Z, np.eye(n)], [-Minv @ rotor.K, -Minv @ rotor.D]])
    Ag = np.block([[Z, Z], [Z, -Minv @ rotor.G]])
    B = np.vstack([np.zeros((n, rotor.n_inputs)), Minv @ rotor.Bq])
    C = np.hstack([rotor.Cq, np.zeros((rotor.n_sensors, n))])
    return RotorStateSpace(A0, Ag, B, C, Minv, np.eye(n), rotor, kind="full")
