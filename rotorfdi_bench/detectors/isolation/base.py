"""Isolating-detector contract: with every alarm, a class and per-class scores.

An isolating detector is a :class:`~rotorfdi_bench.detectors.base.BaseDetector` (its
detection - residual generator, shared evaluation, calibrated threshold - is unchanged)
with a second, causal output per sample: a *mismatch* ``m_h(k) >= 0`` for every class
``h`` it can report (``isolation_classes_``, names of
:data:`rotorfdi_bench.sim.faults.ISOLATION_CLASSES`): how badly the observed deviation
from the healthy state fits the hypothesis "fault at h" (0: perfect fit). From it

* per-class scores ``p_h(k) = exp(-m_h(k)) / sum_j exp(-m_j(k))`` (a softmax; they sum
  to 1, higher is more likely);
* the reported class ``c(k) = argmax_h p_h(k)`` (first in class order on ties) on every
  sample with an alarm, and ``""`` on samples without one.

Subclasses implement, besides the residual generator of :class:`BaseDetector`,

* ``_design_isolation(kit) -> dict`` (after ``_design``; sets ``isolation_classes_``,
  returns design info),
* ``_isolation_reset()`` and
* ``_isolation_process(frame, residuals) -> (k, C)`` mismatches (stateful, block exact:
  streaming in any block sizes equals one whole-episode call).

:meth:`IsolatingDetector.score` returns an :class:`IsolationResult`;
:meth:`IsolatingDetector.update_isolation` is its streaming form (``(score, alarm,
class)`` per block), and both agree sample for sample
(``tests/test_isolation_contract.py``). Detection-only detectors are unchanged: the
harness leaves their isolation columns empty.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...episodes.recording import Frame, Recording
from ...sim.faults import ISOLATION_CLASSES
from ..base import BaseDetector, DetectionResult

__all__ = ["IsolationResult", "IsolatingDetector", "class_scores_from_mismatch",
           "reported_classes", "check_isolation_classes"]


@dataclass
class IsolationResult(DetectionResult):
    """A :class:`DetectionResult` with the isolation output.

    Attributes
    ----------
    classes : (n,) object ndarray of str
        Class reported with the alarm at each sample (``""`` where there is no alarm).
    class_scores : (n, C) ndarray or None
        Per-class scores (sum 1 per sample), columns in ``class_names`` order.
    class_names : tuple of str
        The classes the detector can report.
    """

    classes: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=object))
    class_scores: np.ndarray | None = None
    class_names: tuple[str, ...] = ()


def check_isolation_classes(names) -> tuple[str, ...]:
    """``names`` as a tuple if every name is an isolation class and none repeats."""
    names = tuple(str(c) for c in names)
    bad = [c for c in names if c not in ISOLATION_CLASSES]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(f"isolation classes must be distinct names of ISOLATION_CLASSES "
                         f"{ISOLATION_CLASSES}, got {names!r}")
    return names


def class_scores_from_mismatch(mismatch: np.ndarray) -> np.ndarray:
    """Softmax ``exp(-m_h) / sum_j exp(-m_j)`` per row of ``mismatch`` (k, C), stable."""
    m = np.asarray(mismatch, dtype=float)
    z = -(m - m.min(axis=1, keepdims=True))
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def reported_classes(alarms: np.ndarray, class_scores: np.ndarray,
                     names: tuple[str, ...]) -> np.ndarray:
    """(k,) object array: ``names[argmax class_scores]`` where ``alarms``, else ``""``."""
    out = np.full(alarms.shape[0], "", dtype=object)
    if class_scores.shape[0]:
        best = np.asarray(names, dtype=object)[np.argmax(class_scores, axis=1)]
        out[alarms] = best[alarms]
    return out


class IsolatingDetector(BaseDetector):
    """Base class of detectors that also say where the fault is (module docstring)."""

    name = "isolating-base"

    def _design_isolation(self, kit) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _isolation_reset(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _isolation_process(self, frame: Frame, residuals: np.ndarray) -> np.ndarray:
        raise NotImplementedError  # pragma: no cover - abstract

    def fit(self, kit) -> IsolatingDetector:
        """:meth:`BaseDetector.fit`, then the isolation design (``_design_isolation``) on
        the same kit; design info gains ``isolation_classes`` and the subclass's facts."""
        self.__dict__.pop("isolation_classes_", None)
        super().fit(kit)
        info = dict(self._design_isolation(kit))
        self.isolation_classes_ = check_isolation_classes(self.isolation_classes_)
        info["isolation_classes"] = list(self.isolation_classes_)
        self.design_info_.update(info)
        self.reset()
        return self

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "isolation_classes_"):
            self._isolation_reset()

    def update_isolation_block(self, frame: Frame):
        """Per-sample ``(scores, alarms, residuals, classes, class_scores)`` of a block."""
        if not hasattr(self, "isolation_classes_"):
            raise RuntimeError(f"{type(self).__name__} is not fitted; call fit(kit) first")
        s, a, r = self.update_block(frame)
        m = np.asarray(self._isolation_process(frame, r), dtype=float)
        if m.shape != (s.shape[0], len(self.isolation_classes_)):
            raise ValueError(f"_isolation_process returned shape {m.shape}, expected "
                             f"({s.shape[0]}, {len(self.isolation_classes_)})")
        p = class_scores_from_mismatch(m)
        return s, a, r, reported_classes(a, p, self.isolation_classes_), p

    def update_isolation(self, frame: Frame) -> tuple[float, bool, str]:
        """One block: (largest score, any alarm, class of the block's last alarmed sample
        or ``""``): the streaming form of :meth:`score`."""
        s, a, _, c, _ = self.update_isolation_block(frame)
        if s.size == 0:
            return float("nan"), False, ""
        idx = np.flatnonzero(a)
        return float(np.max(s)), bool(idx.size), (str(c[idx[-1]]) if idx.size else "")

    def score(self, recording: Recording) -> IsolationResult:
        """Whole-episode detection and isolation (same as streaming from a reset)."""
        self._check_fitted()
        self._check_recording(recording)
        self.reset()
        s, a, r, c, p = self.update_isolation_block(recording.frame(0, recording.n_samples))
        idx = np.flatnonzero(a)
        first = float(idx[0] / recording.sample_rate_hz) if idx.size else float("nan")
        return IsolationResult(s, a, first, r, self.threshold_, classes=c, class_scores=p,
                               class_names=self.isolation_classes_)
