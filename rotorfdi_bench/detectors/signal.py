"""Synchronous (1x) signal baseline (``signal``), model free.

:class:`SignalDetector` forms the synchronous phasor of every sensor,
P(t) = 2 LPF{y(t) e^{-i phi(t)}} with phi the tachometer angle and a 2nd-order
Butterworth low-pass (``demod_cutoff_hz``), and compares it with a healthy reference
P_ref(Omega) = mean healthy phasor over ``n_reference_draws`` fault-free kit recordings
(independent rig-variation draws) at each of ``n_reference_speeds`` speeds (one speed
for a constant-speed scenario, where all recordings are pooled), linear interpolation
in speed. Residual channels: Re and Im of (P - LPF{P_ref(Omega)}) / sigma_P(Omega) per
sensor (2 p channels; the reference passes the same low-pass, so both lag alike at
variable speed), sigma_P the healthy RMS deviation of the demodulated phasor from P_ref
at that speed (rig variation, 2x ripple and noise; the largest over the speed and its
two grid neighbours), so that the score means the same at every speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla

from ..utils.interp import interp_columns, interp_row_cached, is_constant
from ..utils.lifted_bank import LiftedFilterBank
from ..utils.scratch import ScratchBuffer, kept, scratch_of
from ..utils.trig import cos_sin
from .base import BaseDetector

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame
    from .kit import DesignKit

__all__ = ["SignalDetector", "synchronous_phasor", "lowpass_bank"]


def synchronous_phasor(y: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Complex 1x amplitude 2 mean(y e^{-i phi}) per column of y (steady state)."""
    return 2.0 * np.mean(np.asarray(y) * np.exp(-1j * np.asarray(angle_rad))[:, None], axis=0)


def lowpass_bank(b: np.ndarray, a: np.ndarray) -> LiftedFilterBank:
    """The IIR filter ``lfilter(b, a)`` as a lifted filter bank for many channels.

    Realised in balanced coordinates (the observability and controllability Gramians
    equal and diagonal: a state of the size of the signal, no cancellation in the
    output, transient growth <= 1 for the Butterworth low-pass). The similarity is
    applied to the controllable canonical form of (b, a) in extended precision, so that
    the lifted matrices come from the given coefficients rounded once (a low cut-off puts
    the poles close to 1, where the filter's gain is sensitive to that rounding). Equal to
    ``lfilter`` to rounding, not bit for bit.
    """
    ld = np.longdouble
    b_l = np.asarray(b, dtype=ld) / ld(a[0])
    a_l = np.asarray(a, dtype=ld) / ld(a[0])
    n = a_l.size - 1
    b_l = np.concatenate([b_l, np.zeros(n + 1 - b_l.size, dtype=ld)])
    A = np.zeros((n, n), dtype=ld)
    A[0] = -a_l[1:]
    A[1:, :-1] = np.eye(n - 1, dtype=ld)
    B = np.zeros(n, dtype=ld)
    B[0] = 1
    C = b_l[1:] - a_l[1:] * b_l[0]
    A64, B64, C64 = A.astype(float), B.astype(float)[:, None], C.astype(float)[None, :]
    Wc = sla.solve_discrete_lyapunov(A64, B64 @ B64.T)
    Wo = sla.solve_discrete_lyapunov(A64.T, C64.T @ C64)
    Lc = np.linalg.cholesky(Wc)
    U, sv, _ = np.linalg.svd(Lc.T @ Wo @ Lc)
    T64 = Lc @ U @ np.diag(sv**-0.25)
    T = T64.astype(ld)
    Ti = np.linalg.inv(T64).astype(ld)
    Ti = Ti @ (2 * np.eye(n, dtype=ld) - T @ Ti)  # one Newton step: inverse in extended
    return LiftedFilterBank(Ti @ A @ T, Ti @ B, C @ T, b_l[0])


