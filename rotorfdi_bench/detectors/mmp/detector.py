"""Model-matching fault detection observer (``mmp``, paper Secs. 3.2.2, 3.3, 4.2).

:class:`MMPDetector` assembles the :class:`~.problem.MMPProblem` of a design kit
(model family over the design speed range, estimated E, Dd chosen by the criterion of
:mod:`~rotorfdi_bench.detectors.riccati`), solves it through the design cache
(:func:`~.cache.cached_verified_design_mmp`), verifies the design independently
(:func:`~.verify.verify_mmp`, including the degeneracy check; a cached design's stored
result of the same verification is reused) and runs the residual
generator (27): x_hat' = A_n x_hat + B u + L (y - C x_hat), r = V (y - C x_hat).

A degenerate design (gamma >= 0.999 ||G_ref||_inf, see :mod:`.verify`) is still used
as the detector's filter, but reported with ``verified: false``; the step-1 reference
filter alone is the ``riccati`` detector.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..base import BaseDetector
from ..estimation import DEFAULT_REL_THRESHOLD
from ..riccati import PAPER_TESTRIG_FAULT_G_MM, reference_knowledge_of
from .cache import cached_verified_design_mmp
from .problem import MMPDesign, MMPProblem
from .verify import verify_mmp

if TYPE_CHECKING:  # annotations only
    from ...episodes.recording import Frame
    from ..evaluation import ResidualEvaluator
    from ..kit import DesignKit

__all__ = ["MMPDetector", "VERIFY_RTOL", "verification_key"]

#: Relative tolerance of the detector's verification (``verify_mmp``'s ``rtol``).
VERIFY_RTOL = 1e-2


def verification_key(grid_rad_s: np.ndarray, A_of: Callable[[float], np.ndarray]) -> str:
    """Identity of a verification: SHA-256 of its speed grid (rad/s), the model family
    A(Omega) on that grid and the tolerance (the problem and the code have their own
    digest, the cache entry's key)."""
    h = hashlib.sha256(f"verify_mmp rtol={VERIFY_RTOL!r}".encode())
    grid = np.ascontiguousarray(grid_rad_s, dtype=float)
    h.update(grid.tobytes())
    for om in grid:
        h.update(np.ascontiguousarray(A_of(float(om)), dtype=float).tobytes())
    return h.hexdigest()


class MMPDetector(BaseDetector):
    """Model-matching fault detection observer (gyroscopic effect as model uncertainty).

    Parameters
    ----------
    model : {"physical", "identified"}
        Physical model A_G(Omega) = A + Omega A_g (vertices at the ends of the design
        speed range) or identified models at ``n_grid`` speeds (grid vertices).
    n_grid : int
        Grid size for ``model="identified"`` (>= 2).
    speed_range : {"operating", "whole"} or (lo, hi)
        Design speed range (rad/s): the scenario's operating range widened to at least
        +-``speed_band`` around its centre, [0, Omega_max] (the paper), or explicit
        (:func:`~rotorfdi_bench.detectors.riccati.design_speed_range`).
    speed_band : float
        Relative half-width of the band around the operating speed.
    nominal_speed_rad_s : float or None
        Speed of the nominal model A_n; None = centre of the design range (the paper's
        Omega_max / 2 for the whole range).
    dd : "auto", "noise", float or (p, n_d) array
        Disturbance output matrix Dd; "auto" = the fault-to-healthy residual criterion
        (:mod:`~rotorfdi_bench.detectors.riccati`).
    design_fault_g_mm : float
        Design fault U_f (g mm) of that criterion (paper's test-rig fault, 14.3 g mm).
    n_directions : int or "auto"
        Columns of E (paper: 2, the unbalance forces; the gyroscopic effect is modelled).
    speeds_hz : sequence of float or None
        Speeds of the estimation recordings; None = 5 speeds over the range.
    estimation : {"observer", "deconvolution"}
    delta, radius : float
        Pole region (1/s), paper: 15 and 1e5.
    verify_points : int
        Speeds of the verification grid.
    cache : bool
        Use the on-disk design cache.
    cache_dir : str or None
    evaluator : ResidualEvaluator or None
        Residual evaluation (None: the default); see
        :class:`~rotorfdi_bench.detectors.base.BaseDetector`.
    """

    name = "mmp"

    def __init__(
        self,
        model: str = "physical",
        n_grid: int = 3,
        speed_range: str | Sequence[float] = "operating",
        speed_band: float = 0.05,
        nominal_speed_rad_s: float | None = None,
        dd: str | float | ArrayLike = "auto",
        design_fault_g_mm: float = PAPER_TESTRIG_FAULT_G_MM,
        n_directions: int | str = 2,
        speeds_hz: Sequence[float] | None = None,
        estimation: str = "observer",
        rel_threshold: float = DEFAULT_REL_THRESHOLD,
        estimation_duration_s: float = 0.5,
        delta: float = 15.0,
        radius: float = 1e5,
        verify_points: int = 41,
        cache: bool = True,
        cache_dir: str | None = None,
        evaluator: ResidualEvaluator | None = None,
    ):
        self.model = model
        self.n_grid = n_grid
        self.speed_range = speed_range
        self.speed_band = speed_band
        self.nominal_speed_rad_s = nominal_speed_rad_s
        self.dd = dd
        self.design_fault_g_mm = design_fault_g_mm
        self.n_directions = n_directions
        self.speeds_hz = speeds_hz
        self.estimation = estimation
        self.rel_threshold = rel_threshold
        self.estimation_duration_s = estimation_duration_s
        self.delta = delta
        self.radius = radius
        self.verify_points = verify_points
        self.cache = cache
        self.cache_dir = cache_dir
        self.evaluator = evaluator

    def problem(self, kit: DesignKit) -> tuple[MMPProblem, Callable[[float], np.ndarray], dict]:
        """The :class:`MMPProblem` of this configuration for ``kit`` (also used by the CLI).

        Returns ``(problem, A_of_omega, info)``: the model family Omega -> A_G(Omega) the
        design claims to cover, and the design facts (estimation, range, Dd choice).
        """
        if self.model not in ("physical", "identified"):
            raise ValueError(f"model must be 'physical' or 'identified', got {self.model!r}")
        if self.model == "identified" and (int(self.n_grid) != self.n_grid or self.n_grid < 2):
            raise ValueError(f"n_grid must be an integer >= 2, got {self.n_grid!r}")
        know = reference_knowledge_of(self, kit)
        lo, hi = know.speed_range_rad_s
        if self.model == "physical":
            omegas = np.array([lo, hi]) if hi > lo else np.array([lo])
            A_of = kit.nominal_model().A
        else:
            omegas = np.linspace(lo, hi, int(self.n_grid)) if hi > lo else np.array([lo])
            grid = [np.asarray(kit.identified_model(om)[0], dtype=float) for om in omegas]

            # piecewise-linear interpolation between the identified models
            def A_of(om: float) -> np.ndarray:
                if len(omegas) == 1:
                    return grid[0]
                i = int(np.clip(np.searchsorted(omegas, om) - 1, 0, len(omegas) - 2))
                t = (om - omegas[i]) / (omegas[i + 1] - omegas[i])
                return (1 - t) * grid[i] + t * grid[i + 1]

        prob = MMPProblem(
            [np.asarray(A_of(om), dtype=float) for om in omegas],
            know.A_n,
            know.B,
            know.C,
            know.E,
            know.F,
            know.Dd,
            omegas,
            float(self.delta),
            float(self.radius),
        )
        self.estimate_ = know.estimate
        self.knowledge_ = know
        return prob, A_of, know.info

    def _design(self, kit: DesignKit) -> dict:
        t0 = time.perf_counter()
        prob, A_of, problem_info = self.problem(kit)
        lo, hi = problem_info["speed_range_rad_s"]
        grid = np.linspace(lo, hi, int(self.verify_points))

        def verify_design(d: MMPDesign) -> dict:
            return verify_mmp(prob, d, grid, A_of, rtol=VERIFY_RTOL)

        # the cache verifies fresh designs and cached ones whose entry holds no passing
        # result of this very verification (grid and model family); a failure raises
        design, check, from_cache, key = cached_verified_design_mmp(
            prob, self.cache_dir, bool(self.cache), verify_design=verify_design,
            verification_key=verification_key(grid, A_of),
        )
        self.problem_ = prob
        self.design_ = design
        self.L_, self.V_ = design.L, design.V
        self.generator_ = design.residual_generator(
            prob.A_nominal, prob.B, prob.C, 1.0 / kit.sample_rate_hz
        )
        info = dict(problem_info)
        info.update(design.info)
        info.update(check)
        info["design_time_s"] = design.info["design_time_s"]
        info["from_cache"] = from_cache
        info["cache_key"] = key
        info["model"] = self.model
        info["vertices_rad_s"] = [float(o) for o in prob.omegas_rad_s]
        info["delta"] = prob.delta
        info["radius"] = prob.radius
        # the Dd criterion of the designed filter and of its reference (31), same data
        info["fault_to_healthy_ratio"] = self.knowledge_.criterion(kit, design.L, design.V)
        info["reference_fault_to_healthy_ratio"] = self.knowledge_.criterion(
            kit, design.L_ref, design.V_ref
        )
        info["total_design_time_s"] = time.perf_counter() - t0
        return info

    def _generator_reset(self) -> None:
        self.generator_.reset()

    def _generator_process(self, frame: Frame) -> np.ndarray:
        return self.generator_.process(frame)
