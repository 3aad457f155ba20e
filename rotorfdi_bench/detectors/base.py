"""Detector contract (scikit-learn style) and detection results.

Every detector is a residual generator plus the shared residual evaluation of
:mod:`rotorfdi_bench.detectors.evaluation`:

* ``__init__(**params)`` stores parameters only (no work, no validation beyond types);
* ``fit(kit)`` designs from a design kit (only the API of the
  :class:`~rotorfdi_bench.detectors.kit.DesignKit` Protocol) and fits the evaluator
  (speed table on the kit's fault-free recordings, threshold on
  ``kit.calibration_episodes``: fault-free, never test data); returns ``self``. Fitting
  is deterministic;
* ``reset()`` starts a new episode; ``update(frame)`` processes a block of samples and
  returns ``(score, alarm)`` = (largest score in the block, any alarm in the block);
* ``score(recording)`` processes a whole episode and returns a :class:`DetectionResult`
  whose per-sample alarms equal those of streaming ``reset()`` + ``update(frame)``; its
  residuals and scores equal the streamed ones to 1e-12 relative, **not bit for bit**
  (the built-in generators are block-lifted: sums are grouped by block, so different
  block boundaries round differently);
  ``decision_function(recording)`` (its scores) and ``predict(recording)`` (its alarms)
  are the scikit-learn style aliases;
* learned attributes end in ``_``: ``threshold_``, ``design_info_``, ``evaluator_``;
* the evaluation is the component parameter ``evaluator`` (nested parameters
  ``evaluator__window_s``, ...).

Detectors are looked up by name in :mod:`rotorfdi_bench.detectors.registry`.
"""

from __future__ import annotations

import copy
import inspect
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from ..episodes.recording import Frame, Recording
from .evaluation import ResidualEvaluator
from .kit import DesignKit

__all__ = ["BaseDetector", "DetectionResult"]


@dataclass
class DetectionResult:
    """Per-sample output of :meth:`BaseDetector.score`.

    Attributes
    ----------
    scores : (n,) ndarray
        Evaluation score per sample (normalised windowed RMS, or CUSUM statistic).
    alarms : (n,) bool ndarray
        ``scores > threshold`` after the warm-up.
    first_alarm_s : float
        Time (s from the episode start) of the first alarm; NaN if none.
    residuals : (n, k) ndarray or None
        Raw residual channels.
    threshold : float
    """

    scores: np.ndarray
    alarms: np.ndarray
    first_alarm_s: float
    residuals: np.ndarray | None = None
    threshold: float = float("nan")

    @property
    def alarmed(self) -> bool:
        return bool(np.any(self.alarms))


