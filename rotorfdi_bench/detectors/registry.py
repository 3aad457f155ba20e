"""Detector registry: built-in names, ``module:Class`` strings and entry points.

:func:`get_detector` resolves built-in names (:data:`BUILTIN_DETECTORS`),
``module:Class`` strings and entry points of the group ``rotorfdi_bench.detectors``
(:data:`ENTRY_POINT_GROUP`).
"""

from __future__ import annotations

import importlib

__all__ = [
    "get_detector",
    "available_detectors",
    "BUILTIN_DETECTORS",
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
}


def _import_user_module(module_name: str):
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


def _load_object(path: str):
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
    """Built-in names plus installed entry points."""
    return sorted(set(BUILTIN_DETECTORS) | set(_entry_points()))


def get_detector(name_or_path: str, **params):
    """Instantiate a detector by built-in name, entry-point name or ``module:Class``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the available ones) or a bad import path.
    """
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"detector must be a non-empty string, got {name_or_path!r}")
    if name_or_path in BUILTIN_DETECTORS:
        cls = _load_object(BUILTIN_DETECTORS[name_or_path])
    elif ":" in name_or_path:
        cls = _load_object(name_or_path)
    else:
        eps = _entry_points()
        if name_or_path not in eps:
            raise ValueError(
                f"unknown detector {name_or_path!r}; available: "
                f"{', '.join(available_detectors())} or 'module:Class'"
            )
        cls = eps[name_or_path].load()
    if not callable(cls):
        raise ValueError(f"{name_or_path!r} does not name a detector class")
    try:
        return cls(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for detector {name_or_path!r}: {exc}") from exc
