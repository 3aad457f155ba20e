"""Riccati reference observer (``riccati``): the step-1 fault detection filter of eq. (31).

The model-matching design (paper Sec. 3.3) first computes the optimal nominal fault
detection observer on A_n = A_G(Omega_n) (eqs. (31)-(32), reference [39] of the
paper) and then matches it over the speed range by LMIs. This module makes step 1 a
detector of its own and holds what the ``mmp`` detector shares with it.

Residual generator (27) with the gains of (31):

.. math::

    \\dot{\\hat x} = A_n \\hat x + B u + L^* (y - C \\hat x), \\qquad
    r = V^* (y - C \\hat x),

    L^* = (E D_d^T + Y C^T) Q^{-1}, \\quad V^* = Q^{-1/2}, \\quad Q = D_d D_d^T,

Y >= 0 the stabilising solution of the Riccati equation (32). E is estimated from the
kit's fault-free recordings (force basis, gyroscopic effect modelled, unit-RMS d,
:mod:`~rotorfdi_bench.detectors.estimation`).

Choice of Dd (the paper leaves it open)
---------------------------------------
d is extended by a sensor-noise channel, d = [d_E; v], E_ext = [E, 0],
Dd = [0, sigma I_p] (then E Dd^T = 0 and (31)-(32) is the steady-state Kalman filter
with process noise E E^T and measurement noise sigma^2 I). ``dd="auto"`` chooses the
level sigma from design-kit data only, by the **fault-to-healthy residual ratio**
(:func:`fault_to_healthy_ratio`): for each candidate sigma = sigma_n 10^k,
k = 0..4 (sigma_n the kit's noise std, m),

* the healthy residual RMS h_jk of channel j on the kit's fault-free recording k
  (the recordings E was estimated from, after their first ``settle_s``);
* the modelled fault residual RMS a_jk = abs(G_rf(i Omega_k) [1, -i]^T)_j Omega_k^2 U_f / sqrt 2
  of an added unbalance U_f (kg m; default 14.3 g mm, the paper's test-rig fault,
  Sec. 5) on the left disc, through the kit's fault input F and the kit's physical
  model A_G(Omega_k) at the recording's measured speed Omega_k:
  G_rf(s) = V C (sI - A_n + L C)^-1 (sI - A_n) (sI - A_G)^-1 F;
* ratio_jk = sqrt(1 + (a_jk / h_jk)^2), the expected RMS ratio with / without the fault
  for a random relative phase; the criterion is the median over channels and recordings.

The candidate with the largest criterion is used (the first on a tie). The choice of
sigma does not depend on U_f: the median commutes with the monotone map a/h -> ratio.
``dd="noise"`` uses sigma = sigma_n, a float a given sigma (m), an array an explicit Dd.

Speed range
-----------
:func:`design_speed_range`: ``"whole"`` = [0, Omega_max] (the paper's MMP range),
``"operating"`` = the scenario's operating range [Omega_min, Omega_max], widened to at
least +-``speed_band`` (relative) around its centre (a constant-speed rig has a band
around its operating speed), or an explicit ``(lo, hi)`` in rad/s. The nominal speed
defaults to the centre of the range (the paper's Omega_max / 2 for the whole range).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from .base import BaseDetector
from .estimation import (
    DEFAULT_REL_THRESHOLD,
    UnknownInputEstimate,
    estimate_unknown_input_matrix,
    estimation_speeds_rad_s,
)
from .lti import LinearInitialState, LinearResidualGenerator, modal_scaling

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame, Recording
    from .kit import DesignKit

__all__ = [
    "reference_design",
    "reference_design_scaled",
    "observer_residual_generator",
    "design_speed_range",
    "noise_dd",
    "modelled_fault_gain",
    "fault_to_healthy_ratio",
    "select_dd_level",
    "ReferenceKnowledge",
    "reference_knowledge",
    "reference_knowledge_of",
    "REFERENCE_PARAMS",
    "RiccatiDetector",
    "PAPER_TESTRIG_FAULT_G_MM",
    "DD_CANDIDATE_DECADES",
]

#: The paper's test-rig fault (Sec. 5): 14.3 g mm added on the left disc.
PAPER_TESTRIG_FAULT_G_MM = 14.3

#: Candidate Dd levels of ``dd="auto"``: sigma_n * 10**k for these k.
DD_CANDIDATE_DECADES = (0, 1, 2, 3, 4)


def reference_design(A_n: ArrayLike, C: np.ndarray, E_ext: np.ndarray,
                     Dd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 1 (31)-(32): (L*, V*, Y) of the optimal nominal fault detection observer.

    Solved as given (no scaling); see :func:`reference_design_scaled` for physical units.
    """
    A_n = np.asarray(A_n, dtype=float)
    Q = Dd @ Dd.T
    Qi = np.linalg.inv(Q)
    At = A_n - E_ext @ Dd.T @ Qi @ C
    Wd = E_ext @ (np.eye(Dd.shape[1]) - Dd.T @ Qi @ Dd) @ E_ext.T
    Wd = 0.5 * (Wd + Wd.T)
    Y = sla.solve_continuous_are(At.T, C.T, Wd, Q)
    L = (E_ext @ Dd.T + Y @ C.T) @ Qi
    w, U = np.linalg.eigh(Qi)
    V = U @ np.diag(np.sqrt(w)) @ U.T
    return L, V, Y


