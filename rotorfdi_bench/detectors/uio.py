"""Unknown input observer (paper Sec. 3.2.1, (19)-(25), Figure 4).

.. math::

    z' = F z + T B u + K y, \\quad \\hat x = z + H y, \\quad r = y - C \\hat x,

    (I - H C) E = 0, \\; T = I - H C, \\; F = T A - K_1 C, \\; K = K_1 + F H,

so that the estimation error obeys e' = F e whatever the unknown input d (25). It
exists iff rank(C E) = rank(E) and (C, T A) is detectable; H = E (C E)^+ is the
minimum-norm solution of (21).

K_1 comes from pole placement on ((T A)^T, C^T). Default poles, as in the paper
(Sec. 4.1): eigenvalues of T A lying far left (real part below ``-far_left_factor``
times the largest plant pole modulus) are kept - moving them is numerically
delicate; the others are placed at ``pole_shift`` (10) times the real parts of the
plant poles (lowest modulus first), imaginary parts unchanged, i.e. "a region 10
times further left than the poles of the original system". Explicit ``poles`` override.
Kept poles are left untouched by a partial placement on the orthogonal complement of
their invariant subspace (ordered real Schur form), in a canonical basis of it.

The placement is exact *and* canonical
(:func:`~rotorfdi_bench.detectors.numerics.assign_observer_poles`): with several outputs
the poles do not fix K_1, and the isotropic rotor repeats every target pole, which made
``scipy.signal.place_poles`` resolve the freedom by round-off. The residual generator is
realised in the eigenvector coordinates of the placement (F = Lambda exactly; with kept
modes block triangular, :class:`~rotorfdi_bench.detectors.numerics.ErrorCoordinates`)
and then balanced (:func:`~rotorfdi_bench.detectors.numerics.balanced_realization`): in
the design coordinates the error dynamics of the 8-sensor UIO (very large gains) are so
non-normal that the sample recursion loses most significant digits.

The detector (:class:`UIODetector`) designs on the zero-speed model A = A_G(0) with
E estimated from the kit's fault-free recordings (gyroscopic effect and unbalances as
unknown inputs), and is discretised for the sample rate with a triangle hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from .base import BaseDetector
from .estimation import (  # the speed helpers are re-exported (public here before)
    DEFAULT_REL_THRESHOLD,
    default_estimation_speeds,
    estimate_unknown_input_matrix,
    estimation_speeds_rad_s,
)
from .lti import LinearInitialState, LinearResidualGenerator, modal_scaling
from .numerics import (
    ErrorCoordinates,
    balanced_realization,
    modal_pairs,
    place_free_modes,
)

if TYPE_CHECKING:  # annotations only
    from ..episodes.recording import Frame
    from .kit import DesignKit

__all__ = [
    "UIODesign",
    "ErrorCoordinates",
    "check_uio_existence",
    "design_uio",
    "default_uio_poles",
    "UIODetector",
    "default_estimation_speeds",
    "estimation_speeds_rad_s",
]


def _rank(M: np.ndarray, rtol: float = 1e-9) -> int:
    s = np.linalg.svd(np.asarray(M, dtype=float), compute_uv=False)
    return int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0


def check_uio_existence(
    A: ArrayLike, C: ArrayLike, E: ArrayLike, rtol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Check the UIO existence conditions; return (H, T).

    Raises
    ------
    ValueError
        ``"rank(CE) = r1 != rank(E) = r2"`` or ``"(C, TA) is not detectable"`` with the
        offending mode.
    """
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    E = np.asarray(E, dtype=float)
    if E.ndim != 2 or E.shape[0] != A.shape[0] or E.shape[1] == 0:
        raise ValueError(f"E must have shape ({A.shape[0]}, q >= 1), got {E.shape}")
    rE, rCE = _rank(E, rtol), _rank(C @ E, rtol)
    if rCE != rE:
        raise ValueError(
            f"UIO does not exist: rank(CE) = {rCE} != rank(E) = {rE} "
            f"(need at least as many independent measurements as unknown inputs, "
            f"and C E of full rank)"
        )
    CE = C @ E
    H = E @ np.linalg.pinv(CE, rcond=rtol)
    T = np.eye(A.shape[0]) - H @ C
    TA = T @ A
    lam = np.linalg.eigvals(TA)
    # PBH test relative to the size of the plant (T A can be much larger when C E is
    # poorly conditioned; that must not hide a genuinely observable mode)
    scale = max(np.linalg.norm(A, 2), 1.0)
    for mu in lam:
        if mu.real < -1e-9 * scale:
            continue
        M = np.vstack([mu * np.eye(A.shape[0]) - TA, C.astype(complex)])
        smin = np.linalg.svd(M, compute_uv=False)[-1]
        if smin <= 1e-10 * scale:
            raise ValueError(
                f"UIO does not exist: (C, TA) is not detectable "
                f"(mode {mu:.4g} of TA is unobservable and not stable)"
            )
    return H, T


