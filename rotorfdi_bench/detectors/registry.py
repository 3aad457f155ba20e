"""Detector registry: built-in names, entry points and ``module:Class`` plug-ins.

:func:`get_detector` resolves, in this order, built-in names
(:data:`BUILTIN_DETECTORS`), entry points of the group ``rotorfdi_bench.detectors``
(:data:`ENTRY_POINT_GROUP`) and ``module:Class`` import paths.

Trust: a name found in data (a suite file, a run directory) may only name a
*registered* detector (:func:`is_registered`); importing ``module:Class`` runs the
module's code, so it is allowed only where the user typed it (the command line,
Python code: ``allow_import=True``). Whatever an import path names must be a detector
class (:func:`check_detector_class`), never an arbitrary callable such as
``os:system``.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only
    from .base import BaseDetector

__all__ = [
    "get_detector",
    "detector_class",
    "check_detector_class",
    "is_registered",
    "available_detectors",
    "BUILTIN_DETECTORS",
    "BUILTIN_ISOLATORS",
    "ENTRY_POINT_GROUP",
]

#: Entry-point group for third-party detectors.
ENTRY_POINT_GROUP = "rotorfdi_bench.detectors"

#: Built-in detector names -> "module:Class".
BUILTIN_DETECTORS = {
    "uio": "rotorfdi_bench.detectors.uio:UIODetector",
    "mmp": "rotorfdi_bench.detectors.mmp.detector:MMPDetector",
    "observer": "rotorfdi_bench.detectors.observer:ObserverDetector",
    "signal": "rotorfdi_bench.detectors.signal:SignalDetector",
    "oracle": "rotorfdi_bench.detectors.oracle:OracleDetector",
    "riccati": "rotorfdi_bench.detectors.riccati:RiccatiDetector",
}

#: Built-in isolating detectors (a class with every alarm, issue 10) -> "module:Class";
#: resolved by name like :data:`BUILTIN_DETECTORS` (``uio-bank`` needs >= 6 sensors).
BUILTIN_ISOLATORS = {
    "uio-bank": "rotorfdi_bench.detectors.isolation.bank:UIOBankIsolator",
    "signal-iso": "rotorfdi_bench.detectors.isolation.signal_iso:SignalIsolator",
    "oracle-iso": "rotorfdi_bench.detectors.isolation.oracle_iso:OracleIsolator",
}
_BUILTIN = {**BUILTIN_DETECTORS, **BUILTIN_ISOLATORS}


def _import_user_module(module_name: str) -> ModuleType:
    """Import ``module_name``; like ``python -m``, also look in the current directory.

    Console scripts do not put the working directory on ``sys.path``, so a user's
    ``mydetectors.py`` next to them would not import; the directory is appended
    (lowest priority) only for this retry.
    """
    import os
    import sys

    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        top = module_name.split(".")[0]
        cwd = os.getcwd()
        if exc.name != top or cwd in sys.path or "" in sys.path:
            raise
        sys.path.append(cwd)
        return importlib.import_module(module_name)


def _load_object(path: str) -> object:
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"detector path must look like 'package.module:Class', got {path!r}")
    try:
        module = _import_user_module(module_name)
    except ImportError as exc:
        raise ValueError(
            f"cannot import detector module {module_name!r}: {exc} (the module must be "
            "importable: installed, on PYTHONPATH, or below the current directory)"
        ) from exc
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _entry_points() -> dict:
    from importlib.metadata import entry_points

    try:
        eps = entry_points(group=ENTRY_POINT_GROUP)
    except TypeError:  # pragma: no cover - very old importlib.metadata
        eps = entry_points().get(ENTRY_POINT_GROUP, [])
    return {ep.name: ep for ep in eps}


def available_detectors() -> list[str]:
    """Built-in names plus installed entry points.

    Returns
    -------
    list of str
        The names :func:`get_detector` accepts without an import path, sorted.
    """
    return sorted(set(_BUILTIN) | set(_entry_points()))


def is_registered(name: str) -> bool:
    """Whether ``name`` is a built-in detector or an installed entry point (no import)."""
    return isinstance(name, str) and (name in _BUILTIN or name in _entry_points())


#: Methods the runner calls on a detector (the minimum of the contract of :mod:`.base`).
_CONTRACT_METHODS = ("fit", "score")


def check_detector_class(obj: object, what: str) -> type:
    """``obj`` if it is a detector class, else a ValueError naming ``what``.

    A detector class is a :class:`~rotorfdi_bench.detectors.base.BaseDetector`
    subclass, or a class with the methods the runner calls (``fit``, ``score``).
    Functions, builtins and other callables are refused before they are called.
    """
    from .base import BaseDetector

    if isinstance(obj, type) and (
        issubclass(obj, BaseDetector)
        or all(callable(getattr(obj, m, None)) for m in _CONTRACT_METHODS)
    ):
        return obj
    kind = "a class" if isinstance(obj, type) else f"a {type(obj).__name__}"
    raise ValueError(
        f"detector {what!r} is {kind}, not a detector class: it must be a BaseDetector "
        f"subclass or a class with the methods {', '.join(_CONTRACT_METHODS)}; refused "
        "without calling it"
    )


def detector_class(name_or_path: str, *, allow_import: bool = True) -> type:
    """The detector class of a built-in name, an entry-point name or ``module:Class``.

    Parameters
    ----------
    name_or_path : str
    allow_import : bool
        Whether a ``module:Class`` path may be imported. False for names read from data
        (suite files, run directories): those may only name registered detectors.

    Raises
    ------
    ValueError
        Unknown name (the message lists the available ones), a refused or bad import
        path, or an object that is not a detector class.
    """
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"detector must be a non-empty string, got {name_or_path!r}")
    if name_or_path in _BUILTIN:  # built-in names first: nothing shadows them
        return check_detector_class(_load_object(_BUILTIN[name_or_path]), name_or_path)
    eps = _entry_points()
    if name_or_path in eps:
        return check_detector_class(eps[name_or_path].load(), name_or_path)
    if ":" not in name_or_path:
        raise ValueError(
            f"unknown detector {name_or_path!r}; available: "
            f"{', '.join(available_detectors())} or 'module:Class'"
        )
    if not allow_import:
        raise ValueError(
            f"detector {name_or_path!r}: a module:Class plug-in is imported (its code runs) "
            "only when given on the command line (--detector MODULE:CLASS), never from a "
            f"data file; registered detectors: {', '.join(available_detectors())}"
        )
    return check_detector_class(_load_object(name_or_path), name_or_path)


def get_detector(name_or_path: str, *, allow_import: bool = True, **params: object) -> BaseDetector:
    """Instantiate a detector by built-in name, entry-point name or ``module:Class``.

    Parameters
    ----------
    name_or_path : str
        A built-in name (:data:`BUILTIN_DETECTORS`), an installed entry point or a
        ``module:Class`` import path.
    allow_import : bool
        False refuses ``module:Class`` paths (see :func:`detector_class`): importing
        runs the module's code, so only names the user typed may be paths.
    **params
        Constructor parameters; names with ``__`` are nested parameters
        (``evaluator__window_s=0.02``), applied with ``set_params`` after construction.

    Returns
    -------
    BaseDetector
        The unfitted detector.

    Raises
    ------
    ValueError
        Unknown name (the message lists the available ones), a bad or refused import
        path, an object that is not a detector class, or bad parameters.
    """
    cls = detector_class(name_or_path, allow_import=allow_import)
    # nested parameters (``evaluator__window_s``) go through set_params after construction
    flat = {k: v for k, v in params.items() if "__" not in k}
    nested = {k: v for k, v in params.items() if "__" in k}
    try:
        det = cls(**flat)
    except TypeError as exc:
        raise ValueError(f"bad parameters for detector {name_or_path!r}: {exc}") from exc
    if nested:
        if not hasattr(det, "set_params"):
            raise ValueError(
                f"detector {name_or_path!r} has no set_params for the nested parameters "
                f"{sorted(nested)}"
            )
        det.set_params(**nested)
    return det
