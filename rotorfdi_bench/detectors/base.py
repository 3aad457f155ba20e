"""Detector contract (scikit-learn style) and detection results.

Every detector is a residual generator plus the shared residual evaluation of
:mod:`rotorfdi_bench.detectors.evaluation`:

* ``__init__(**params)`` stores parameters only (no work, no validation beyond types);
* ``fit(kit)`` designs from a :class:`~rotorfdi_bench.episodes.designkit.DesignKit` (only its
  public API) and calibrates the threshold on ``kit.calibration_episodes`` (fault-free,
  never test data); returns ``self``. Fitting is deterministic;
* ``reset()`` starts a new episode; ``update(frame)`` processes a block of samples and
  returns ``(score, alarm)`` = (largest score in the block, any alarm in the block);
* ``score(recording)`` processes a whole episode and returns a :class:`DetectionResult`
  whose per-sample alarms equal those of streaming ``reset()`` + ``update(frame)``;
* learned attributes end in ``_``: ``threshold_``, ``design_info_``, ``evaluator_``.

Detectors are looked up by name in :mod:`rotorfdi_bench.detectors.registry`.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass

import numpy as np

from ..episodes.recording import Frame, Recording
from .evaluation import ResidualEvaluator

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


class BaseDetector:
    """Base class: residual generation by a subclass, evaluation shared.

    Subclasses implement

    * ``_design(kit) -> dict``: build the residual generator, return design info;
    * ``_generator_reset()``;
    * ``_generator_process(frame) -> (k, n_r) residuals`` (stateful, block-exact).

    Common parameters (every subclass accepts them)
    -----------------------------------------------
    window_s : float
        RMS window (s).
    warmup_s : float
        No alarms before this time in an episode (s).
    target_false_alarm : float
        Per-episode false-alarm probability the threshold is calibrated to.
    evaluation : {"rms", "cusum"}
    cusum_drift : float
    n_calibration : int
        Number of fault-free calibration episodes from the kit (>= 1).
    calibration_seed : int
    """

    name = "base"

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

    def get_params(self, deep: bool = False) -> dict:
        """Constructor parameters as a dict."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params) -> "BaseDetector":
        valid = set(self._param_names())
        for key, value in params.items():
            if key not in valid:
                raise ValueError(
                    f"unknown parameter {key!r} for {type(self).__name__}; valid: {sorted(valid)}"
                )
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    def _init_evaluation(
        self,
        window_s,
        warmup_s,
        target_false_alarm,
        evaluation,
        cusum_drift,
        n_calibration,
        calibration_seed,
    ) -> None:
        self.window_s = window_s
        self.warmup_s = warmup_s
        self.target_false_alarm = target_false_alarm
        self.evaluation = evaluation
        self.cusum_drift = cusum_drift
        self.n_calibration = n_calibration
        self.calibration_seed = calibration_seed

    # ---- subclass hooks ------------------------------------------------------------------
    def _design(self, kit) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _generator_reset(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _generator_process(self, frame: Frame) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- contract ----------------------------------------------------------------------
    def fit(self, kit) -> "BaseDetector":
        """Design from ``kit`` and calibrate the threshold on its fault-free episodes."""
        if int(self.n_calibration) < 1:
            raise ValueError(f"n_calibration must be an integer >= 1, got {self.n_calibration!r}")
        t0 = time.perf_counter()
        self.sample_rate_hz_ = float(kit.sample_rate_hz)
        self.n_sensors_ = int(kit.n_sensors)
        info = dict(self._design(kit))
        t_design = time.perf_counter() - t0
        evaluator = ResidualEvaluator(
            self.window_s, self.warmup_s, self.target_false_alarm, self.evaluation, self.cusum_drift
        )
        episodes = kit.calibration_episodes(
            int(self.n_calibration), seed=int(self.calibration_seed)
        )
        residuals = []
        for rec in episodes:
            self._check_recording(rec)
            self._generator_reset()
            residuals.append(self._generator_process(rec.frame(0, rec.n_samples)))
        evaluator.fit(residuals, self.sample_rate_hz_)
        self.evaluator_ = evaluator
        self.threshold_ = float(evaluator.threshold_)
        info.setdefault("design_time_s", t_design)
        info["detector"] = self.name
        info["n_sensors"] = self.n_sensors_
        info["sample_rate_hz"] = self.sample_rate_hz_
        info["n_calibration"] = len(episodes)
        info["calibration_episode_max_scores"] = [float(v) for v in evaluator.calibration_maxima_]
        info.update(evaluator.info())
        info["fit_time_s"] = time.perf_counter() - t0
        self.design_info_ = info
        self.reset()
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "evaluator_"):
            raise RuntimeError(f"{type(self).__name__} is not fitted; call fit(kit) first")

    def _check_recording(self, rec) -> None:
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
        s, a = self.evaluator_.process(r)
        return s, a, r

    def update(self, frame: Frame) -> tuple[float, bool]:
        """Process one block; return (largest score in it, whether any sample alarmed)."""
        s, a, _ = self.update_block(frame)
        if s.size == 0:
            return float("nan"), False
        return float(np.max(s)), bool(np.any(a))

    def score(self, recording: Recording) -> DetectionResult:
        """Whole-episode scores and alarms (same as streaming from a reset)."""
        self._check_fitted()
        self._check_recording(recording)
        self.reset()
        s, a, r = self.update_block(recording.frame(0, recording.n_samples))
        idx = np.flatnonzero(a)
        first = float(idx[0] / recording.sample_rate_hz) if idx.size else float("nan")
        return DetectionResult(s, a, first, r, self.threshold_)