def reference_design_scaled(A_n: ArrayLike, C: ArrayLike, E_ext: ArrayLike,
                            Dd: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(L*, V*) of (31) in physical units, solved on an equivalent well-scaled model.

    States x_s = s x (s from :func:`~rotorfdi_bench.detectors.lti.modal_scaling`),
    outputs in units of the RMS of Dd, time in units of 1/w0 (w0 the geometric mean of
    the eigenvalue moduli of A_n). (31)-(32) are invariant under these changes of unit
    (Y_s = S Y S^T / (w0 s_y^2)), so the gains are those of the physical problem; the
    Riccati equation is then solved with entries of order one instead of 1e-14..1e8.
    """
    A_n = np.asarray(A_n, dtype=float)
    s = modal_scaling(A_n)
    lam = np.abs(np.linalg.eigvals(A_n))
    lam = lam[lam > 0]
    w0 = float(np.sqrt(lam.min() * lam.max())) if lam.size else 1.0
    s_y = float(np.sqrt(np.mean(np.diag(Dd @ Dd.T))))
    As = s[:, None] * A_n / s[None, :] / w0
    Cs = np.asarray(C, dtype=float) / s[None, :] / s_y
    Es = s[:, None] * np.asarray(E_ext, dtype=float) / w0
    Ls, Vs, _ = reference_design(As, Cs, Es, np.asarray(Dd, dtype=float) / s_y)
    return w0 * (Ls / s[:, None]) / s_y, Vs / s_y


def observer_residual_generator(A_n: np.ndarray, B: np.ndarray, C: np.ndarray, L: np.ndarray,
                                V: np.ndarray, dt_s: float) -> LinearResidualGenerator:
    """r = V (y - C x_hat), x_hat' = (A_n - L C) x_hat + B u + L y (triangle hold);
    x_hat starts at C^+ y_0."""
    p = C.shape[0]
    return LinearResidualGenerator(
        A_n - L @ C,
        B,
        L,
        -V @ C,
        np.zeros((p, B.shape[1])),
        V,
        dt_s,
        x0_of_y=LinearInitialState(np.linalg.pinv(C)),
    )


def design_speed_range(kit: DesignKit, speed_range: str | Sequence[float] = "operating",
                       speed_band: float = 0.05) -> tuple[float, float]:
    """Design speed range (lo, hi) in rad/s (see the module docstring)."""
    omax = float(kit.speed_max_rad_s)
    if isinstance(speed_range, str):
        if speed_range == "whole":
            return 0.0, omax
        if speed_range != "operating":
            raise ValueError(
                f"speed_range must be 'whole', 'operating' or (lo, hi) in rad/s, "
                f"got {speed_range!r}"
            )
        band = float(speed_band)
        if not 0.0 <= band < 1.0:
            raise ValueError(f"speed_band must lie in [0, 1), got {speed_band!r}")
        lo0, hi0 = (float(v) for v in kit.speed_range_rad_s)
        centre = 0.5 * (lo0 + hi0)
        return max(0.0, min(lo0, centre * (1.0 - band))), max(hi0, centre * (1.0 + band))
    try:
        lo, hi = (float(v) for v in speed_range)
    except (TypeError, ValueError):
        raise ValueError(
            f"speed_range must be 'whole', 'operating' or (lo, hi) in rad/s, got {speed_range!r}"
        ) from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(f"speed_range (lo, hi) needs 0 <= lo <= hi rad/s, got {speed_range!r}")
    return lo, hi


def noise_dd(n_sensors: int, n_directions: int, level_m: float) -> np.ndarray:
    """Dd = [0_(p x q), level I_p]: d = [d_E; v] with a sensor-noise channel v (m)."""
    if not float(level_m) > 0:
        raise ValueError(f"dd noise level must be > 0 m, got {level_m!r}")
    return np.hstack([np.zeros((n_sensors, n_directions)), float(level_m) * np.eye(n_sensors)])


def modelled_fault_gain(A_n: np.ndarray, A_G: np.ndarray, C: np.ndarray, F: np.ndarray,
                        L: np.ndarray, V: np.ndarray, omega_rad_s: float) -> np.ndarray:
    """Residual phasor (p,) of a unit rotating unbalance force at the speed Omega (rad/s).

    Plant x' = A_G x + F f with f = Re([1, -i] e^{i Omega t}) (N, forward rotating: x then
    y), observer (27) on A_n: r = G_rf(i Omega) [1, -i]^T with
    G_rf(s) = V C (sI - A_n + L C)^-1 (sI - A_n) (sI - A_G)^-1 F.
    """
    n = A_n.shape[0]
    s = 1j * float(omega_rad_s) * np.eye(n)
    x = np.linalg.solve(s - A_G, F @ np.array([1.0, -1.0j]))
    return V @ C @ np.linalg.solve(s - A_n + L @ C, (s - A_n) @ x)


def fault_to_healthy_ratio(kit: DesignKit, A_n: np.ndarray, B: np.ndarray, C: np.ndarray,
                           F: np.ndarray, L: np.ndarray, V: np.ndarray,
                           recordings: Sequence[Recording], settle_s: float,
                           fault_kg_m: float) -> dict:
    """The Dd criterion of the module docstring for one observer (L, V).

    Parameters
    ----------
    recordings : list of Recording
        Fault-free constant-speed kit recordings.
    settle_s : float
        Initial part of each recording left out (observer transient), s.
    fault_kg_m : float
        Design fault unbalance U_f (kg m) on the left disc.

    Returns
    -------
    dict with ``median`` (the criterion), ``min``, ``max`` of the ratios and the
    median of a/h.
    """
    dt = 1.0 / float(kit.sample_rate_hz)
    k0 = int(round(settle_s / dt))
    ratios, snr = [], []
    for rec in recordings:
        gen = observer_residual_generator(A_n, B, C, L, V, dt)
        r = gen.process(rec.frame(0, rec.n_samples))[k0:]
        h = np.sqrt(np.mean(r**2, axis=0))
        om = float(np.mean(rec.speed_rad_s))
        A_G = np.asarray(kit.identified_model(om)[0], dtype=float)
        g = modelled_fault_gain(A_n, A_G, C, F, L, V, om)
        a = np.abs(g) * om**2 * fault_kg_m / np.sqrt(2.0)
        snr.append(a / h)
        ratios.append(np.sqrt(1.0 + (a / h) ** 2))
    ratios = np.concatenate(ratios)
    return {
        "median": float(np.median(ratios)),
        "min": float(ratios.min()),
        "max": float(ratios.max()),
        "median_fault_over_healthy": float(np.median(np.concatenate(snr))),
    }


def select_dd_level(kit: DesignKit, A_n: np.ndarray, B: np.ndarray, C: np.ndarray,
                    E: np.ndarray, F: np.ndarray, recordings: Sequence[Recording],
                    settle_s: float, fault_kg_m: float) -> tuple[float, list]:
    """``dd="auto"``: the candidate noise level (m) with the largest criterion, and the
    table of all candidates (level, criterion values)."""
    p, q = C.shape[0], E.shape[1]
    E_ext = np.hstack([E, np.zeros((E.shape[0], p))])
    table = []
    for k in DD_CANDIDATE_DECADES:
        level = float(f"{float(kit.noise_std_m) * 10.0**k:.12g}")  # 1e-6, not 9.99..e-7
        L, V = reference_design_scaled(A_n, C, E_ext, noise_dd(p, q, level))
        crit = fault_to_healthy_ratio(kit, A_n, B, C, F, L, V, recordings, settle_s, fault_kg_m)
        table.append({"dd_m": level, **crit})
    best = max(range(len(table)), key=lambda i: (table[i]["median"], -i))
    return table[best]["dd_m"], table


@dataclass
class ReferenceKnowledge:
    """What steps 1 and 2 share: design range, nominal model, E, F, Dd (physical units).

    Attributes
    ----------
    speed_range_rad_s : (float, float)
    nominal_speed_rad_s : float
    A_n, B, C, F, Dd : ndarrays
    estimate : UnknownInputEstimate
        The estimation of E (its ``E`` is :attr:`E`).
    info : dict
        Design facts (estimation, speed range, Dd choice and the criterion table).
    """

    speed_range_rad_s: tuple
    nominal_speed_rad_s: float
    A_n: np.ndarray
    B: np.ndarray
    C: np.ndarray
    F: np.ndarray
    Dd: np.ndarray
    estimate: UnknownInputEstimate
    info: dict
    recordings: list
    settle_s: float
    fault_kg_m: float

    def criterion(self, kit: DesignKit, L: np.ndarray, V: np.ndarray) -> dict:
        """:func:`fault_to_healthy_ratio` of the observer (L, V) on the design recordings."""
        return fault_to_healthy_ratio(
            kit, self.A_n, self.B, self.C, self.F, L, V, self.recordings, self.settle_s,
            self.fault_kg_m,
        )

    @property
    def E(self) -> np.ndarray:
        """Unknown-input matrix E (n, q), force basis: the estimate's (stored once)."""
        return self.estimate.E

    @property
    def E_ext(self) -> np.ndarray:
        n_d = self.Dd.shape[1]
        return np.hstack([self.E, np.zeros((self.E.shape[0], n_d - self.E.shape[1]))])


