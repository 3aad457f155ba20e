"""Fault detectors (paper Secs. 3-4) and baselines, behind one scikit-learn style contract.

Built-in detectors (see :func:`get_detector`):

``uio``       unknown input observer on the zero-speed model (gyroscopic effect as unknown input)
``mmp``       model-matching observer (gyroscopic effect as model uncertainty, LMIs)
``observer``  Kalman residual on the zero-speed model, no decoupling (baseline)
``signal``    synchronous 1x amplitude/phase against a healthy reference (baseline)
``oracle``    speed-scheduled observer with the modelled gyroscopic matrix (upper reference)
``riccati``   the MMP's step-1 reference observer, eq. (31), on its own (Kalman-type, E from data)

Modules: :mod:`.base` (contract), :mod:`.registry` (names, entry points),
:mod:`.evaluation` (residual evaluation and threshold), :mod:`.lti` (discretisation,
filters, norms), :mod:`.numerics` (canonical pole assignment, balanced realisation),
:mod:`.estimation` (E from fault-free data), one module per detector
(:mod:`.uio`, :mod:`.mmp` package, :mod:`.riccati`, :mod:`.observer`, :mod:`.signal`,
:mod:`.oracle`) and
:mod:`.policy` (a detector as a Gymnasium policy).

Detectors import the physics, the recording types and the design kit API only, never
the Gymnasium environments.
"""

from __future__ import annotations

from .base import BaseDetector, DetectionResult
from .evaluation import ResidualEvaluator, calibrate_threshold
from .registry import (
    BUILTIN_DETECTORS,
    ENTRY_POINT_GROUP,
    available_detectors,
    get_detector,
)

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
    "RiccatiDetector",
]

_LAZY = {
    "UIODetector": "uio",
    "MMPDetector": "mmp",
    "ObserverDetector": "observer",
    "SignalDetector": "signal",
    "OracleDetector": "oracle",
    "RiccatiDetector": "riccati",
}


def __getattr__(name: str) -> type:  # lazy: importing the package must not import cvxpy
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
