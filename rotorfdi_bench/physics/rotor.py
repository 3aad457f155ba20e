"""Rotor description (shaft, discs, bearings, actuators, sensors) and FE assembly.

A :class:`RotorConfig` is a plain, hashable description of a rotor in SI units.
:meth:`RotorConfig.build` meshes it (nodes at every component position, then
uniform subdivision to ``max_element_length_m``) and assembles the global
second-order model

.. math::

    M \\ddot q + (D + \\Omega G) \\dot q + K q = B_q u + f,

returned as a :class:`RotorModel`. See :mod:`rotorfdi_bench.physics.fe` for the DOF
convention. The component classes live in :mod:`rotorfdi_bench.physics.components`
and are exported here too (one class each, two import paths for convenience).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import scipy.linalg as sla

from ..utils.shapes import axis_length
from ..utils.validation import (
    check_choice,
    check_int,
    check_positive,
    check_range,
)
from . import components
from .components import *  # noqa: F403 - re-exports every component (components.__all__)
from .components import DIRECTIONS, ActiveBearing, Bearing, Disc, Sensor, ShaftSection
from .fe import (
    DOF_PER_NODE,
    hermite_shape_functions,
    plane_block_products_exact,
    plane_dofs,
    rigid_disc_matrices,
    timoshenko_element,
)

# the components are re-exported: their names are listed once, in components.__all__
__all__ = [*components.__all__, "RotorConfig", "RotorModel"]

_DIR_INDEX = {"x": 0, "y": 1}


def _check_on_shaft(position_m: float, length_m: float, prefix: str, what: str = "position_m"):
    """ValueError unless ``position_m`` lies on the shaft [0, length_m] (1e-12 relative slack)."""
    try:
        ok = math.isfinite(position_m) and 0.0 <= position_m <= length_m * (1 + 1e-12)
    except TypeError:  # not a number
        ok = False
    if not ok:
        raise ValueError(f"{prefix}{what} must lie on the shaft, in [0, {length_m:g}] m, "
                         f"got {position_m!r}")


@dataclass(frozen=True)
class RotorConfig:
    """Complete rotor description, SI units. Hashable, so it can key caches.

    Parameters
    ----------
    sections : tuple of ShaftSection
        Shaft pieces from left (z = 0) to right.
    discs, bearings, active_bearings, sensors : tuples
        Components; every axial position must lie on the shaft, in [0, length].
    modal_damping_ratio : float
        Viscous damping ratio applied to every undamped non-rotating mode
        (default 0.01, the paper's 1 %), in [0, 1).
    max_element_length_m : float
        Upper bound on the element length used by the mesher, > 0.
    """

    sections: tuple[ShaftSection, ...]
    discs: tuple[Disc, ...] = ()
    bearings: tuple[Bearing, ...] = ()
    active_bearings: tuple[ActiveBearing, ...] = ()
    sensors: tuple[Sensor, ...] = ()
    modal_damping_ratio: float = 0.01
    max_element_length_m: float = 0.01
    name: str = "rotor"

    def __post_init__(self) -> None:
        for attr in ("sections", "discs", "bearings", "active_bearings", "sensors"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        if not self.sections:
            raise ValueError("sections must contain at least one ShaftSection")
        check_range("modal_damping_ratio", self.modal_damping_ratio, 0.0, 1.0, hi_open=True)
        check_positive("max_element_length_m", self.max_element_length_m, "m")
        length = self.length_m
        for kind in ("discs", "bearings", "active_bearings", "sensors"):
            for comp in getattr(self, kind):
                _check_on_shaft(comp.position_m, length, f"{type(comp).__name__} {comp.name!r}: ")
        if not self.bearings and not self.active_bearings:
            raise ValueError(
                "bearings: a rotor needs at least one bearing (free-free is not supported)"
            )
        names = [s.name for s in self.sensors]
        if len(set(names)) != len(names):
            raise ValueError(f"sensors: names must be unique, got {names}")

    @property
    def length_m(self) -> float:
        """Total shaft length in m."""
        return float(sum(s.length_m for s in self.sections))

    def replace(self, **changes) -> "RotorConfig":
        """Copy with fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def build(self) -> "RotorModel":
        """Mesh and assemble the FE model."""
        return RotorModel(self)


#: Memo of :meth:`RotorModel._sensor_rows` (mesh and sensor layout -> Cq).
_SENSOR_ROWS: dict[tuple, np.ndarray] = {}


#: Key points closer than this fraction of the shaft length share one node: an element of a
#: few nanometres is numerically singular (its mass matrix loses definiteness to round-off),
#: and components are attached to the nearest node anyway.
_MIN_ELEMENT_FRACTION = 1e-5


def _merge_close_points(points: list[float], min_gap_m: float) -> np.ndarray:
    """Sorted key points with neighbours closer than ``min_gap_m`` merged (both ends kept)."""
    merged = [points[0]]
    for p in points[1:]:
        if p - merged[-1] >= min_gap_m:
            merged.append(p)
        elif p == points[-1] and len(merged) > 1:
            merged[-1] = p  # the shaft end wins over an interior point next to it
    if merged[-1] != points[-1]:
        merged.append(points[-1])
    return np.array(merged)


def _mesh(config: RotorConfig) -> tuple[np.ndarray, list[int]]:
    """Node positions (m) and, per element, the index of its shaft section."""
    positions = tuple(comp.position_m for kind in ("discs", "bearings", "active_bearings",
                                                   "sensors") for comp in getattr(config, kind))
    nodes, section_of_element = _mesh_cached(config.sections, positions,
                                             config.max_element_length_m)
    return nodes.copy(), list(section_of_element)


@functools.lru_cache(maxsize=64)
def _mesh_cached(sections, positions: tuple, max_element_length_m: float):
    """:func:`_mesh` of what it reads (a rig varied in stiffness, mass or damping has the
    nominal rig's mesh; memoised, read-only)."""
    config = SimpleNamespace(sections=sections, max_element_length_m=max_element_length_m)
    nodes, section_of_element = _mesh_of(config, positions)
    nodes.flags.writeable = False
    return nodes, tuple(section_of_element)


def _mesh_of(config, positions) -> tuple[np.ndarray, list[int]]:
    breaks = np.concatenate([[0.0], np.cumsum([s.length_m for s in config.sections])])
    length = breaks[-1]
    points = set(np.round(breaks, 12))
    for position_m in positions:
        points.add(round(min(max(position_m, 0.0), length), 12))
    key_points = _merge_close_points(sorted(points), _MIN_ELEMENT_FRACTION * length)
    nodes = [key_points[0]]
    section_of_element = []
    for a, b in zip(key_points[:-1], key_points[1:], strict=True):
        sec = int(np.searchsorted(breaks, 0.5 * (a + b), side="right") - 1)
        sec = min(sec, len(config.sections) - 1)
        section = config.sections[sec]
        min_n = int(np.ceil(section.n_elements * (b - a) / section.length_m - 1e-9))
        n = max(1, min_n, int(np.ceil((b - a) / config.max_element_length_m - 1e-9)))
        for j in range(1, n + 1):
            nodes.append(a + (b - a) * j / n)
            section_of_element.append(sec)
    return np.array(nodes), section_of_element


@functools.lru_cache(maxsize=64)
def _shaft_matrices(sections, nodes_bytes: bytes, section_of_element: tuple):
    """(M, K, G) of the shaft elements alone (read-only), summed element by element in
    mesh order: the arrays :class:`RotorModel` starts from before adding the components."""
    nodes = np.frombuffer(nodes_bytes, dtype=float)
    n_dof = DOF_PER_NODE * nodes.size
    M = np.zeros((n_dof, n_dof))
    K = np.zeros_like(M)
    G = np.zeros_like(M)
    for e, sec_index in enumerate(section_of_element):
        sec = sections[sec_index]
        length = nodes[e + 1] - nodes[e]
        idx = slice(DOF_PER_NODE * e, DOF_PER_NODE * e + 8)
        tubes = [(sec.outer_diameter_m, sec.inner_diameter_m, sec.material)]
        tubes += [(ly.outer_diameter_m, ly.inner_diameter_m, ly.material) for ly in sec.layers]
        for do, di, material in tubes:
            me, ke, ge = timoshenko_element(length, do, di, material)
            M[idx, idx] += me
            K[idx, idx] += ke
            G[idx, idx] += ge
    for A in (M, K, G):
        A.flags.writeable = False
    return M, K, G


class RotorModel:
    """Assembled second-order FE model of a :class:`RotorConfig`.

    Attributes
    ----------
    config : RotorConfig
    nodes_m : (n_nodes,) ndarray
        Axial node positions in m.
    M, K, G, D : (n_dof, n_dof) ndarrays
        Mass (kg), stiffness (N/m; includes bearings), gyroscopic (per rad/s of
        spin) and damping (N s/m; modal damping plus bearing damping).
    Bq : (n_dof, n_u) ndarray
        Actuator force per volt (N/V), columns ordered as :attr:`actuator_names`.
    Cq : (n_y, n_dof) ndarray
        Displacement sensor rows (m per m), ordered as ``config.sensors``.
    """

    def __init__(self, config: RotorConfig):
        self.config = config
        self.nodes_m, self._section_of_element = _mesh(config)
        n_nodes = self.nodes_m.size
        self.n_dof = DOF_PER_NODE * n_nodes
        # the shaft's matrices depend on the sections and the mesh only (the same for every
        # varied rig of a family): memoised, copied, then the components added as always
        M, K, G = (A.copy() for A in _shaft_matrices(
            config.sections, self.nodes_m.tobytes(), tuple(self._section_of_element)))
        for disc in config.discs:
            md, gd = rigid_disc_matrices(
                disc.mass_kg, disc.polar_inertia_kg_m2, disc.diametral_inertia_kg_m2
            )
            idx = self._node_slice(disc.position_m)
            M[idx, idx] += md
            G[idx, idx] += gd
        C_bearing = np.zeros_like(M)
        for brg in self.all_bearings:
            tdof = self._node_dofs(brg.position_m)[:2]
            K[np.ix_(tdof, tdof)] += brg.stiffness
            C_bearing[np.ix_(tdof, tdof)] += brg.damping
            M[tdof, tdof] += brg.mass_kg
        self.M, self.K, self.G = M, K, G
        self.D_bearing = C_bearing
        self.D = self._modal_damping() + C_bearing

        actuator_cols = []
        self.actuator_names: list[str] = []
        self.max_voltage_v: list[float] = []
        for ab in config.active_bearings:
            for direction in DIRECTIONS:
                col = np.zeros(self.n_dof)
                col[self._node_dofs(ab.position_m)[_DIR_INDEX[direction]]] = ab.force_per_volt
                actuator_cols.append(col)
                self.actuator_names.append(f"{ab.name}_{direction}")
                self.max_voltage_v.append(ab.max_voltage_v)
        self.Bq = np.array(actuator_cols).T.reshape(self.n_dof, len(actuator_cols))
        self.Cq = self._sensor_rows(config)

    def _sensor_rows(self, config: RotorConfig) -> np.ndarray:
        """``Cq``: the displacement rows of the sensors, memoised by mesh and sensor layout
        (every varied rig of a family shares both; the same function of the same inputs, so
        the same bits). A fresh copy per model (a model's arrays are its own)."""
        sensors = tuple((s.position_m, s.direction) for s in config.sensors)
        key = (self.nodes_m.tobytes(), self.n_dof, config.length_m, sensors)
        rows = _SENSOR_ROWS.get(key)
        if rows is None:
            rows = np.array([self.displacement_row(z, d) for z, d in sensors]).reshape(
                len(sensors), self.n_dof)
            if len(_SENSOR_ROWS) > 128:
                _SENSOR_ROWS.clear()
            _SENSOR_ROWS[key] = rows
        return rows.copy()

    # -- components ---------------------------------------------------------------------
    @property
    def all_bearings(self) -> list[Bearing]:
        """Passive bearings plus the passive part of every active bearing."""
        return list(self.config.bearings) + [ab.as_bearing() for ab in self.config.active_bearings]

    @property
    def sensor_names(self) -> list[str]:
        return [s.name for s in self.config.sensors]

    n_inputs = axis_length("Bq", 1, "Number of actuator inputs (columns of ``Bq``).")
    n_sensors = axis_length("Cq", 0, "Number of sensors (rows of ``Cq``).")

    def disc(self, name_or_index: str | int) -> Disc:
        """Disc by name or index."""
        if isinstance(name_or_index, (int, np.integer)):
            check_int("disc index", name_or_index, 0, len(self.config.discs) - 1)
            return self.config.discs[name_or_index]
        names = [d.name for d in self.config.discs]
        check_choice("disc", name_or_index, names)
        return self.config.discs[names.index(name_or_index)]

    # -- geometry helpers ---------------------------------------------------------------
    def _check_position(self, position_m: float, what: str = "position_m") -> float:
        length = self.config.length_m
        _check_on_shaft(position_m, length, "", what)
        return float(min(position_m, length))

    def node_index(self, position_m: float) -> int:
        """Index of the node at ``position_m``.

        The position must coincide with a node to within the mesher's merge distance
        (``1e-5`` of the shaft length, at least 1e-9 m): key points closer than that share a node.
        """
        z = self._check_position(position_m)
        i = int(np.argmin(np.abs(self.nodes_m - z)))
        if abs(self.nodes_m[i] - z) > max(1e-9, _MIN_ELEMENT_FRACTION * self.config.length_m):
            raise ValueError(f"position_m={position_m} is not a node of the mesh")
        return i

    def _node_dofs(self, position_m: float) -> np.ndarray:
        i = self.node_index(position_m)
        return np.arange(DOF_PER_NODE * i, DOF_PER_NODE * i + DOF_PER_NODE)

    def _node_slice(self, position_m: float) -> slice:
        i = self.node_index(position_m)
        return slice(DOF_PER_NODE * i, DOF_PER_NODE * (i + 1))

    def _interpolation(self, position_m: float) -> tuple[int, np.ndarray]:
        """Element index and Hermite weights of the point ``position_m``."""
        z = self._check_position(position_m)
        e = int(
            np.clip(np.searchsorted(self.nodes_m, z, side="right") - 1, 0, self.nodes_m.size - 2)
        )
        length = self.nodes_m[e + 1] - self.nodes_m[e]
        return e, hermite_shape_functions((z - self.nodes_m[e]) / length, length)

    def displacement_row(self, position_m: float, direction: str) -> np.ndarray:
        """Row vector r with ``r @ q`` = displacement (m) in ``direction`` at ``position_m``."""
        check_choice("direction", direction, DIRECTIONS)
        e, N = self._interpolation(position_m)
        row = np.zeros(self.n_dof)
        d = _DIR_INDEX[direction]
        base = DOF_PER_NODE * e
        row[[base + d, base + 2 + d, base + 4 + d, base + 6 + d]] = N
        return row

    def point_force_matrix(self, position_m: float) -> np.ndarray:
        """(n_dof, 2) consistent nodal load of unit forces in x and y at ``position_m`` (m)."""
        return np.column_stack(
            [self.displacement_row(position_m, "x"), self.displacement_row(position_m, "y")]
        )

    def unbalance_distribution(self, unbalances) -> np.ndarray:
        """(n_dof, 2) force distribution E_q of a set of point unbalances.

        The total unbalance force is ``E_q @ w(t)`` with the two scalar signals

        .. math::

            w_1 = \\dot\\phi^2 \\cos\\phi + \\ddot\\phi \\sin\\phi, \\qquad
            w_2 = \\dot\\phi^2 \\sin\\phi - \\ddot\\phi \\cos\\phi

        (phi the rotation angle in rad). For one unbalance ``U = a + i b`` (kg m)
        at a point with force locator P = [P_x, P_y], ``E_q = [a P_x + b P_y,
        -b P_x + a P_y]``; the columns add over unbalances. So any layout of
        unbalances is a 2-column disturbance at every speed.
        """
        E = np.zeros((self.n_dof, 2))
        for ub in unbalances:
            P = self.point_force_matrix(ub.position_m)
            a, b = ub.complex_kg_m.real, ub.complex_kg_m.imag
            E[:, 0] += a * P[:, 0] + b * P[:, 1]
            E[:, 1] += -b * P[:, 0] + a * P[:, 1]
        return E

    # -- modal quantities ---------------------------------------------------------------
    def undamped_modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Non-rotating undamped modes of the symmetric part of K.

        Returns ``(omega_rad_s, Phi)`` sorted ascending, Phi mass-normalised
        (``Phi.T M Phi = I``). When the x-z and y-z planes are uncoupled (no
        cross-coupled bearings), each plane is solved separately so that every
        mode is purely x or purely y (x first in a degenerate pair); this makes
        the modal basis, and so the reduced models, deterministic.
        """
        if getattr(self, "_modes", None) is not None:
            return self._modes
        Ks = 0.5 * (self.K + self.K.T)
        xdofs, ydofs = plane_dofs(self.n_dof)
        coupled = (
            np.abs(Ks[np.ix_(xdofs, ydofs)]).max() > 0.0
            or np.abs(self.M[np.ix_(xdofs, ydofs)]).max() > 0.0
        )
        self._mode_planes = None
        if coupled:
            w2, phi = sla.eigh(Ks, self.M)
        else:
            parts = []
            # the finite check of scipy's eigh once for the whole matrices (same error)
            if not (np.isfinite(Ks).all() and np.isfinite(self.M).all()):
                raise ValueError("array must not contain infs or NaNs")
            for plane, dofs in enumerate((xdofs, ydofs)):
                lam, vec = sla.eigh(Ks[np.ix_(dofs, dofs)], self.M[np.ix_(dofs, dofs)],
                                    check_finite=False)
                full = np.zeros((self.n_dof, dofs.size))
                full[dofs] = vec
                parts.append((lam, np.full(lam.size, plane), full))
            w2 = np.concatenate([p[0] for p in parts])
            plane_id = np.concatenate([p[1] for p in parts])
            phi = np.hstack([p[2] for p in parts])
            # round so that numerically equal x/y pairs keep x before y
            order = np.lexsort((plane_id, np.round(w2 / max(w2.max(), 1.0), 10)))
            w2, phi = w2[order], phi[:, order]
            plane_id = plane_id[order]
            # each mode lives on one plane (exact zeros on the other): _modal_damping's
            # products by plane blocks
            self._mode_planes = ((xdofs, np.flatnonzero(plane_id == 0)),
                                 (ydofs, np.flatnonzero(plane_id == 1)))
        # deterministic sign: largest-magnitude entry positive
        flip = np.sign(phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])])
        phi = phi * np.where(flip == 0, 1.0, flip)
        omega = np.sqrt(np.clip(w2, 0.0, None))
        if getattr(self, "_read_only", False):
            omega.flags.writeable = phi.flags.writeable = False
        self._modes = (omega, phi)
        return self._modes

    #: Arrays frozen by :meth:`make_read_only`.
    _SHARED_ARRAYS = ("nodes_m", "M", "K", "G", "D_bearing", "D", "Bq", "Cq")

    def make_read_only(self) -> "RotorModel":
        """Set ``writeable=False`` on the model's arrays (and cached modes); return the model.

        For models shared between users (cached truth models, the design kits' nominal
        model): writing into one of their arrays then raises instead of silently changing
        every other user's model. Derived arrays (e.g. ``A(omega)``) are new and writeable.
        """
        self._read_only = True
        for name in self._SHARED_ARRAYS:
            getattr(self, name).flags.writeable = False
        for arr in getattr(self, "_modes", None) or ():
            arr.flags.writeable = False
        return self

    def _modal_damping(self) -> np.ndarray:
        zeta = self.config.modal_damping_ratio
        if zeta == 0.0:
            return np.zeros_like(self.M)
        self._modes = None
        omega, phi = self.undamped_modes()
        d = 2.0 * zeta * omega
        planes = getattr(self, "_mode_planes", None)
        if planes is not None and plane_block_products_exact(self.n_dof):
            # uncoupled planes: M phi and (M phi) d (M phi)^T by plane blocks (every term
            # left out is an exact zero; a quarter of the operations, the same bits where
            # the probe says so), the x-y blocks exact zeros as before
            D = np.zeros_like(self.M)
            for dofs, modes in planes:
                B = self.M[np.ix_(dofs, dofs)] @ phi[np.ix_(dofs, modes)]
                D[np.ix_(dofs, dofs)] = (B * d[modes]) @ B.T
            return D
        MP = self.M @ phi
        # columns scaled instead of a product with a diagonal matrix: the same numbers
        # (every other term of that product is an exact zero), one n^3 product fewer
        return (MP * d) @ MP.T

    def natural_frequencies_hz(self, n: int | None = None) -> np.ndarray:
        """Non-rotating undamped lateral natural frequencies in Hz, ascending (x/y pairs twice)."""
        omega = self.undamped_modes()[0]
        f = omega / (2.0 * np.pi)
        return f if n is None else f[:n]

    def summary(self) -> dict:
        """Plain-dict description of the components (SI units)."""
        return {
            "length_m": self.config.length_m,
            "n_nodes": int(self.nodes_m.size),
            "n_dof": int(self.n_dof),
            "discs": [dataclasses.asdict(d) for d in self.config.discs],
            "bearings": [dataclasses.asdict(b) for b in self.config.bearings],
            "active_bearings": [dataclasses.asdict(b) for b in self.config.active_bearings],
            "sensors": [
                {
                    "name": s.name,
                    "axial_position_m": round(s.position_m, 9),
                    "direction": s.direction,
                }
                for s in self.config.sensors
            ],
        }