def _nominal_speed(nominal_speed_rad_s: float | None, lo: float, hi: float) -> float:
    if nominal_speed_rad_s is None:
        return 0.5 * (lo + hi)
    om_n = float(nominal_speed_rad_s)
    if not lo <= om_n <= hi:
        raise ValueError(
            f"nominal_speed_rad_s must lie in the design speed range [{lo}, {hi}] rad/s, "
            f"got {nominal_speed_rad_s!r}"
        )
    return om_n


def _given_dd(dd: str | float | ArrayLike, kit: DesignKit, p: int,
              q: int) -> tuple[np.ndarray, float | None]:
    """(Dd, level in m or None for an array) of a ``dd`` other than ``"auto"``."""
    if isinstance(dd, str):
        if dd != "noise":
            raise ValueError(f"dd must be 'auto', 'noise', a level in m or an array, got {dd!r}")
        level = float(kit.noise_std_m)
        return noise_dd(p, q, level), level
    if np.isscalar(dd):
        return noise_dd(p, q, float(dd)), float(dd)
    Dd = np.atleast_2d(np.asarray(dd, dtype=float))
    if Dd.shape[0] != p or Dd.shape[1] < q:
        raise ValueError(f"dd as an array must have shape ({p}, >= {q}), got {Dd.shape}")
    return Dd, None