def default_uio_poles(
    A: np.ndarray,
    TA: np.ndarray,
    pole_shift: float = 10.0,
    far_left_factor: float = 5.0,
    n_place: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Paper's rule: (kept far-left eigenvalues of TA, target poles for the others).

    ``n_place`` (default: n minus the far-left count) targets are the plant poles of
    lowest modulus with ``pole_shift`` times their real part.
    """
    lam_plant = np.linalg.eigvals(A)
    lam_ta = np.linalg.eigvals(TA)
    limit = -far_left_factor * np.abs(lam_plant).max()
    kept = lam_ta[lam_ta.real < limit]
    if n_place is None:
        n_place = A.shape[0] - kept.size
    order = np.lexsort((lam_plant.imag, np.abs(lam_plant)))
    base = lam_plant[order][:n_place]
    target = pole_shift * base.real + 1j * base.imag
    # keep conjugate pairs complete: if truncation split a pair, make the last one real
    if np.sum(np.abs(target.imag) > 0) % 2:
        target[-1] = target[-1].real
    return kept, target


def unobservable_modes(
    TA: np.ndarray, C: np.ndarray, scale: float, rtol: float = 1e-10
) -> np.ndarray:
    """Eigenvalues of TA that fail the PBH rank test with C (relative to ``scale``)."""
    lam = np.linalg.eigvals(TA)
    n = TA.shape[0]
    out = []
    for mu in lam:
        M = np.vstack([mu * np.eye(n) - TA, np.asarray(C, dtype=complex)])
        if np.linalg.svd(M, compute_uv=False)[-1] <= rtol * scale:
            out.append(mu)
    return np.asarray(out, dtype=complex)


@dataclass
class UIODesign:
    """UIO matrices (in the coordinates of the given model) and design facts."""

    F: np.ndarray
    T: np.ndarray
    H: np.ndarray
    K: np.ndarray
    K1: np.ndarray
    TB: np.ndarray
    C: np.ndarray
    E: np.ndarray
    poles: np.ndarray
    kept_poles: np.ndarray
    target_poles: np.ndarray
    info: dict = field(default_factory=dict)
    #: coordinates w = S z with exact error dynamics (:class:`ErrorCoordinates`)
    coordinates: ErrorCoordinates | None = None

    def decoupling_error(self) -> float:
        """||(I - HC) E|| / ||E|| (spectral norms)."""
        return float(np.linalg.norm(self.T @ self.E, 2) / np.linalg.norm(self.E, 2))

    def residual_generator(self, dt_s: float) -> LinearResidualGenerator:
        """r = (I - C H) y - C z, z' = F z + T B u + K y, triangle hold at ``dt_s``."""
        p = self.C.shape[0]
        x0_map = np.linalg.pinv(self.C) - self.H  # z0 = x0 - H y0 with x0 = C^+ y0
        F, TB, K, Cr = self.F, self.TB, self.K, -self.C
        if self.coordinates is not None:
            # the same input-output map in w = S z: w' = F_w w + S TB u
            # + (S K1 + F_w S H) y, r = (I - CH) y - C S^-1 w. Exact poles, and none of
            # the cancellations of the ~1e13 gains in F z + K y
            co = self.coordinates
            F, TB, K = co.F, co.S @ TB, co.SK1 + co.F @ (co.S @ self.H)
            Cr = -self.C @ co.S_inv
            x0_map = co.S @ x0_map
        # balanced coordinates (round-off, see the module doc)
        balanced = balanced_realization(F, np.hstack([TB, K]), Cr)
        if balanced is not None:
            F, B, Cr, T, _ = balanced
            TB, K = B[:, : TB.shape[1]], B[:, TB.shape[1] :]
            x0_map = T @ x0_map
        return LinearResidualGenerator(
            F,
            TB,
            K,
            Cr,
            np.zeros((p, self.TB.shape[1])),
            np.eye(p) - self.C @ self.H,
            dt_s,
            x0_of_y=LinearInitialState(x0_map),
        )


def design_uio(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    E: ArrayLike,
    poles: ArrayLike | None = None,
    pole_shift: float = 10.0,
    far_left_factor: float = 5.0,
) -> UIODesign:
    """Design the UIO (19)-(24).

    Parameters
    ----------
    A, B, C : ndarrays
        Design model (continuous, 1/s); u in V, y in m.
    E : (n, q) ndarray
        Unknown-input distribution.
    poles : array_like or None
        All n observer poles (1/s); None = paper rule (:func:`default_uio_poles`).
    pole_shift, far_left_factor : float
        Parameters of the paper rule.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    E = np.asarray(E, dtype=float)
    n = A.shape[0]
    if not pole_shift >= 1:
        raise ValueError(f"pole_shift must be >= 1, got {pole_shift!r}")
    if not far_left_factor > 0:
        raise ValueError(f"far_left_factor must be > 0, got {far_left_factor!r}")
    # modal scaling (similarity) for numerics; the residual is invariant
    sc = modal_scaling(A)
    As = sc[:, None] * A / sc[None, :]
    Bs, Es, Cs = sc[:, None] * B, sc[:, None] * E, C / sc[None, :]
    H, T = check_uio_existence(As, Cs, Es)
    r_ce = _rank(Cs @ Es)
    if r_ce >= Cs.shape[0]:
        raise ValueError(
            f"UIO residual would be identically zero: rank(CE) = {r_ce} equals the number of "
            f"outputs p = {Cs.shape[0]}, so no output combination is left free of the unknown "
            "inputs; use fewer directions (n_directions < n_sensors)"
        )
    TA = T @ As
    lam_ta = np.linalg.eigvals(TA)
    # stable modes of TA that C cannot see (detectable, not observable) cannot be moved:
    # they are kept, like the paper's far-left pair
    unobs = unobservable_modes(TA, Cs, max(np.linalg.norm(As, 2), 1.0))
    limit = -far_left_factor * np.abs(np.linalg.eigvals(As)).max()

    def is_unobservable(z: complex) -> bool:
        return unobs.size > 0 and bool(np.min(np.abs(unobs - z)) <= 1e-7 * max(1.0, abs(z)))

    if poles is None:

        def keep_fn(re: float, im: float) -> bool:
            return bool(re < limit) or is_unobservable(complex(re, im))
    else:

        def keep_fn(re: float, im: float) -> bool:
            return is_unobservable(complex(re, im))

    _, _, n_kept = sla.schur(TA.T, output="real", sort=keep_fn)
    target = _target_poles(poles, As, TA, pole_shift, far_left_factor, n_kept)
    kept = np.array([z for z in lam_ta if keep_fn(z.real, z.imag)], dtype=complex)
    modal = n % 2 == 0 and not np.all(sc == 1.0)
    K1, coords = place_free_modes(TA, Cs, keep_fn, target, modal_pairs(n) if modal else None)
    F = TA - K1 @ Cs
    # checked on F = TA - K1 C itself (independent of the coordinates the generator uses)
    achieved = np.linalg.eigvals(F)
    if np.max(achieved.real) >= 0:
        raise ValueError("UIO pole placement failed: F is not stable")
    K = K1 + F @ H
    design = UIODesign(F, T, H, K, K1, T @ Bs, Cs, Es, achieved, kept, target,
                       coordinates=coords)
    design.info = _design_info(design, lam_ta)
    return design


def _target_poles(poles: ArrayLike | None, As: np.ndarray, TA: np.ndarray, pole_shift: float,
                  far_left_factor: float, n_kept: int) -> np.ndarray:
    """The ``n - n_kept`` poles (1/s) to place: the paper rule, or the given ``poles``."""
    n = As.shape[0]
    n_place = n - n_kept
    if poles is None:
        return default_uio_poles(As, TA, pole_shift, far_left_factor, n_place)[1]
    target = np.asarray(poles, dtype=complex).ravel()
    if target.size == n and n_kept:
        raise ValueError(
            f"poles must hold {n_place} values: {n_kept} modes of TA are "
            "unobservable and stay where they are"
        )
    if target.size != n_place:
        raise ValueError(f"poles must hold {n_place} values, got {target.size}")
    if np.any(target.real >= 0):
        raise ValueError("poles must all have negative real parts (1/s)")
    return target


def _design_info(design: UIODesign, lam_ta: np.ndarray) -> dict:
    """Design facts of a placed UIO (ranks, decoupling, poles; ``lam_ta`` = eig(TA))."""
    achieved, kept, coords = design.poles, design.kept_poles, design.coordinates
    err = _pole_match_error(achieved, np.concatenate([kept, design.target_poles]))
    return {
        "rank_E": _rank(design.E),
        "rank_CE": _rank(design.C @ design.E),
        "decoupling_error": design.decoupling_error(),
        "poles_re_im": [[float(p.real), float(p.imag)] for p in _sorted(achieved)],
        "kept_poles_re_im": [[float(p.real), float(p.imag)] for p in _sorted(kept)],
        "ta_poles_re_im": [[float(p.real), float(p.imag)] for p in _sorted(lam_ta)],
        "pole_placement_rel_error": err,
        # cond(X) of the free part's F_r = X^-T Lambda X^T (robustness of the placement)
        "placement_eigenvector_condition": None if coords is None
        else coords.eigenvector_condition,
        "stable": bool(np.max(achieved.real) < 0),
    }


def _sorted(p: ArrayLike) -> np.ndarray:
    p = np.asarray(p)
    return p[np.lexsort((p.imag, p.real))]


def _pole_match_error(a: ArrayLike, b: ArrayLike) -> float:
    a = list(np.asarray(a, dtype=complex))
    worst = 0.0
    for z in np.asarray(b, dtype=complex):
        i = int(np.argmin([abs(z - w) for w in a]))
        worst = max(worst, abs(z - a[i]) / max(abs(z), 1.0))
        a.pop(i)
    return float(worst)


@dataclass(eq=False, repr=False)
class UIODetector(BaseDetector):
    """Unknown input observer on the zero-speed model (gyroscopic effect as unknown input).

    Parameters
    ----------
    n_directions : int or "auto"
        Columns of E ("auto": largest singular-value drop, capped at n_sensors - 2 so
        that the residual keeps two free output combinations; the paper finds 6 for the
        whole speed range with 8 sensors, 2 for a narrow range).
    speeds_hz : sequence of float or None
        Speeds (Hz) of the fault-free estimation recordings; None = 5 speeds covering
        the kit's range (paper Sec. 4.1). Use e.g. ``[47.0]`` with ``n_directions=2``
        for the 4-sensor rig (paper Sec. 5).
    estimation : {"observer", "deconvolution"}
    n_modes : int or None
        Modes assumed excited in the estimation (default min(n_sensors, n/2)).
    rel_threshold : float
    estimation_duration_s : float
    poles : array_like or None
        Explicit observer poles (1/s).
    pole_shift, far_left_factor : float
        Paper pole rule.
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "uio"

    n_directions: int | str = "auto"
    speeds_hz: Sequence[float] | None = None
    estimation: str = "observer"
    n_modes: int | None = None
    rel_threshold: float = DEFAULT_REL_THRESHOLD
    estimation_duration_s: float = 0.5
    poles: ArrayLike | None = None
    pole_shift: float = 10.0
    far_left_factor: float = 5.0

    def _design(self, kit: DesignKit) -> dict:
        A, B, C = (np.asarray(M, dtype=float) for M in kit.zero_speed_model())
        speeds = estimation_speeds_rad_s(kit, self.speeds_hz)
        est = estimate_unknown_input_matrix(
            kit,
            speeds,
            method=self.estimation,
            design_model="zero_speed",
            basis="position",
            n_modes=self.n_modes,
            n_directions=self.n_directions,
            rel_threshold=self.rel_threshold,
            duration_s=self.estimation_duration_s,
            settle_s=min(0.2, 0.5 * self.estimation_duration_s),
        )
        n_auto = est.n_directions
        if isinstance(self.n_directions, str):
            # with q = p every output combination is spent on decoupling (I - CH = 0) and
            # the residual is identically zero: keep at least 2 free combinations
            # (a synchronous fault has two components)
            cap = max(1, C.shape[0] - 2)
            if est.n_directions > cap:
                est.E = est.E[:, :cap]
                est.n_directions = cap
        self.E_ = est.E
        self.estimate_ = est
        self.design_ = design_uio(A, B, C, est.E, self.poles, self.pole_shift, self.far_left_factor)
        self.generator_ = self.design_.residual_generator(1.0 / kit.sample_rate_hz)
        info = est.info()
        info["n_directions_auto"] = int(n_auto)
        info.update(self.design_.info)
        info["model"] = "zero_speed"
        # closed-form design; "verified" = decoupling and stability checked independently
        info["verified"] = bool(info["decoupling_error"] <= 1e-9 and info["stable"])
        info["gamma"] = None
        info["solver_status"] = "closed_form"
        return info

    def _generator_reset(self) -> None:
        self.generator_.reset()

    def _generator_process(self, frame: Frame) -> np.ndarray:
        return self.generator_.process(frame)
