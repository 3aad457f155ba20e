"""ROSS rotor files (the .toml of ``ross.Rotor.save``) read without ROSS, and rigs from them.

:func:`read_ross_file` parses the file with :mod:`tomllib` (data only: no code runs) and
converts it with the same rules as :func:`~rotorfdi_bench.physics.ross_interop.config_from_ross`
(shaft elements, stacked layers, discs, bearings and seals; see that module). Speed-dependent
coefficients are evaluated at ``speed_rad_s`` exactly as ROSS does: a table of more than
three points through ``scipy.interpolate.UnivariateSpline(frequency, values)`` (cubic,
default smoothing), two or three points by ``interp1d`` of degree n - 1, a single value as
a constant; extrapolated outside the table. With the ``ross`` extra installed the result
equals ``config_from_ross(ross.Rotor.load(path), speed_rad_s)`` (tested); without it the
benchmark can still use ROSS rotor files.

:func:`ross_rig_config` turns such a rotor into a benchmark rig: x/y displacement sensor
pairs at given planes (named ``s1, s2, ...`` as on the paper rig), one piezo actuator pair
(an :class:`~rotorfdi_bench.physics.components.ActiveBearing` of the given stack stiffness,
no preload, at the given position) and the first and last disc (by position) renamed
``"left"`` and ``"right"`` (the names the fault library and the detectors use).
:data:`BUNDLED_ROSS_ROTORS` names rotor files shipped with the package
(``"ross_rotor_example"``: ROSS's ``rotor_example()`` saved by ROSS 2.3).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from importlib import resources
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import tomllib

from ..utils.validation import check_nonnegative, check_positive
from .components import ActiveBearing, Sensor
from .ross_interop import config_from_ross
from .rotor import RotorConfig

__all__ = ["BUNDLED_ROSS_ROTORS", "resolve_ross_file", "read_ross_file", "ross_rig_config"]

#: Rotor files shipped as package data (name -> file in rotorfdi_bench/physics/data).
BUNDLED_ROSS_ROTORS = {"ross_rotor_example": "ross_rotor_example.toml"}

_COEFFICIENTS = ("kxx", "kyy", "kxy", "kyx", "cxx", "cyy", "cxy", "cyx", "mxx", "myy", "mxy",
                 "myx")


def resolve_ross_file(name_or_path: str) -> Path:
    """Path of a bundled rotor (:data:`BUNDLED_ROSS_ROTORS`) or of an existing file."""
    if name_or_path in BUNDLED_ROSS_ROTORS:
        ref = resources.files("rotorfdi_bench.physics") / "data" / BUNDLED_ROSS_ROTORS[name_or_path]
        return Path(str(ref))
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(f"rig_file must be one of {sorted(BUNDLED_ROSS_ROTORS)} or an existing "
                         f"ROSS rotor file (.toml), got {name_or_path!r}")
    return path


def _interpolant(frequency, values):
    """ROSS's coefficient interpolation (see the module docstring)."""
    values = [float(v) for v in (values if isinstance(values, list) else [values])]
    if len(values) == 1:
        return lambda f: values[0]
    freq = np.asarray(frequency, dtype=float)
    if freq.shape != (len(values),):
        raise ValueError(f"a coefficient table has {len(values)} values for {freq.size} "
                         "frequencies")
    from scipy import interpolate  # here: importing it costs 0.4 s (speed tables only)

    if len(values) > 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return interpolate.UnivariateSpline(freq, values)
    return interpolate.interp1d(freq, values, kind=len(values) - 1, fill_value="extrapolate")


class _FileBearing(SimpleNamespace):
    """A bearing or seal table of a ROSS file with ROSS's K/C/M(frequency) methods."""

    def _matrix(self, prefix, frequency):
        f = self._f
        return np.array([[f[prefix + "xx"](frequency), f[prefix + "xy"](frequency), 0.0],
                         [f[prefix + "yx"](frequency), f[prefix + "yy"](frequency), 0.0],
                         [0.0, 0.0, 0.0]], dtype=float)

    def K(self, frequency):  # noqa: N802 - ROSS's method names
        return self._matrix("k", frequency)

    def C(self, frequency):  # noqa: N802
        return self._matrix("c", frequency)

    def M(self, frequency):  # noqa: N802
        return self._matrix("m", frequency)


