"""Residual evaluation shared by all detectors: one component, :class:`ResidualEvaluator`.

A residual generator gives residual channels r_c(k); the evaluation maps them to one
score per sample and an alarm flag:

1. normalisation by fault-free statistics, ``q(k) = mean_c (r_c(k) / s_c(k))^2``, so that
   a healthy score is about 1 whatever the residual units, with s_c(k) given by
   ``normalisation``:

   * ``"global"``: s_c is one number per channel, the RMS of channel c over the
     fault-free calibration episodes (after the warm-up);
   * ``"speed"``: s_c(k) = S_c(Omega_m(k)), a table over the measured tachometer speed
     Omega_m learned from **design-kit data only** (see below);
   * ``"auto"`` (default): ``"speed"`` when the kit's speed range has a width
     (speed_max > speed_min: episodes run at different or varying speeds), else
     ``"global"``. The choice is stored as ``normalisation_``;

2. windowed RMS over a rectangular window of ``window_s`` seconds,
   ``score(k) = sqrt(mean_{j = k-W+1..k} q(j))`` (the window starts zero-padded);
3. optionally a one-sided CUSUM on the windowed RMS,
   ``g(k) = max(0, g(k-1) + score(k) - 1 - drift)``, reported as the score instead;
4. alarm when the score exceeds ``threshold_``; no alarm during the first
   ``warmup_s`` seconds of an episode (observer transient).

Speed table (``normalisation="speed"``)
---------------------------------------
* Bins: ``n_speed_bins`` bin centres Omega_j = linspace(speed_min, speed_max) of the
  kit's speed range (rad/s), equally spaced. The default (120) makes the spacing over the
  paper's 30-940 rad/s range (7.6 rad/s) about half the half-power bandwidth
  2 zeta Omega of the second critical speed (1 % modal damping: ~14 rad/s at 678 rad/s),
  so that the neighbour maximum below widens a resonance peak by one bin only.
* Data: at every Omega_j, ``n_speed_draws`` fault-free kit recordings
  (``kit.fault_free_recording(Omega_j, speed_recording_s, seed=5000 + d)``: the design
  branch, independent rig-variation draws d) are run through the detector's residual
  generator; the first ``speed_settle_s`` seconds (generator transient) are dropped.
* Statistic: S_c(Omega_j) = RMS of channel c over the kept samples of all draws at
  Omega_j. Several draws (default 3) are needed because near a critical speed the
  healthy residual depends on the rig variation (a shifted resonance), not only on
  the speed.
* Smoothing: S_c(Omega_j) <- max(S_c(Omega_{j-1}), S_c(Omega_j), S_c(Omega_{j+1}))
  (edge bins use their one neighbour), because a resonance peak between two bin
  centres, or a rig whose resonance is shifted, must not meet a too small scale.
* Interpolation: linear in the measured speed between bin centres.
* Outside the calibrated range [Omega_0, Omega_last] the edge bin's value is used
  (clamped, no extrapolation).
* A channel scale never drops below 1e-12 times the largest value of its table
  (an identically zero channel must not divide by zero).

The calibration episodes never enter the speed table: they are used for the threshold
only, which keeps the table and the threshold estimated on disjoint data.

Threshold: calibrated on the fault-free calibration episodes only (never on test
labels) to a target per-episode false-alarm probability p (default 1 %): each
calibration episode contributes its maximum post-warm-up score m_i. If there are at
least 1/p episodes the threshold is the empirical (1 - p) quantile of the m_i;
otherwise a Gumbel law is fitted to the m_i by moments
(beta = s sqrt(6) / pi, mu = mean - 0.5772 beta) and its (1 - p) quantile
``mu - beta ln(-ln(1 - p))`` is used, never below the largest observed m_i.

Block-wise processing gives the scores of a whole episode at once to a few ulps, not
bit for bit: the per-sample mean square q is one matrix-vector product (BLAS), whose
kernel may group a row's sum differently at different positions of a block. Every window
sum is the same expression of its own W samples of q whatever the block boundaries
(dyadic partial sums by pairwise doubling, one per binary digit of W, in a fixed order):
O(log W) passes, relative rounding error <= (log2 W + 1) eps, no cancellation.

Parameters follow scikit-learn: ``get_params`` / ``set_params``; a detector holds its
evaluator as the parameter ``evaluator`` (nested names ``evaluator__window_s``, ...).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence

import numpy as np

from ..episodes.recording import Recording
from ..utils.interp import interp_columns, interp_row_cached, is_constant
from ..utils.scratch import kept, scratch_of
from ..utils.windows import dyadic_window_sums
from .kit import DesignKit
from .threshold import calibrate_threshold

__all__ = ["ResidualEvaluator", "calibrate_threshold", "NORMALISATIONS", "SPEED_SEED_BASE"]

#: Allowed values of ``ResidualEvaluator(normalisation=...)``.
NORMALISATIONS = ("auto", "global", "speed")

#: Design-branch seed of draw d of the speed-table recordings: ``SPEED_SEED_BASE + d``.
SPEED_SEED_BASE = 5000


def _check_int(name: str, value: object, lo: int) -> None:
    if isinstance(value, bool) or int(value) != value or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")


class ResidualEvaluator:
    """Normalised windowed-RMS (optionally CUSUM) evaluation with a calibrated threshold.

    Parameters
    ----------
    window_s : float
        Rectangular RMS window in s (> 0).
    warmup_s : float
        Samples before this time (s from the episode start) never alarm (>= 0).
    target_false_alarm : float
        Per-episode false-alarm probability for the threshold, in (0, 1).
    method : {"rms", "cusum"}
    cusum_drift : float
        Allowed drift of the normalised RMS above 1 before the CUSUM grows (>= 0).
    n_calibration : int
        Fault-free calibration episodes taken from the kit for the threshold (>= 1).
    calibration_seed : int
        Seed of those episodes (>= 0).
    normalisation : {"auto", "global", "speed"}
        Channel scales: one per channel, or a table over the measured speed (module doc).
    n_speed_bins : int
        Bin centres of the speed table over the kit's speed range (>= 2).
    n_speed_draws : int
        Fault-free kit recordings (rig-variation draws) per bin centre (>= 1).
    speed_recording_s : float
        Duration of each of those recordings (s, > ``speed_settle_s``).
    speed_settle_s : float
        Start of each recording left out of the statistic (s, >= 0).
    """

    def __init__(
        self,
        window_s: float = 0.05,
        warmup_s: float = 0.25,
        target_false_alarm: float = 0.01,
        method: str = "rms",
        cusum_drift: float = 0.5,
        n_calibration: int = 10,
        calibration_seed: int = 0,
        normalisation: str = "auto",
        n_speed_bins: int = 120,
        n_speed_draws: int = 3,
        speed_recording_s: float = 0.5,
        speed_settle_s: float = 0.25,
    ):
        self.window_s = window_s
        self.warmup_s = warmup_s
        self.target_false_alarm = target_false_alarm
        self.method = method
        self.cusum_drift = cusum_drift
        self.n_calibration = n_calibration
        self.calibration_seed = calibration_seed
        self.normalisation = normalisation
        self.n_speed_bins = n_speed_bins
        self.n_speed_draws = n_speed_draws
        self.speed_recording_s = speed_recording_s
        self.speed_settle_s = speed_settle_s
        self._validate()  # a bad value fails where it is written, not at fit time

    # -- parameters (scikit-learn) -------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        return [p for p in inspect.signature(cls.__init__).parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict:
        """Constructor parameters as a dict (``deep`` has nothing to expand here)."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: object) -> ResidualEvaluator:
        """Set constructor parameters; unknown names raise ``ValueError``."""
        valid = set(self._param_names())
        for key, value in params.items():
            if key not in valid:
                raise ValueError(
                    f"unknown parameter {key!r} for ResidualEvaluator; valid: {sorted(valid)}"
                )
            setattr(self, key, value)
        self._validate()
        return self

    def clone(self) -> ResidualEvaluator:
        """An unfitted copy with the same parameters."""
        return type(self)(**self.get_params())

    def __eq__(self, other: object) -> bool:
        # a parameter object: equal when the parameters are (fitted state is not compared),
        # so that get_params() of two identically configured detectors compare equal
        if type(other) is not type(self):
            return NotImplemented
        return self.get_params() == other.get_params()

    __hash__ = None  # mutable parameters: not hashable

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    def _validate(self) -> None:
        if not self.window_s > 0:
            raise ValueError(f"window_s must be > 0 s, got {self.window_s!r}")
        if not self.warmup_s >= 0:
            raise ValueError(f"warmup_s must be >= 0 s, got {self.warmup_s!r}")
        if self.method not in ("rms", "cusum"):
            raise ValueError(f"method must be 'rms' or 'cusum', got {self.method!r}")
        if not self.cusum_drift >= 0:
            raise ValueError(f"cusum_drift must be >= 0, got {self.cusum_drift!r}")
        if not 0.0 < self.target_false_alarm < 1.0:
            raise ValueError(
                f"target_false_alarm must lie in (0, 1), got {self.target_false_alarm!r}"
            )
        _check_int("n_calibration", self.n_calibration, 1)
        _check_int("calibration_seed", self.calibration_seed, 0)
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(
                f"normalisation must be one of {NORMALISATIONS}, got {self.normalisation!r}"
            )
        _check_int("n_speed_bins", self.n_speed_bins, 2)
        _check_int("n_speed_draws", self.n_speed_draws, 1)
        if not self.speed_settle_s >= 0:
            raise ValueError(f"speed_settle_s must be >= 0 s, got {self.speed_settle_s!r}")
        if not self.speed_recording_s > self.speed_settle_s:
            raise ValueError(
                f"speed_recording_s must be > speed_settle_s = {self.speed_settle_s} s, "
                f"got {self.speed_recording_s!r}"
            )

    # -- configuration ------------------------------------------------------------------
    def _setup(self, sample_rate_hz: float) -> None:
        self.sample_rate_hz_ = float(sample_rate_hz)
        self.window_n_ = max(1, int(round(float(self.window_s) * self.sample_rate_hz_)))
        self.warmup_n_ = int(round(float(self.warmup_s) * self.sample_rate_hz_))

    def resolve_normalisation(self, speed_range_rad_s: tuple[float, float]) -> str:
        """``"global"`` or ``"speed"``: the normalisation used for a kit with this range."""
        if self.normalisation != "auto":
            return str(self.normalisation)
        lo, hi = (float(v) for v in speed_range_rad_s)
        return "speed" if hi > lo else "global"

    def speed_bins_rad_s(self, speed_range_rad_s: tuple[float, float]) -> np.ndarray:
        """Bin centres (rad/s) of the speed table for a kit's speed range."""
        lo, hi = (float(v) for v in speed_range_rad_s)
        return np.unique(np.linspace(lo, hi, int(self.n_speed_bins)))

    def speed_recordings(self, kit: DesignKit) -> list[tuple[float, Recording]]:
        """(bin centre rad/s, fault-free kit recording) pairs of the speed table.

        Empty when the normalisation for this kit is ``"global"``. The kit memoises its
        recordings: called beforehand (the runner does) every detector shares them.
        """
        if self.resolve_normalisation(kit.speed_range_rad_s) != "speed":
            return []
        pairs = [(float(om), SPEED_SEED_BASE + d)
                 for om in self.speed_bins_rad_s(kit.speed_range_rad_s)
                 for d in range(int(self.n_speed_draws))]
        duration_s = float(self.speed_recording_s)
        if hasattr(kit, "prefetch_fault_free"):  # simulated in batches, the same bits
            kit.prefetch_fault_free([om for om, _ in pairs], [s for _, s in pairs], duration_s)
        return [(om, kit.fault_free_recording(om, duration_s=duration_s, seed=s))
                for om, s in pairs]

    def fit_kit(
        self, kit: DesignKit, residual_of: Callable[[Recording], np.ndarray]
    ) -> ResidualEvaluator:
        """Fit from a design kit: speed table (if any) from kit recordings, then threshold.

        Parameters
        ----------
        kit : DesignKit
        residual_of : callable
            Recording -> (n, k) residuals of the detector's generator from a reset.
        """
        self._validate()
        mode = self.resolve_normalisation(kit.speed_range_rad_s)
        reference = None
        if mode == "speed":
            reference = [
                (om, np.asarray(residual_of(rec), dtype=float))
                for om, rec in self.speed_recordings(kit)
            ]
        episodes = kit.calibration_episodes(
            int(self.n_calibration), seed=int(self.calibration_seed)
        )
        residuals = [np.asarray(residual_of(rec), dtype=float) for rec in episodes]
        speeds = [np.asarray(rec.speed_rad_s, dtype=float) for rec in episodes]
        return self.fit(residuals, kit.sample_rate_hz, speeds, reference, normalisation=mode)

    def fit(
        self,
        calibration_residuals: Sequence[np.ndarray],
        sample_rate_hz: float,
        calibration_speeds: Sequence[np.ndarray] | None = None,
        reference: Sequence[tuple[float, np.ndarray]] | None = None,
        normalisation: str | None = None,
    ) -> ResidualEvaluator:
        """Fit channel scales and the threshold from fault-free residuals.

        Parameters
        ----------
        calibration_residuals : list of (n_i, k) ndarrays
            Residuals of the fault-free calibration episodes (threshold; the global scale).
        sample_rate_hz : float
        calibration_speeds : list of (n_i,) ndarrays or None
            Measured speeds (rad/s) of those episodes; needed for ``"speed"``.
        reference : list of (bin centre rad/s, (n, k) residuals) or None
            Fault-free design-kit residuals at the bin centres; needed for ``"speed"``.
        normalisation : {"global", "speed"} or None
            Overrides ``self.normalisation`` (None: ``"auto"`` means ``"global"`` here,
            since no kit speed range is known).
        """
        self._validate()
        self._setup(sample_rate_hz)
        mode = normalisation or self.normalisation
        mode = "global" if mode == "auto" else mode
        if len(calibration_residuals) == 0:
            raise ValueError("calibration_residuals must hold at least one episode")
        if mode == "speed":
            if reference is None or calibration_speeds is None:
                raise ValueError("normalisation='speed' needs reference and calibration_speeds")
            self._fit_speed_table(reference)
        else:
            self._fit_global_scale(calibration_residuals)
        self.normalisation_ = mode
        self.threshold_ = np.inf
        maxima = []
        for i, r in enumerate(calibration_residuals):
            self.reset()
            om = None if calibration_speeds is None else calibration_speeds[i]
            s, _ = self.process(np.asarray(r, dtype=float), om)
            post = s[self.warmup_n_ :]
            maxima.append(float(post.max()) if post.size else np.nan)
        self.calibration_maxima_ = np.asarray(maxima)
        self.threshold_, self.threshold_method_ = calibrate_threshold(
            self.calibration_maxima_, float(self.target_false_alarm)
        )
        self.n_calibration_ = len(calibration_residuals)
        self.reset()
        return self

    def _fit_global_scale(self, calibration_residuals: Sequence[np.ndarray]) -> None:
        tails = [np.asarray(r, dtype=float)[self.warmup_n_ :] for r in calibration_residuals]
        tails = [t for t in tails if t.shape[0] > 0]
        if not tails:
            raise ValueError(
                "calibration episodes are shorter than the warm-up "
                f"({self.warmup_s} s); use longer episodes or a shorter warmup_s"
            )
        scale = np.sqrt(np.mean(np.vstack(tails) ** 2, axis=0))
        # a channel that is identically zero (e.g. perfectly decoupled) must not divide by 0
        floor = max(float(scale.max()) * 1e-12, np.finfo(float).tiny)
        self.scale_ = np.maximum(scale, floor)
        self.speed_bins_rad_s_ = None
        self.speed_scale_ = None

    def _fit_speed_table(self, reference: Sequence[tuple[float, np.ndarray]]) -> None:
        skip = int(round(float(self.speed_settle_s) * self.sample_rate_hz_))
        bins = np.unique([float(om) for om, _ in reference])
        sums, counts = None, np.zeros(bins.size)
        for om, r in reference:
            tail = np.asarray(r, dtype=float)[skip:]
            if tail.shape[0] == 0:
                raise ValueError(
                    f"speed-table recordings ({self.speed_recording_s} s) are not longer than "
                    f"speed_settle_s = {self.speed_settle_s} s"
                )
            j = int(np.searchsorted(bins, float(om)))
            if sums is None:
                sums = np.zeros((bins.size, tail.shape[1]))
            sums[j] += np.sum(tail**2, axis=0)
            counts[j] += tail.shape[0]
        table = np.sqrt(sums / counts[:, None])
        if bins.size > 1:  # max over each bin and its neighbours
            padded = np.pad(table, ((1, 1), (0, 0)), mode="edge")
            table = np.maximum(np.maximum(padded[:-2], padded[1:-1]), padded[2:])
        floor = np.maximum(table.max(axis=0) * 1e-12, np.finfo(float).tiny)
        self.speed_bins_rad_s_ = bins
        self.speed_scale_ = np.maximum(table, floor[None, :])
        self.scale_ = self.speed_scale_.max(axis=0)  # summary only (info, tests)

    def scale_at(self, speed_rad_s: np.ndarray | None, k: int) -> np.ndarray:
        """Channel scales s_c(k) for ``k`` samples at the measured speeds (k, n_channels)."""
        row, rows = self._scales(speed_rad_s, k)
        return np.broadcast_to(row, (k, row.size)) if rows is None else rows

    def _scales(self, speed_rad_s: np.ndarray | None, k: int) -> tuple:
        """:meth:`scale_at` as ``(row, None)`` when all samples share a row, else (None, rows)."""
        if getattr(self, "normalisation_", "global") != "speed":
            return self.scale_, None
        if speed_rad_s is None:
            raise ValueError("normalisation='speed' needs the measured speed of every sample")
        om = np.asarray(speed_rad_s, dtype=float).reshape(-1)
        if om.size != k:
            raise ValueError(f"speed_rad_s has {om.size} samples, residuals have {k}")
        bins, tab = self.speed_bins_rad_s_, self.speed_scale_
        if bins.size == 1:
            return tab[0], None
        if k > 1 and is_constant(om):  # constant speed: one interpolation, kept
            return interp_row_cached(self, "_constant_scale", om[0], bins, tab), None
        rows = interp_columns(om, bins, tab)  # np.interp per channel (clamped), one search
        return (rows[0], None) if k == 1 else (None, rows)

    # -- streaming ------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode."""
        fitted = hasattr(self, "window_n_")
        # the last W - 1 values of q (the zero padding in front of the episode at first)
        self._history = np.zeros(self.window_n_ - 1) if fitted else None
        self._count = 0
        self._cusum = 0.0
        # caches kept from episode to episode (work memory, the weights of the last scale
        # row, the row of the last constant speed): created here, so that reset() makes
        # every private attribute (tests/test_detector_contract.py), and kept where they exist
        scratch_of(self)
        self.__dict__.setdefault("_weights", None)
        self.__dict__.setdefault("_constant_scale", None)

    def _mean_square(self, r: np.ndarray, speed_rad_s: np.ndarray | None,
                     out: np.ndarray | None = None) -> np.ndarray:
        """q = mean_c (r_c / s_c)^2 per sample (written to ``out`` (k,) when given).

        One scale row (``"global"``, or a constant speed): q = (r * r) w with
        w_c = 1 / (n s_c^2) (kept for the row), one matrix-vector product; a scale per
        sample: the squared ratios times 1/n. Equal to the defining mean to a few ulps
        (the product may group a row's sum differently for rows at different positions of a
        block); squares in reused memory (:func:`~rotorfdi_bench.utils.scratch.scratch_of`)."""
        k, n_ch = r.shape
        sq = scratch_of(self).get(k * n_ch)  # in r's memory order (fast elementwise loops)
        sq = sq.reshape(n_ch, k).T if r.flags.f_contiguous else sq.reshape(k, n_ch)
        scale, rows = self._scales(speed_rad_s, k)
        if rows is not None:  # a scale per sample
            np.square(np.divide(r, rows, out=sq), out=sq)
            return np.matmul(sq, np.full(n_ch, 1.0 / n_ch), out=out)
        # the weights of the row, kept for it: the same bits as computed anew
        w = kept(self, "_weights", (scale,), lambda: 1.0 / (np.square(scale) * n_ch))
        return np.matmul(np.square(r, out=sq), w, out=out)

    def _window_sums(self, r: np.ndarray, speed_rad_s: np.ndarray | None) -> np.ndarray:
        """Sums of q (:meth:`_mean_square` of r, behind the W - 1 previous values) over the
        W samples ending at each new sample (zero-padded start), by ``dyadic_window_sums``
        (:mod:`rotorfdi_bench.utils.windows`; bit for bit whatever the block boundaries)."""
        wn = self.window_n_
        k, h = r.shape[0], self._history.size  # h = W - 1 previous samples (zeros first)
        ext = np.empty(h + k)
        ext[:h] = self._history
        self._mean_square(r, speed_rad_s, out=ext[h:])
        self._history = ext[k:].copy()
        if wn == 1:
            return ext
        return dyadic_window_sums(ext, wn, k, scratch=scratch_of(self).get(3 * (h + k)))

    def process(
        self, residuals: np.ndarray, speed_rad_s: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Scores and alarms of a block of residuals (k, n_channels) at measured speeds (k,)."""
        if getattr(self, "scale_", None) is None:
            raise RuntimeError("ResidualEvaluator is not fitted")
        r = np.asarray(residuals, dtype=float)
        k = r.shape[0]
        if k:
            rms = self._window_sums(r, speed_rad_s)  # a new array: scaled in place
            np.sqrt(np.divide(rms, self.window_n_, out=rms), out=rms)
        else:
            rms = np.empty(0)
        if self.method == "cusum":
            scores = np.empty(k)
            g = self._cusum
            inc = rms - 1.0 - float(self.cusum_drift)
            for j in range(k):
                g = g + inc[j]
                if g < 0.0:
                    g = 0.0
                scores[j] = g
            self._cusum = g
        else:
            scores = rms
        alarms = scores > self.threshold_
        alarms[: max(0, self.warmup_n_ - self._count)] = False  # samples before the warm-up end
        self._count += k
        return scores, alarms

    def info(self) -> dict:
        """Facts of the fitted evaluation for ``design_info_`` (JSON-safe)."""
        scale = getattr(self, "scale_", None)
        table = getattr(self, "speed_scale_", None)
        bins = getattr(self, "speed_bins_rad_s_", None)
        return {
            "evaluation": self.method,
            "normalisation": getattr(self, "normalisation_", None),
            "window_s": float(self.window_s),
            "warmup_s": float(self.warmup_s),
            "target_false_alarm": float(self.target_false_alarm),
            "threshold": float(getattr(self, "threshold_", np.inf)),
            "threshold_method": getattr(self, "threshold_method_", None),
            "channel_scale": None if scale is None else [float(s) for s in scale],
            "speed_bins_rad_s": None if bins is None else [float(v) for v in bins],
            "speed_scale": None if table is None else [[float(v) for v in row] for row in table],
        }