def reference_knowledge(
    kit: DesignKit,
    *,
    speed_range: str | Sequence[float] = "operating",
    speed_band: float = 0.05,
    nominal_speed_rad_s: float | None = None,
    dd: str | float | ArrayLike = "auto",
    n_directions: int | str = 2,
    speeds_hz: Sequence[float] | None = None,
    estimation: str = "observer",
    rel_threshold: float = DEFAULT_REL_THRESHOLD,
    estimation_duration_s: float = 0.5,
    design_fault_g_mm: float = PAPER_TESTRIG_FAULT_G_MM,
) -> ReferenceKnowledge:
    """Assemble :class:`ReferenceKnowledge` from ``kit`` (design-kit API only)."""
    lo, hi = design_speed_range(kit, speed_range, speed_band)
    om_n = _nominal_speed(nominal_speed_rad_s, lo, hi)
    speeds = estimation_speeds_rad_s(kit, speeds_hz)
    settle_s = min(0.2, 0.5 * float(estimation_duration_s))
    est = estimate_unknown_input_matrix(
        kit,
        speeds,
        method=estimation,
        design_model="physical",
        basis="force",
        n_directions=n_directions,
        rel_threshold=rel_threshold,
        duration_s=estimation_duration_s,
        settle_s=settle_s,
    )
    E = est.E
    A_n, B, C = (np.asarray(M, dtype=float) for M in kit.identified_model(om_n))
    F = np.asarray(kit.fault_input("left"), dtype=float)
    info = dict(est.info())
    info["speed_range_rad_s"] = [lo, hi]
    info["nominal_speed_rad_s"] = om_n
    if not float(design_fault_g_mm) > 0:
        raise ValueError(f"design_fault_g_mm must be > 0 g mm, got {design_fault_g_mm!r}")
    fault_kg_m = float(design_fault_g_mm) * 1e-6
    info["design_fault_g_mm"] = float(design_fault_g_mm)
    # the recordings E was estimated from (same speeds, duration and seeds: memoised)
    recs = [
        kit.fault_free_recording(float(om), duration_s=estimation_duration_s, seed=i)
        for i, om in enumerate(speeds)
    ]
    if isinstance(dd, str) and dd == "auto":
        level, info["dd_criterion"] = select_dd_level(
            kit, A_n, B, C, E, F, recs, settle_s, fault_kg_m
        )
        Dd, info["dd_m"] = noise_dd(C.shape[0], E.shape[1], level), level
    else:
        Dd, info["dd_m"] = _given_dd(dd, kit, C.shape[0], E.shape[1])
    info["dd"] = dd if isinstance(dd, (str, float, int)) else "array"
    return ReferenceKnowledge(
        speed_range_rad_s=(lo, hi),
        nominal_speed_rad_s=om_n,
        A_n=A_n,
        B=B,
        C=C,
        F=F,
        Dd=Dd,
        estimate=est,
        info=info,
        recordings=recs,
        settle_s=settle_s,
        fault_kg_m=fault_kg_m,
    )