def _element(kind: str, data: dict, material: dict | None):
    if kind == "ShaftElement":
        el = dict(data)
        el.setdefault("idr", el.get("idl"))
        el.setdefault("odr", el.get("odl"))
        if material is None:
            raise ValueError(f"shaft element {data.get('tag')!r} has no material table")
        el["material"] = SimpleNamespace(name=material.get("name", "material"),
                                         E=material["E"], G_s=material["G_s"],
                                         rho=material["rho"])
        return SimpleNamespace(ross_kind=kind, **el)
    if kind == "DiskElement":
        return SimpleNamespace(ross_kind=kind, n=data["n"], m=data["m"], Id=data["Id"],
                               Ip=data["Ip"], tag=data.get("tag"))
    if kind in ("BearingElement", "SealElement"):
        freq = data.get("frequency")
        f = {}
        for name in _COEFFICIENTS:
            f[name] = _interpolant(freq, data.get(name, 0.0))
        return _FileBearing(ross_kind=kind, n=data["n"], n_link=data.get("n_link"),
                            tag=data.get("tag"), _f=f)
    raise ValueError(f"ROSS element type {kind!r} is not supported (shaft, disk, bearing and "
                     "seal elements only)")


def read_ross_file(path: str | Path, speed_rad_s: float = 0.0, **kwargs) -> RotorConfig:
    """:class:`RotorConfig` of a ROSS rotor file, without ROSS; keywords as
    :func:`~rotorfdi_bench.physics.ross_interop.config_from_ross`."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"cannot read the ROSS rotor file {str(path)!r}: {exc}") from None
    shaft, disks, bearings = [], [], []
    for key, table in data.items():
        if key in ("parameters", "ross_version") or key.startswith("_") or not isinstance(
                table, dict):
            continue
        kind = key.split("_", 1)[0]
        el = _element(kind, {k: v for k, v in table.items() if k != "material"},
                      table.get("material"))
        {"ShaftElement": shaft, "DiskElement": disks}.get(kind, bearings).append(el)
    if not shaft:
        raise ValueError(f"the ROSS rotor file {str(path)!r} has no shaft elements")
    rotor = SimpleNamespace(shaft_elements=shaft, disk_elements=disks, bearing_elements=bearings,
                            point_mass_elements=[], tag=path.stem)
    return config_from_ross(rotor, speed_rad_s, **kwargs)


@functools.lru_cache(maxsize=32)
def ross_rig_config(
    rig_file: str,
    sensor_planes_m: tuple[float, ...],
    actuator_position_m: float,
    actuator_stiffness_n_m: float,
    coefficient_speed_rad_s: float,
    modal_damping_ratio: float,
) -> RotorConfig:
    """Benchmark rig from a ROSS rotor file (see the module docstring); cached.

    Parameters
    ----------
    rig_file : str
        A name of :data:`BUNDLED_ROSS_ROTORS` or a path.
    sensor_planes_m : tuple of float
        Axial positions (m) of the x/y sensor pairs.
    actuator_position_m : float
        Axial position (m) of the piezo actuator pair.
    actuator_stiffness_n_m : float
        Its stack stiffness per direction (N/m, > 0); it adds to the rotor's supports.
    coefficient_speed_rad_s : float
        Speed (rad/s) at which speed-dependent bearing coefficients are evaluated.
    modal_damping_ratio : float
        Modal damping of the rig, in [0, 1).
    """
    check_positive("actuator_stiffness_n_m", actuator_stiffness_n_m, "N/m")
    check_nonnegative("coefficient_speed_rad_s", coefficient_speed_rad_s, "rad/s")
    sensors = []
    for p, z in enumerate(sensor_planes_m):
        for d, direction in enumerate(("x", "y")):
            sensors.append(Sensor(f"s{2 * p + d + 1}", float(z), direction))
    actuator = ActiveBearing(float(actuator_position_m), float(actuator_stiffness_n_m), 0.0,
                             name="active_bearing")
    cfg = read_ross_file(resolve_ross_file(rig_file), coefficient_speed_rad_s,
                         modal_damping_ratio=modal_damping_ratio, sensors=tuple(sensors),
                         active_bearings=(actuator,), name=f"ross:{Path(rig_file).stem}")
    if len(cfg.discs) < 2:
        raise ValueError(f"rig_file {rig_file!r}: a benchmark rig needs at least two discs "
                         f"(the 'left' and 'right' fault stations), got {len(cfg.discs)}")
    order = sorted(range(len(cfg.discs)), key=lambda i: cfg.discs[i].position_m)
    names = {order[0]: "left", order[-1]: "right"}
    discs = tuple(dataclasses.replace(d, name=names.get(i, d.name))
                  for i, d in enumerate(cfg.discs))
    return cfg.replace(discs=discs)
