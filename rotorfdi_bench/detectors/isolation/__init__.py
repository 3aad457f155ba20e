"""Fault isolation: which fault and where (issue 10).

:mod:`.base` is the contract of an isolating detector (a class and per-class scores
with every alarm); :mod:`.subspace` the shared decision rule of the built-in isolators
(least-squares fit of the observed deviation to each hypothesis's signature subspace);
the built-in isolators are :mod:`.bank` (``uio-bank``), :mod:`.signal_iso`
(``signal-iso``) and :mod:`.oracle_iso` (``oracle-iso``).
"""

from .base import (
    IsolatingDetector,
    IsolationResult,
    class_scores_from_mismatch,
    reported_classes,
)

__all__ = ["IsolatingDetector", "IsolationResult", "class_scores_from_mismatch",
           "reported_classes"]
