"""Fault detectors (paper Secs. 3-4) and baselines, behind one scikit-learn style contract.

Built-in detectors (see :func:`get_detector`):

``uio``       unknown input observer on the zero-speed model (gyroscopic effect as unknown input)
``mmp``       model-matching observer (gyroscopic effect as model uncertainty, LMIs)
``observer``  Kalman residual on the zero-speed model, no decoupling (baseline)
``signal``    synchronous 1x amplitude/phase against a healthy reference (baseline)
``oracle``    speed-scheduled observer with the modelled gyroscopic matrix (upper reference)

Detectors import the physics, the recording types and the design kit API only, never
the Gymnasium environments.
"""

from __future__ import annotations

from .base import (
    BUILTIN_DETECTORS,
    ENTRY_POINT_GROUP,
    BaseDetector,
    DetectionResult,
    available_detectors,
    get_detector,
)
from .evaluation import ResidualEvaluator, calibrate_threshold

__all__ = [
    "BaseDetector",
    "DetectionResult",
    "get_detector",
    "available_detectors",
    "BUILTIN_DETECTORS",
    "ENTRY_POINT_GROUP",
    "ResidualEvaluator",
    "calibrate_threshold",
    "UIODetector",
    "MMPDetector",
    "ObserverDetector",
    "SignalDetector",
    "OracleDetector",
]

_LAZY = {
    "UIODetector": "uio",
    "MMPDetector": "mmp",
    "ObserverDetector": "baselines",
    "SignalDetector": "baselines",
    "OracleDetector": "baselines",
}


def __getattr__(name):  # lazy: importing the package must not import cvxpy
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
