"""Example user detector: per-sensor synchronous (1x) change detector.

This file is the worked example of ``examples/README.md``: a detector written only
against the public contract of :class:`rotorfdi_bench.detectors.BaseDetector`, run by
the benchmark as ``--detector examples.custom_detector:SynchronousChangeDetector``.

Idea
----
An added unbalance on a disc changes the *synchronous* (once-per-revolution, "1x")
vibration of every displacement sensor. With the tachometer angle phi(t) the 1x
component of sensor j, y_j(t) ~ Re(P_j e^{i phi}), is recovered by complex
demodulation

    P_j(t) = LPF{ 2 y_j(t) e^{-i phi(t)} },

because 2 y e^{-i phi} = P + conj(P) e^{-2 i phi} + noise: the low-pass (Butterworth,
``demod_order``, cut-off ``demod_cutoff_hz`` Hz) keeps the slowly varying phasor P
and removes the 2x image at twice the running speed.

The healthy phasor of a rig is *not* known in advance: every episode is a rig with
a few % parameter variation, and near a critical speed (the ``quick`` suite runs at
the first one, 47 Hz) a few % change the 1x amplitude and phase by much more than a
fault does. So a table of healthy phasors from the design kit (what the built-in
``signal`` baseline does) does not transfer to the episode. Instead this detector
takes its reference from the episode itself: the mean phasor over the healthy
start of the episode, ``baseline_start_s <= t < baseline_end_s``,

    B_j = mean_{t in baseline} P_j(t),

and the residual is the change r_j(t) = P_j(t) - B_j (2 real channels per sensor:
Re and Im), zero until the baseline is complete. The assumption is that the episode
starts healthy and at (nearly) constant speed; with a speed ramp the healthy 1x
phasor itself moves, so use ``oracle``/``uio`` on the ``runup`` suite.

Evaluation and threshold
------------------------
The residual channels go through the shared evaluation component
:class:`rotorfdi_bench.detectors.ResidualEvaluator` (parameter ``evaluator``, fitted by
``BaseDetector.fit``, nothing to write here): each channel is divided by its healthy
RMS (one number per channel, or a table over the measured speed when the suite's
speed varies), a windowed RMS over ``window_s`` gives the score (about 1 when
healthy), and the threshold is calibrated on the maxima of the fault-free calibration
episodes to the per-episode false-alarm probability ``target_false_alarm``. No
test label is ever used. No alarm before ``warmup_s`` (must be >= ``baseline_end_s``,
since the residual is zero until then). This detector's default evaluation
(``evaluator=None``) has a shorter window than the built-ins, see
``evaluator_defaults``; change it as ``evaluator__window_s=...``.

Contract checklist (scikit-learn style, see ``rotorfdi_bench/detectors/base.py``)
-------------------------------------------------------------------------------
* ``__init__`` only stores its keyword parameters (``get_params`` reads them back);
* ``_design(kit)`` validates them and builds everything learned (attributes ending in
  ``_``); ``BaseDetector.fit(kit)`` calls it, then fits the evaluator (threshold) and
  returns ``self``; type ``kit`` against the
  :class:`~rotorfdi_bench.detectors.kit.DesignKit` Protocol (what a design may use);
* ``_generator_reset()`` / ``_generator_process(frame)`` are *streaming*: processing
  an episode in blocks gives bit-identical residuals to processing it at once (the
  filter state is carried over blocks and the baseline is summed sample by sample),
  so ``score(recording)`` alarms equal those of ``reset()`` + ``update(frame)``;
* the fitted detector is picklable (only numpy arrays and floats).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi

from rotorfdi_bench.detectors import BaseDetector
from rotorfdi_bench.detectors.kit import DesignKit
from rotorfdi_bench.episodes.recording import Frame

__all__ = ["SynchronousChangeDetector"]


@dataclass(eq=False, repr=False)
class SynchronousChangeDetector(BaseDetector):
    """Change of each sensor's 1x phasor against the episode's own healthy start.

    Parameters
    ----------
    demod_cutoff_hz : float or None
        Cut-off of the demodulation low-pass, Hz. ``None`` (default): chosen in
        ``fit`` as ``min(25 Hz, 0.5 f_low)`` with f_low the lowest running speed of the
        kit's scenario in Hz (at least 10 % of the top speed), so the 2x image at
        ``2 f_low`` lies at >= 4 cut-offs; stored as ``demod_cutoff_hz_``.
    demod_order : int
        Butterworth order of the demodulation low-pass (>= 1). 4 suppresses the 2x
        image by about 48 dB at 4 cut-offs.
    baseline_start_s, baseline_end_s : float
        Window (s from the episode start) whose mean phasor is the episode's healthy
        reference. The start leaves time for the low-pass to settle; the end must
        precede the earliest fault onset of the suite (0.3 s in the built-in suites).
    evaluator : ResidualEvaluator or None
        Shared evaluation (None: ``ResidualEvaluator(**evaluator_defaults)``, window
        0.01 s, warm-up 0.2 s); its ``warmup_s`` must be >= ``baseline_end_s``. The
        runner sets ``evaluator__n_calibration`` / ``evaluator__calibration_seed`` to the
        suite's values.

    Attributes
    ----------
    demod_cutoff_hz_ : float
        Cut-off actually used (Hz).
    sos_ : (n_sections, 6) ndarray
        Second-order sections of the demodulation low-pass.
    baseline_n_ : (int, int)
        Baseline window as sample indices ``[start, end)``.
    healthy_amplitude_m_ : (n_sensors,) ndarray
        Median 1x amplitude |B_j| (m) over the calibration episodes (for information
        and a sanity check that there is a 1x signal to watch).
    threshold_, evaluator_, design_info_
        Set by ``BaseDetector.fit``.
    """

    name = "sync-change"
    # a short window reacts within a few revolutions; no alarm before the baseline ends
    evaluator_defaults = MappingProxyType({"window_s": 0.01, "warmup_s": 0.2})

    # parameters as dataclass fields: the generated __init__ only stores them, no
    # validation, no work (scikit-learn contract; fit validates); ``evaluator`` is
    # inherited from BaseDetector (its last, keyword-only parameter)
    demod_cutoff_hz: float | None = None
    demod_order: int = 4
    baseline_start_s: float = 0.1
    baseline_end_s: float = 0.2

    # ---- design (called by BaseDetector.fit before the threshold calibration) ---------
    def _design(self, kit: DesignKit) -> dict:
        fs = float(kit.sample_rate_hz)
        lo, hi = (float(v) for v in kit.speed_range_rad_s)
        f_low_hz = max(lo, 0.1 * hi) / (2.0 * np.pi)
        if self.demod_cutoff_hz is None:
            cutoff = min(25.0, 0.5 * f_low_hz)
        else:
            cutoff = float(self.demod_cutoff_hz)
        if not 0.0 < cutoff < 0.5 * fs:
            raise ValueError(
                f"demod_cutoff_hz must lie in (0, {0.5 * fs}) Hz, got {self.demod_cutoff_hz!r}"
            )
        order = self.demod_order
        if isinstance(order, bool) or int(order) != order or order < 1:
            raise ValueError(f"demod_order must be an integer >= 1, got {order!r}")
        t0, t1 = float(self.baseline_start_s), float(self.baseline_end_s)
        if not 0.0 <= t0 < t1:
            raise ValueError(
                f"baseline_start_s, baseline_end_s must satisfy 0 <= start < end s, "
                f"got {self.baseline_start_s!r}, {self.baseline_end_s!r}"
            )
        evaluation = self.evaluator_  # unfitted yet: its parameters only
        if not float(evaluation.warmup_s) >= t1:
            raise ValueError(
                f"warmup_s must be >= baseline_end_s = {t1} s (the residual is zero "
                f"before), got {evaluation.warmup_s!r}"
            )
        n0, n1 = int(round(t0 * fs)), int(round(t1 * fs))
        if n1 <= n0:
            raise ValueError(
                f"the baseline window [{t0}, {t1}) s holds no sample at {fs} Hz; widen it"
            )
        self.demod_cutoff_hz_ = cutoff
        self.sos_ = butter(int(order), cutoff / (0.5 * fs), output="sos")
        self.zi_unit_ = sosfilt_zi(self.sos_)  # (n_sections, 2) step steady state
        self.baseline_n_ = (n0, n1)

        # Learn the healthy 1x amplitude from the fault-free calibration episodes (the
        # kit memoises them, so BaseDetector.fit gets the very same episodes afterwards
        # at no extra simulation cost).
        amps = []
        for rec in kit.calibration_episodes(
            int(evaluation.n_calibration), seed=int(evaluation.calibration_seed)
        ):
            self._generator_reset()
            self._generator_process(rec.frame(0, rec.n_samples))
            if self._baseline is not None:
                amps.append(np.abs(self._baseline))
        if not amps:
            raise ValueError(
                f"calibration episodes are shorter than baseline_end_s = {t1} s; "
                "shorten the baseline window"
            )
        self.healthy_amplitude_m_ = np.median(np.array(amps), axis=0)
        self._generator_reset()
        return {
            "demod_cutoff_hz": cutoff,
            "demod_order": int(order),
            "baseline_s": [t0, t1],
            "healthy_1x_amplitude_m": [float(a) for a in self.healthy_amplitude_m_],
        }

    # ---- streaming residual generator ---------------------------------------------------
    def _generator_reset(self) -> None:
        self._zi = None  # low-pass state, set from the first sample of the episode
        self._k = 0  # samples processed in this episode
        self._sum = None  # running sum of the phasor over the baseline window
        self._baseline = None  # B_j once the baseline window is complete

    def _generator_process(self, frame: Frame) -> np.ndarray:
        y = np.asarray(frame.y, dtype=float)
        k, p = y.shape
        if k == 0:
            return np.empty((0, 2 * p))
        # complex demodulation 2 y e^{-i phi}: 1x phasor at 0 Hz, 2x image at 2 f
        prod = 2.0 * y * np.exp(-1j * np.asarray(frame.angle_rad, dtype=float))[:, None]
        if self._zi is None:
            # start the low-pass in the steady state of the first sample: no step
            # transient from zero (the 2x part of that sample decays before the baseline)
            self._zi = self.zi_unit_[:, :, None] * prod[0][None, None, :]
        phasor, self._zi = sosfilt(self.sos_, prod, axis=0, zi=self._zi)

        n0, n1 = self.baseline_n_
        idx = self._k + np.arange(k)
        if self._baseline is None:
            if self._sum is None:
                self._sum = np.zeros(p, dtype=complex)
            # sample by sample, so the sum is the same whatever the block split
            for j in np.flatnonzero((idx >= n0) & (idx < n1)):
                self._sum = self._sum + phasor[j]
        res = np.zeros((k, p), dtype=complex)
        if self._baseline is None and idx[-1] >= n1 - 1:
            self._baseline = self._sum / (n1 - n0)
        if self._baseline is not None:
            after = idx >= n1
            res[after] = phasor[after] - self._baseline
        self._k += k
        return np.hstack([res.real, res.imag])