@dataclass(eq=False, repr=False)
class SignalDetector(BaseDetector):
    """Synchronous 1x amplitude and phase per sensor against a healthy reference.

    Limitation: the reference is a *population* of rigs, not the
    episode's rig. Each episode has a few % bearing-stiffness/mass/damping variation;
    near a critical speed this moves the resonance by about its half-power bandwidth
    (1 % modal damping), so the healthy 1x phasor of one rig differs from the mean of
    the kit's rigs by as much as a fault does. At a critical speed (``quick`` runs at
    the first one) the rig-to-rig spread of the healthy phasor is of the order of the
    change the paper's +41 % orthogonal fault causes, so a table-based 1x detector
    cannot separate them there whatever the demodulation or normalisation. Away from
    the critical speeds the spread is small and the detector works. A 1x detector that
    takes its reference from the episode's own healthy start
    (``examples/custom_detector.py``) has no rig mismatch, but assumes a healthy start
    at constant speed. At the lowest speeds the 2x image at 2 f (f the running speed)
    is only weakly attenuated by the ``demod_cutoff_hz`` low-pass; sigma_P includes that
    ripple, so the score stays calibrated there but is less sensitive. At variable
    speed the reference is quasi-static: after a fast passage through a critical speed
    (``runup``: 800 rad/s^2) the rotor rings at its natural frequency, which the
    demodulated phasor shows as a beat that no constant-speed reference contains; on
    ``runup`` this raises the healthy score just above the first critical speed, where
    sigma_P is small, and the threshold calibrated on the run-up calibration episodes
    includes it.

    Parameters
    ----------
    demod_cutoff_hz : float
        Cut-off of the demodulation low-pass (Hz, > 0).
    n_reference_speeds : int
        Speeds of the healthy reference table over the kit's range (>= 2); for a
        constant-speed scenario there is one reference speed and
        ``max(n_reference_draws, n_reference_speeds)`` recordings are pooled at it.
    n_reference_draws : int
        Fault-free recordings (independent rig-variation draws) per reference speed
        (>= 2): their mean is P_ref, their spread sigma_P.
    reference_duration_s : float
        Length of each reference recording (s).
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "signal"

    demod_cutoff_hz: float = 5.0
    n_reference_speeds: int = 40
    n_reference_draws: int = 3
    reference_duration_s: float = 0.15

    def _design(self, kit: DesignKit) -> dict:
        fs = float(kit.sample_rate_hz)
        if not 0 < float(self.demod_cutoff_hz) < 0.5 * fs:
            raise ValueError(
                f"demod_cutoff_hz must lie in (0, {0.5 * fs}) Hz, got {self.demod_cutoff_hz!r}"
            )
        if int(self.n_reference_speeds) < 2:
            raise ValueError(
                f"n_reference_speeds must be an integer >= 2, got {self.n_reference_speeds!r}"
            )
        if int(self.n_reference_draws) < 2:
            raise ValueError(
                f"n_reference_draws must be an integer >= 2, got {self.n_reference_draws!r}"
            )
        lo, hi = kit.speed_range_rad_s
        # a constant-speed scenario has a single reference speed: all its recordings are
        # pooled there (np.interp on repeated abscissae would silently keep one of them)
        speeds = np.unique(
            np.linspace(max(float(lo), 1.0), float(hi), int(self.n_reference_speeds))
        )
        n_draws = max(int(self.n_reference_draws), int(self.n_reference_speeds) // speeds.size)
        # scipy.signal where it is used: importing it costs about 1 s (it imports
        # scipy.stats), which every process of a run would pay at start-up
        from scipy.signal import butter, lfilter, lfilter_zi

        self.b_, self.a_ = butter(2, float(self.demod_cutoff_hz) / (0.5 * fs))
        self.zi0_ = lfilter_zi(self.b_, self.a_)
        self.lowpass_ = lowpass_bank(self.b_, self.a_)  # the same filter, lifted (scoring)
        means, spreads = [], []
        for i, om in enumerate(speeds):
            draws, demod = [], []
            for d in range(n_draws):
                rec = kit.fault_free_recording(
                    float(om), duration_s=float(self.reference_duration_s), seed=i + 1000 * d
                )
                k0 = rec.n_samples // 3  # steady state from the start; skip a margin anyway
                P = synchronous_phasor(rec.y[k0:], rec.angle_rad[k0:])
                draws.append(P)
                # the online demodulator's output on this healthy recording (started at
                # its own steady state): what the residual sees, 2x ripple and noise included
                prod = 2.0 * rec.y * np.exp(-1j * rec.angle_rad)[:, None]
                ph, _ = lfilter(self.b_, self.a_, prod, axis=0, zi=self.zi0_[:, None] * P)
                demod.append(ph[k0:])
            draws = np.array(draws)  # (n_draws, p): one rig variation draw each
            mean = draws.mean(axis=0)
            means.append(mean)
            # healthy residual RMS at this speed over rigs and time (ddof 1 for the mean)
            dev2 = np.mean([np.mean(np.abs(ph - mean) ** 2, axis=0) for ph in demod], axis=0)
            spreads.append(np.sqrt(dev2 * n_draws / (n_draws - 1)))
        self.reference_speeds_rad_s_ = speeds
        self.reference_phasors_ = np.array(means)  # (n_speeds, p)
        # rig-to-rig spread of the healthy phasor, floored at the measurement noise; the
        # largest of each speed and its grid neighbours, since a resonance peak between
        # two grid speeds (or a low estimate from few draws) must not shrink sigma_P
        spread = np.array(spreads)
        if spread.shape[0] > 2:
            padded = np.pad(spread, ((1, 1), (0, 0)), mode="edge")
            spread = np.maximum(np.maximum(padded[:-2], padded[1:-1]), padded[2:])
        self.reference_spread_ = np.maximum(spread, max(float(kit.noise_std_m), 1e-12))
        return {
            "reference_speeds_hz": [float(s / (2 * np.pi)) for s in speeds],
            "demod_cutoff_hz": float(self.demod_cutoff_hz),
        }

    def _generator_reset(self) -> None:
        self._lp_state = None
        # the stacked reference table (kept from episode to episode, rebuilt by _tables
        # after a refit): created here, so that reset() makes every streaming attribute
        self.__dict__.setdefault("_table", None)
        self.__dict__.setdefault("_constant_tables", None)  # the row of the last constant speed
        if "_scratch" not in self.__dict__:
            # reused work memory of the demodulated signal: no fresh pages (page
            # faults) for residual-sized temporaries on every call
            self._scratch = ScratchBuffer()

    def _tables(self, omega: np.ndarray) -> np.ndarray:
        """(len(omega), 3 p) [Re P_ref, Im P_ref, sigma_P] at the speeds ``omega`` (rad/s)."""
        sp = self.reference_speeds_rad_s_
        ref, spread = self.reference_phasors_, self.reference_spread_
        # [Re P_ref, Im P_ref, sigma_P], stacked once per fit
        table = kept(self, "_table", (ref, spread),
                     lambda: np.hstack([ref.real, ref.imag, spread]))
        if sp.size == 1:
            return np.broadcast_to(table[0], (omega.size, table.shape[1]))
        if omega.size > 1 and is_constant(omega):  # constant speed: one row, repeated
            row = interp_row_cached(self, "_constant_tables", omega[0], sp, table)
            return np.broadcast_to(row, (omega.size, table.shape[1]))
        # np.interp of every column with one bin search (bit for bit np.interp)
        return interp_columns(omega, sp, table)

    def _generator_process(self, frame: Frame) -> np.ndarray:
        # P = LPF{2 y e^{-i phi}}, r = (P - LPF{P_ref(Omega)}) / sigma_P in real arithmetic.
        # The low-pass is linear and both parts start in the healthy steady state of the
        # first speed, so LPF{P} - LPF{P_ref} = LPF{P - P_ref} from a zero state: one
        # filter of 2 p channels (not 4 p), lifted (LiftedFilterBank) on channel-major
        # data; equal to filtering both parts by lfilter to rounding, not bit for bit.
        # The residuals are returned in Fortran order (the transposed channel-major array).
        y = np.asarray(frame.y, dtype=float)
        n, p = y.shape
        if n == 0:
            return np.empty((0, 2 * p))
        phi = np.asarray(frame.angle_rad, dtype=float)
        om = np.asarray(frame.speed_rad_s, dtype=float)
        tables = self._tables(om)
        if self._lp_state is None:
            self._lp_state = np.zeros((2 * p, self.lowpass_.n_states))
        # channel-major [Re; Im] of 2 y e^{-i phi} - P_ref (long rows: numpy's fast loops)
        work = scratch_of(self).get(3 * p * n)
        yt = work[: p * n].reshape(p, n)
        np.copyto(yt, y.T)  # one transposing copy, then contiguous products
        d = work[p * n :].reshape(2 * p, n)
        c2, s2 = cos_sin(phi)  # numpy's cos and sin to a few 1e-16, faster
        c2 *= 2.0
        s2 *= -2.0
        np.multiply(yt, c2, out=d[:p])
        np.multiply(yt, s2, out=d[p:])
        d -= tables[:, : 2 * p].T
        res = np.empty((2 * p, n))
        _, self._lp_state = self.lowpass_.process(d, self._lp_state, out=res)
        # returned as the (n, 2 p) transposed view (Fortran order): no transposing copy
        spread = tables[:, 2 * p :]
        if tables.strides[0] == 0:
            # constant speed: the table is one row repeated (a broadcast view)
            scale = 1.0 / spread[0]
            res *= np.concatenate([scale, scale])[:, None]
            return res.T
        scale = (1.0 / spread).T
        res[:p] *= scale
        res[p:] *= scale
        return res.T