#: Parameters of :func:`reference_knowledge` that the ``riccati`` and ``mmp`` detectors share
#: (stored on the detector under the same names).
REFERENCE_PARAMS = (
    "speed_range",
    "speed_band",
    "nominal_speed_rad_s",
    "dd",
    "n_directions",
    "speeds_hz",
    "estimation",
    "rel_threshold",
    "estimation_duration_s",
    "design_fault_g_mm",
)


def reference_knowledge_of(detector: BaseDetector, kit: DesignKit) -> ReferenceKnowledge:
    """:func:`reference_knowledge` with the :data:`REFERENCE_PARAMS` read from ``detector``."""
    return reference_knowledge(kit, **{name: getattr(detector, name) for name in REFERENCE_PARAMS})


@dataclass(eq=False, repr=False)
class RiccatiDetector(BaseDetector):
    """Step-1 reference observer of the model-matching design (eq. (31)) as a detector.

    The optimal nominal fault detection filter on A_n = A_G(Omega_n), with E estimated
    from fault-free kit data and Dd chosen by the fault-to-healthy residual criterion
    (module docstring). No LMIs, no speed scheduling: one LTI filter for the whole range.

    Parameters
    ----------
    speed_range : {"operating", "whole"} or (lo, hi)
        Design speed range (rad/s); it fixes the default nominal speed (its centre).
    speed_band : float
        Relative half-width of the band around the operating speed (``"operating"``).
    nominal_speed_rad_s : float or None
        Speed of A_n (rad/s), inside the design range; None = centre of the range.
    dd : "auto", "noise", float or (p, n_d) array
        Disturbance output matrix Dd (module docstring).
    design_fault_g_mm : float
        Design fault U_f (g mm) of the ``dd="auto"`` criterion.
    n_directions : int or "auto"
        Columns of E.
    speeds_hz : sequence of float or None
        Speeds of the estimation recordings (Hz); None = 5 speeds over the range.
    estimation : {"observer", "deconvolution"}
    rel_threshold, estimation_duration_s : see
        :func:`~rotorfdi_bench.detectors.estimation.estimate_unknown_input_matrix`.
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "riccati"

    speed_range: str | Sequence[float] = "operating"
    speed_band: float = 0.05
    nominal_speed_rad_s: float | None = None
    dd: str | float | ArrayLike = "auto"
    design_fault_g_mm: float = PAPER_TESTRIG_FAULT_G_MM
    n_directions: int | str = 2
    speeds_hz: Sequence[float] | None = None
    estimation: str = "observer"
    rel_threshold: float = DEFAULT_REL_THRESHOLD
    estimation_duration_s: float = 0.5

    def _design(self, kit: DesignKit) -> dict:
        know = reference_knowledge_of(self, kit)
        L, V = reference_design_scaled(know.A_n, know.C, know.E_ext, know.Dd)
        self.E_, self.L_, self.V_ = know.E, L, V
        self.generator_ = observer_residual_generator(
            know.A_n, know.B, know.C, L, V, 1.0 / kit.sample_rate_hz
        )
        poles = np.linalg.eigvals(know.A_n - L @ know.C)
        info = dict(know.info)
        info["pole_max_real"] = float(np.max(poles.real))
        info["pole_max_modulus"] = float(np.max(np.abs(poles)))
        info["observer_stable"] = bool(np.max(poles.real) < 0)
        info["fault_to_healthy_ratio"] = know.criterion(kit, L, V)
        return info

    def _generator_reset(self) -> None:
        self.generator_.reset()

    def _generator_process(self, frame: Frame) -> np.ndarray:
        return self.generator_.process(frame)
