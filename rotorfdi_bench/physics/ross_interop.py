"""Conversion between ROSS rotors (ross-rotordynamics) and this package's rotor model.

ROSS (``pip install "rotorfdi-bench[ross]"``) is what many rotordynamics users model
their machines in; :func:`from_ross` turns a ``ross.Rotor`` into a
:class:`~rotorfdi_bench.physics.rotor.RotorConfig` or
:class:`~rotorfdi_bench.physics.rotor.RotorModel` and :func:`to_ross` goes the other way.
Everything else in the package works without ROSS.

Mapping
-------
- Shaft: one :class:`~rotorfdi_bench.physics.components.ShaftSection` (one Timoshenko
  element, ``n_elements=1``, no further meshing) per ROSS node pair; several ROSS shaft
  elements stacked on the same nodes (sleeves, as in ``ross.compressor_example()``)
  become :class:`~rotorfdi_bench.physics.components.ShaftLayer` objects of that section.
  ROSS and this package then use the same element matrices (cylindrical Timoshenko beam,
  shear deformation with Cowper's coefficient, rotary inertia, gyroscopic matrix), so the
  lateral FE models agree to round-off. Supported only: cylindrical elements (solid or
  hollow), ``shear_effects``, ``rotary_inertia`` and ``gyroscopic`` all true,
  ``shear_method_calc="cowper"``, no axial force or torque, no Rayleigh shaft damping
  (``alpha = beta = 0``); anything else (tapered elements included) is a ValueError that
  names the element.
- DOF: ROSS nodes carry ``[x, y, z, alpha, beta, theta]`` (alpha, beta: rotations about
  x and y); this package's ``[x, y, phi_x, phi_y]`` are slopes, ``phi_x = beta`` and
  ``phi_y = -alpha`` (:mod:`rotorfdi_bench.physics.fe`). The axial (z) and torsional
  (theta) DOF of ROSS are uncoupled from the lateral ones for cylindrical elements and
  are not modelled here (a bearing's ``kzz``/``czz``/``mzz`` are dropped).
- Discs: ``DiskElement(n, m, Id, Ip)`` -> :class:`~rotorfdi_bench.physics.components.Disc`
  at the node's position, named by the ROSS tag.
- Bearings and seals (every ``BearingElement`` subclass): the lateral 2x2 stiffness and
  damping, cross-coupling included; a ``SealElement`` becomes a
  :class:`~rotorfdi_bench.physics.components.Seal` (direct coefficients of either sign).
  **Speed-dependent coefficients** are evaluated at the simulation speed ``speed_rad_s``
  with ROSS's own interpolants: the element's ``K(frequency)``, ``C(frequency)`` and
  ``M(frequency)`` at ``frequency = speed_rad_s`` (synchronous excitation, as in
  ``Rotor.run_modal(speed)``); ROSS fits tabulated coefficients with a cubic
  ``scipy.interpolate.UnivariateSpline`` and extrapolates outside the table. The model is
  exact at that one speed: a run-up through a wide range with strongly speed-dependent
  bearings needs one model per
  speed. A bearing mass must be isotropic (``mxx = myy``, no cross terms). Bearings linked
  to support nodes (``n_link``) and point masses are not supported (ValueError).
- Damping: ROSS shafts are undamped unless Rayleigh-damped; the converted model gets
  ``modal_damping_ratio`` (default 0) on top of the bearing damping. :func:`to_ross`
  cannot express modal damping or actuators: active bearings become plain bearings with
  their passive stiffness and damping, and a non-zero modal damping ratio is dropped with
  a warning.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from ..utils.validation import check_nonnegative
from .components import Bearing, Disc, Seal, ShaftLayer, ShaftSection
from .fe import Material
from .rotor import RotorConfig, RotorModel

__all__ = [
    "ROSS_INSTALL_HINT",
    "require_ross",
    "config_from_ross",
    "from_ross",
    "load_ross_config",
    "to_ross",
    "lateral_dof_map",
]

ROSS_INSTALL_HINT = 'pip install "rotorfdi-bench[ross]"'


def require_ross():
    """Import and return the ``ross`` package, or raise ImportError naming the extra."""
    try:
        import ross  # noqa: PLC0415 - optional dependency, imported on use
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            f"ROSS interoperability needs the optional extra 'ross': {ROSS_INSTALL_HINT} "
            f"({exc})"
        ) from exc
    return ross


def _material(ross_material) -> Material:
    return Material(float(ross_material.E), float(ross_material.G_s),
                    float(ross_material.rho), name=str(ross_material.name))


def _check_shaft_element(el) -> None:
    tag = getattr(el, "tag", None)
    where = f"shaft element {tag!r} (n={el.n})"
    kind = getattr(el, "ross_kind", type(el).__name__)  # ross_kind: read from a file
    if kind != "ShaftElement":
        raise ValueError(f"{where}: element type {kind} is not supported "
                         "(only ross.ShaftElement)")
    if not (math.isclose(el.idl, el.idr, rel_tol=0, abs_tol=1e-15)
            and math.isclose(el.odl, el.odr, rel_tol=0, abs_tol=1e-15)):
        raise ValueError(
            f"{where}: tapered elements are not supported (idl={el.idl}, idr={el.idr}, "
            f"odl={el.odl}, odr={el.odr} m); split it into cylindrical elements"
        )
    for flag in ("shear_effects", "rotary_inertia", "gyroscopic"):
        if not getattr(el, flag):
            raise ValueError(f"{where}: {flag}=False is not supported (the FE model always "
                             "includes shear, rotary inertia and gyroscopic terms)")
    if el.shear_method_calc != "cowper":
        raise ValueError(f"{where}: shear_method_calc must be 'cowper', "
                         f"got {el.shear_method_calc!r}")
    for attr in ("alpha", "beta", "axial_force", "torque"):
        if float(getattr(el, attr, 0.0) or 0.0) != 0.0:
            raise ValueError(f"{where}: {attr}={getattr(el, attr)!r} is not supported "
                             "(must be 0)")


def _shaft_sections(rotor) -> tuple[ShaftSection, ...]:
    by_node: dict[int, list] = {}
    for el in rotor.shaft_elements:
        _check_shaft_element(el)
        by_node.setdefault(int(el.n), []).append(el)
    nodes = sorted(by_node)
    if nodes != list(range(len(nodes))):
        raise ValueError(f"shaft elements must cover the nodes 0..N without gaps, got {nodes}")
    sections = []
    for n in nodes:
        main, *rest = by_node[n]
        for el in rest:
            if not math.isclose(el.L, main.L, rel_tol=1e-12):
                raise ValueError(f"shaft elements stacked on node {n} must have the same "
                                 f"length, got {main.L} and {el.L} m")
        layers = tuple(ShaftLayer(float(el.odl), float(el.idl), _material(el.material))
                       for el in rest)
        sections.append(ShaftSection(float(main.L), float(main.odl), float(main.idl),
                                     _material(main.material), 1, layers))
    return tuple(sections)


def _lateral(matrix: np.ndarray) -> np.ndarray:
    """2x2 x/y block of a ROSS 3x3 (x, y, z) bearing matrix."""
    return np.asarray(matrix, dtype=float)[:2, :2]


def _bearing(el, position_m: float, speed_rad_s: float) -> Bearing:
    tag = getattr(el, "tag", None)
    if getattr(el, "n_link", None) is not None:
        raise ValueError(f"bearing {tag!r}: bearings linked to support nodes (n_link="
                         f"{el.n_link}) are not supported")
    k = _lateral(el.K(speed_rad_s))
    c = _lateral(el.C(speed_rad_s))
    m = _lateral(el.M(speed_rad_s))
    if m[0, 1] != 0.0 or m[1, 0] != 0.0 or not math.isclose(m[0, 0], m[1, 1], rel_tol=1e-12):
        raise ValueError(f"bearing {tag!r}: only an isotropic bearing mass is supported "
                         f"(mxx = myy, mxy = myx = 0), got {m.tolist()} kg")
    # a ROSS seal may have negative direct coefficients (also by extrapolation)
    kind = getattr(el, "ross_kind", type(el).__name__)
    cls = Seal if kind == "SealElement" else Bearing
    return cls(position_m, k[0, 0], k[1, 1], k[0, 1], k[1, 0],
               c[0, 0], c[1, 1], c[0, 1], c[1, 0], mass_kg=float(m[0, 0]),
               name=str(tag if tag is not None else f"bearing_{el.n}"))


def config_from_ross(
    rotor,
    speed_rad_s: float = 0.0,
    *,
    modal_damping_ratio: float = 0.0,
    sensors=(),
    active_bearings=(),
    name: str | None = None,
) -> RotorConfig:
    """:class:`RotorConfig` of a ``ross.Rotor`` (see the module docstring for the mapping).

    Parameters
    ----------
    rotor : ross.Rotor
        The ROSS rotor (a ``CoAxialRotor`` is not supported).
    speed_rad_s : float
        Spin speed in rad/s (>= 0) at which speed-dependent bearing and seal coefficients
        are evaluated (ROSS's interpolants at frequency = speed).
    modal_damping_ratio : float
        Modal damping added to the undamped non-rotating modes, in [0, 1) (ROSS shafts
        are undamped; default 0).
    sensors, active_bearings : tuples
        Extra components of this package (ROSS has no counterpart). A sensor or an
        actuator away from a ROSS node adds a node, which refines the mesh slightly.
    name : str, optional
        Config name; default the ROSS tag.
    """
    check_nonnegative("speed_rad_s", speed_rad_s, "rad/s")
    if type(rotor).__name__ == "CoAxialRotor":
        raise ValueError("rotor: ross.CoAxialRotor is not supported (one shaft only)")
    if getattr(rotor, "point_mass_elements", None):
        raise ValueError("rotor: point masses (support structures) are not supported")
    sections = _shaft_sections(rotor)
    positions = np.concatenate([[0.0], np.cumsum([s.length_m for s in sections])])
    discs = tuple(
        Disc(float(positions[int(d.n)]), float(d.m), float(d.Ip), float(d.Id),
             name=str(d.tag if d.tag is not None else f"disc_{d.n}"))
        for d in rotor.disk_elements
    )
    bearings = tuple(_bearing(b, float(positions[int(b.n)]), float(speed_rad_s))
                     for b in rotor.bearing_elements)
    return RotorConfig(
        sections=sections,
        discs=discs,
        bearings=bearings,
        active_bearings=tuple(active_bearings),
        sensors=tuple(sensors),
        modal_damping_ratio=modal_damping_ratio,
        # one FE element per ROSS element: the mesher only adds nodes at components
        max_element_length_m=float(positions[-1]),
        name=str(name or getattr(rotor, "tag", None) or "ross-rotor"),
    )


def from_ross(rotor, speed_rad_s: float = 0.0, **kwargs) -> RotorModel:
    """Assembled :class:`RotorModel` of a ``ross.Rotor``; keywords as :func:`config_from_ross`."""
    return config_from_ross(rotor, speed_rad_s, **kwargs).build()


def load_ross_config(path: str | Path, speed_rad_s: float = 0.0, **kwargs) -> RotorConfig:
    """:class:`RotorConfig` of a rotor file written by ROSS's ``Rotor.save`` (.toml or .json).

    Needs the ``ross`` extra (the file is read by ``ross.Rotor.load``); keywords as
    :func:`config_from_ross`.
    """
    ross = require_ross()
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"ROSS rotor file {str(path)!r} does not exist")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # version notes of older files
        rotor = ross.Rotor.load(path)
    return config_from_ross(rotor, speed_rad_s, **kwargs)


def _ross_material(ross, material: Material):
    name = str(material.name).replace(" ", "_") or "material"
    return ross.Material(name=name, rho=material.density_kg_m3,
                         E=material.youngs_modulus_pa, G_s=material.shear_modulus_pa)


def to_ross(model: RotorModel | RotorConfig):
    """``ross.Rotor`` of a :class:`RotorModel` (or :class:`RotorConfig`).

    One ROSS shaft element per FE element (plus one per :class:`ShaftLayer`), discs at
    their nodes, every bearing (the passive part of an active bearing) with its 2x2
    stiffness and damping and an isotropic bearing mass. Sensors, actuators and modal
    damping have no ROSS counterpart (a non-zero modal damping ratio is dropped with a
    UserWarning).
    """
    ross = require_ross()
    if isinstance(model, RotorConfig):
        model = model.build()
    config = model.config
    if config.modal_damping_ratio != 0.0:
        warnings.warn(f"to_ross: modal_damping_ratio={config.modal_damping_ratio} has no "
                      "ROSS counterpart and is dropped", UserWarning, stacklevel=2)
    materials: dict[Material, object] = {}

    def mat(m: Material):
        if m not in materials:
            materials[m] = _ross_material(ross, m)
        return materials[m]

    shaft = []
    for e, sec_index in enumerate(model._section_of_element):
        sec = config.sections[sec_index]
        length = float(model.nodes_m[e + 1] - model.nodes_m[e])
        tubes = [(sec.outer_diameter_m, sec.inner_diameter_m, sec.material)]
        tubes += [(ly.outer_diameter_m, ly.inner_diameter_m, ly.material) for ly in sec.layers]
        for do, di, material in tubes:
            shaft.append(ross.ShaftElement(
                L=length, idl=di, odl=do, material=mat(material), n=e,
                shear_effects=True, rotary_inertia=True, gyroscopic=True,
                shear_method_calc="cowper",
            ))
    disks = [ross.DiskElement(n=model.node_index(d.position_m), m=d.mass_kg,
                              Id=d.diametral_inertia_kg_m2, Ip=d.polar_inertia_kg_m2,
                              tag=d.name)
             for d in config.discs]
    tags = {}
    bearings = []
    for b in model.all_bearings:
        # ROSS identifies elements by tag: make them unique
        tag = b.name if b.name not in tags else f"{b.name}_{tags[b.name]}"
        tags[b.name] = tags.get(b.name, 0) + 1
        element = ross.SealElement if isinstance(b, Seal) else ross.BearingElement
        bearings.append(element(
            n=model.node_index(b.position_m), kxx=b.kxx, kyy=b.kyy, kxy=b.kxy, kyx=b.kyx,
            cxx=b.cxx, cyy=b.cyy, cxy=b.cxy, cyx=b.cyx, mxx=b.mass_kg, myy=b.mass_kg,
            tag=tag,
        ))
    return ross.Rotor(shaft, disks, bearings, tag=config.name)


def lateral_dof_map(n_nodes: int, ross_dof_per_node: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Indices and signs that map ROSS DOF onto this package's lateral DOF.

    Returns ``(index, sign)`` of length ``4 n_nodes`` with ``q_ours = sign * q_ross[index]``:
    per node ``x = x``, ``y = y``, ``phi_x = beta``, ``phi_y = -alpha`` (ROSS 6-DOF nodes
    ``[x, y, z, alpha, beta, theta]``; 4-DOF nodes ``[x, y, alpha, beta]``).
    """
    if ross_dof_per_node == 6:
        local, sign = np.array([0, 1, 4, 3]), np.array([1.0, 1.0, 1.0, -1.0])
    elif ross_dof_per_node == 4:
        local, sign = np.array([0, 1, 3, 2]), np.array([1.0, 1.0, 1.0, -1.0])
    else:
        raise ValueError(f"ross_dof_per_node must be 4 or 6, got {ross_dof_per_node!r}")
    base = ross_dof_per_node * np.repeat(np.arange(n_nodes), 4)
    return base + np.tile(local, n_nodes), np.tile(sign, n_nodes)