@dataclass(eq=False, repr=False)
class BaseDetector:
    """Base class: residual generation by a subclass, evaluation by a shared component.

    Subclasses declare their parameters as the fields of a
    ``@dataclass(eq=False, repr=False)`` (the generated ``__init__`` stores them and does
    nothing else, as the contract asks; ``eq=False`` keeps identity comparison and
    hashing, ``repr=False`` the ``repr`` below; class attributes without an annotation,
    such as ``name``, are not parameters) or write such an ``__init__`` by hand, and
    implement

    * ``_design(kit) -> dict``: build the residual generator, return design info;
    * ``_generator_reset()``;
    * ``_generator_process(frame) -> (k, n_r) residuals`` (stateful, block-exact).

    Notes
    -----
    Every subclass accepts the parameter ``evaluator`` (ResidualEvaluator or None) besides
    its own; it is declared here once, as a keyword-only field (a dataclass subclass
    inherits it as the last parameter of its ``__init__`` and does not declare it again;
    a hand-written ``__init__`` takes ``evaluator=None`` and stores it). It is
    the residual evaluation (normalisation, windowed RMS or CUSUM, threshold
    calibration; see :mod:`rotorfdi_bench.detectors.evaluation`). None = the
    default ``ResidualEvaluator(**evaluator_defaults)``. It is never modified: ``fit``
    works on an unfitted copy, stored as ``evaluator_`` (available to ``_design``,
    fitted after it). Its parameters are reachable as nested
    parameters, ``get_params()["evaluator__window_s"]`` and
    ``set_params(evaluator__window_s=0.02)`` (scikit-learn semantics).
    """

    name = "base"

    #: Parameters of the evaluator used when ``evaluator`` is None (a subclass may set
    #: its own defaults, e.g. a shorter window); empty = ``ResidualEvaluator()``.
    evaluator_defaults: ClassVar[Mapping[str, object]] = MappingProxyType({})

    #: The residual evaluation (None: ``ResidualEvaluator(**evaluator_defaults)``).
    evaluator: ResidualEvaluator | None = field(default=None, kw_only=True)

    # ---- scikit-learn style parameter handling ---------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p
            for p in sig.parameters
            if p != "self"
            and sig.parameters[p].kind
            not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)
        ]

    def _component(self, name: str) -> object:
        """The object behind parameter ``name`` (the default evaluator for None)."""
        value = getattr(self, name)
        if value is None and name == "evaluator":
            return ResidualEvaluator(**self.evaluator_defaults)
        return value

    def get_params(self, deep: bool = True) -> dict:
        """Constructor parameters; with ``deep`` also ``evaluator__<name>`` of the evaluator."""
        out = {name: getattr(self, name) for name in self._param_names()}
        if deep:
            for name in list(out):
                comp = self._component(name)
                if hasattr(comp, "get_params") and not isinstance(comp, type):
                    for key, value in comp.get_params(deep=True).items():
                        out[f"{name}__{key}"] = value
        return out

    def set_params(self, **params: object) -> BaseDetector:
        """Set parameters, nested ones as ``evaluator__window_s=...``; returns ``self``.

        A nested parameter is set on a copy of the component (a ``ResidualEvaluator()``
        when ``evaluator`` is None), so an evaluator shared with another detector is
        never changed behind its back.
        """
        valid = set(self._param_names())
        nested: dict[str, dict] = {}
        for key, value in params.items():
            head, sep, sub = key.partition("__")
            if head not in valid:
                raise ValueError(
                    f"unknown parameter {key!r} for {type(self).__name__}; valid: {sorted(valid)}"
                )
            if sep:
                nested.setdefault(head, {})[sub] = value
            else:
                setattr(self, key, value)
        for head, sub_params in nested.items():
            comp = self._component(head)
            if not hasattr(comp, "set_params"):
                raise ValueError(
                    f"parameter {head!r} of {type(self).__name__} has no nested parameters "
                    f"(got {sorted(sub_params)})"
                )
            comp = comp.clone() if hasattr(comp, "clone") else copy.deepcopy(comp)
            setattr(self, head, comp.set_params(**sub_params))
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params(deep=False).items())
        return f"{type(self).__name__}({args})"

    # ---- subclass hooks ------------------------------------------------------------------
    def _design(self, kit: DesignKit) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _generator_reset(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _generator_process(self, frame: Frame) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- contract ----------------------------------------------------------------------
    def _residual_of(self, rec: Recording) -> np.ndarray:
        """Residuals of a whole recording from a generator reset."""
        self._check_recording(rec)
        self._generator_reset()
        return self._generator_process(rec.frame(0, rec.n_samples))

    def fit(self, kit: DesignKit) -> BaseDetector:
        """Design from ``kit``, then fit the evaluation (speed table from kit recordings,
        threshold on the kit's fault-free calibration episodes)."""
        comp = self._component("evaluator")
        if not isinstance(comp, ResidualEvaluator):
            raise ValueError(f"evaluator must be a ResidualEvaluator or None, got {comp!r}")
        for attr in ("threshold_", "design_info_"):  # a failed refit must not look fitted
            self.__dict__.pop(attr, None)
        evaluator = comp.clone()
        t0 = time.perf_counter()
        self.sample_rate_hz_ = float(kit.sample_rate_hz)
        self.n_sensors_ = int(kit.n_sensors)
        # unfitted until fit_kit below; a design may read its parameters (warm-up, ...)
        self.evaluator_ = evaluator
        info = dict(self._design(kit))
        t_design = time.perf_counter() - t0
        evaluator.fit_kit(kit, self._residual_of)
        self.threshold_ = float(evaluator.threshold_)
        info.setdefault("design_time_s", t_design)
        info["detector"] = self.name
        info["n_sensors"] = self.n_sensors_
        info["sample_rate_hz"] = self.sample_rate_hz_
        info["n_calibration"] = int(evaluator.n_calibration_)
        info["calibration_episode_max_scores"] = [float(v) for v in evaluator.calibration_maxima_]
        info.update(evaluator.info())
        info["fit_time_s"] = time.perf_counter() - t0
        self.design_info_ = info
        self.reset()
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "threshold_"):
            raise RuntimeError(f"{type(self).__name__} is not fitted; call fit(kit) first")

    def _check_recording(self, rec: Recording) -> None:
        if abs(float(rec.sample_rate_hz) - self.sample_rate_hz_) > 1e-9 * self.sample_rate_hz_:
            raise ValueError(
                f"recording sample_rate_hz {rec.sample_rate_hz} differs from the "
                f"design sample rate {self.sample_rate_hz_}"
            )
        if rec.y.shape[1] != self.n_sensors_:
            raise ValueError(
                f"recording has {rec.y.shape[1]} sensors, the detector was "
                f"designed for {self.n_sensors_}"
            )

    def reset(self) -> None:
        """Start a new episode (clears generator and evaluation state)."""
        self._check_fitted()
        self._generator_reset()
        self.evaluator_.reset()

    def update_block(self, frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-sample ``(scores, alarms, residuals)`` of a block (streaming)."""
        self._check_fitted()
        y = np.asarray(frame.y)
        if y.ndim != 2 or y.shape[1] != self.n_sensors_:
            raise ValueError(f"frame.y must have shape (k, {self.n_sensors_}), got {y.shape}")
        r = self._generator_process(frame)
        s, a = self.evaluator_.process(r, frame.speed_rad_s)
        return s, a, r

    def update(self, frame: Frame) -> tuple[float, bool]:
        """Process one block; return (largest score in it, whether any sample alarmed)."""
        s, a, _ = self.update_block(frame)
        if s.size == 0:
            return float("nan"), False
        return float(np.max(s)), bool(np.any(a))

    def score(self, recording: Recording) -> DetectionResult:
        """Whole-episode scores and alarms (as streaming from a reset: the same alarms,
        scores equal to 1e-12 relative, not bit for bit)."""
        self._check_fitted()
        self._check_recording(recording)
        self.reset()
        s, a, r = self.update_block(recording.frame(0, recording.n_samples))
        j = int(np.argmax(a)) if a.size else 0  # the first alarm, if any
        first = float(j / recording.sample_rate_hz) if a.size and a[j] else float("nan")
        return DetectionResult(s, a, first, r, self.threshold_)

    # ---- scikit-learn style aliases ------------------------------------------------------
    def decision_function(self, recording: Recording) -> np.ndarray:
        """Per-sample scores of a whole episode (scikit-learn style alias of :meth:`score`).

        Parameters
        ----------
        recording : Recording
            The episode; its labels are stripped first (:meth:`Recording.without_truth`),
            so a labelled recording may be passed without the detector seeing them.

        Returns
        -------
        scores : (n_samples,) ndarray
            ``score(recording).scores``: the evaluation statistic (dimensionless,
            normalised windowed RMS or CUSUM) per sample; larger means more faulty.
            A sample alarms where its score exceeds ``threshold_`` after the warm-up.
        """
        return self.score(recording.without_truth()).scores

    def predict(self, recording: Recording) -> np.ndarray:
        """Per-sample alarms of a whole episode (scikit-learn style alias of :meth:`score`).

        Parameters
        ----------
        recording : Recording
            The episode; its labels are stripped first, as in :meth:`decision_function`.

        Returns
        -------
        alarms : (n_samples,) bool ndarray
            ``score(recording).alarms``: True where the score exceeds ``threshold_``
            after the warm-up; equal to streaming :meth:`update_block` from a reset.
        """
        return self.score(recording.without_truth()).alarms
