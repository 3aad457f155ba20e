"""Model-matching fault detection observer (``mmp``, paper Secs. 3.2.2, 3.3, 4.2).

:class:`MMPDetector` assembles the :class:`~.problem.MMPProblem` of a design kit
(model family, estimated E, Dd), solves it through the design cache
(:func:`~.cache.cached_design_mmp`), verifies the design independently
(:func:`~.problem.verify_mmp`) and runs the residual generator (27):
x_hat' = A_n x_hat + B u + L (y - C x_hat), r = V (y - C x_hat).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..base import BaseDetector
from ..estimation import DEFAULT_REL_THRESHOLD, estimate_unknown_input_matrix
from ..uio import estimation_speeds_rad_s
from .cache import cached_design_mmp
from .problem import MMPProblem, verify_mmp

if TYPE_CHECKING:  # annotations only
    from ...episodes.recording import Frame
    from ..evaluation import ResidualEvaluator
    from ..kit import DesignKit

__all__ = ["MMPDetector"]


class MMPDetector(BaseDetector):
    """Model-matching fault detection observer (gyroscopic effect as model uncertainty).

    Parameters
    ----------
    model : {"physical", "identified"}
        Physical model A_G(Omega) = A + Omega A_g (vertices 0 and Omega_max) or
        identified models at ``n_grid`` speeds (grid vertices).
    n_grid : int
        Grid size for ``model="identified"`` (>= 2).
    nominal_speed_rad_s : float or None
        Speed of the nominal model A_n; None = Omega_max / 2 (paper).
    dd : "noise", float or (p, n_d) array
        Disturbance output matrix Dd (see module docstring).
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
        nominal_speed_rad_s: float | None = None,
        dd: str | float | ArrayLike = "noise",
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
        self.nominal_speed_rad_s = nominal_speed_rad_s
        self.dd = dd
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
        """The :class:`MMPProblem` of this configuration for ``kit`` (also used by the CLI)."""
        if self.model not in ("physical", "identified"):
            raise ValueError(f"model must be 'physical' or 'identified', got {self.model!r}")
        nom = kit.nominal_model()
        omax = float(kit.max_speed_rad_s)
        om_n = 0.5 * omax if self.nominal_speed_rad_s is None else float(self.nominal_speed_rad_s)
        if not 0 <= om_n <= omax:
            raise ValueError(f"nominal_speed_rad_s must lie in [0, {omax}] rad/s, got {om_n!r}")
        if self.model == "physical":
            omegas = np.array([0.0, omax])
            A_vertices = [nom.A(om) for om in omegas]
            A_n = nom.A(om_n)
            A_of = nom.A
        else:
            if int(self.n_grid) < 2:
                raise ValueError(f"n_grid must be an integer >= 2, got {self.n_grid!r}")
            omegas = np.linspace(0.0, omax, int(self.n_grid))
            A_vertices = [np.asarray(kit.identified_model(om)[0], dtype=float) for om in omegas]
            A_n = np.asarray(kit.identified_model(om_n)[0], dtype=float)

            # piecewise-linear interpolation between identified models
            def A_of(om: float) -> np.ndarray:
                i = int(np.clip(np.searchsorted(omegas, om) - 1, 0, len(omegas) - 2))
                t = (om - omegas[i]) / (omegas[i + 1] - omegas[i])
                return (1 - t) * A_vertices[i] + t * A_vertices[i + 1]

        speeds = estimation_speeds_rad_s(kit, self.speeds_hz)
        est = estimate_unknown_input_matrix(
            kit,
            speeds,
            method=self.estimation,
            design_model="physical",
            basis="force",
            n_directions=self.n_directions,
            rel_threshold=self.rel_threshold,
            duration_s=self.estimation_duration_s,
            settle_s=min(0.2, 0.5 * self.estimation_duration_s),
        )
        E = est.E
        p = nom.C.shape[0]
        if isinstance(self.dd, str):
            if self.dd != "noise":
                raise ValueError(
                    f"dd must be 'noise', a noise level in m or an array, got {self.dd!r}"
                )
            Dd = np.hstack([np.zeros((p, E.shape[1])), float(kit.noise_std_m) * np.eye(p)])
        elif np.isscalar(self.dd):
            if not float(self.dd) > 0:
                raise ValueError(f"dd as a noise level must be > 0 m, got {self.dd!r}")
            Dd = np.hstack([np.zeros((p, E.shape[1])), float(self.dd) * np.eye(p)])
        else:
            Dd = np.asarray(self.dd, dtype=float)
        B = np.asarray(kit.zero_speed_model()[1], dtype=float)
        C = np.asarray(nom.C, dtype=float)
        F = np.asarray(kit.fault_input("left"), dtype=float)
        prob = MMPProblem(
            A_vertices, A_n, B, C, E, F, Dd, omegas, float(self.delta), float(self.radius)
        )
        self.estimate_ = est
        return prob, A_of, est.info()

    def _design(self, kit: DesignKit) -> dict:
        t0 = time.perf_counter()
        prob, A_of, est_info = self.problem(kit)
        omax = float(kit.max_speed_rad_s)
        grid = np.linspace(0.0, omax, int(self.verify_points))
        checks = []  # the cache verifies cached and fresh designs; a failed one raises

        def verify_design(d):
            checks.append(verify_mmp(prob, d, grid, A_of))
            return checks[-1]

        design, from_cache, key = cached_design_mmp(prob, self.cache_dir, bool(self.cache),
                                                    verify_design=verify_design)
        check = checks[-1]
        self.problem_ = prob
        self.design_ = design
        self.L_, self.V_ = design.L, design.V
        self.generator_ = design.residual_generator(
            prob.A_nominal, prob.B, prob.C, 1.0 / kit.sample_rate_hz
        )
        info = dict(est_info)
        info.update(design.info)
        info.update(check)
        info["design_time_s"] = design.info["design_time_s"]
        info["from_cache"] = from_cache
        info["cache_key"] = key
        info["model"] = self.model
        info["nominal_speed_rad_s"] = float(
            0.5 * omax if self.nominal_speed_rad_s is None else self.nominal_speed_rad_s
        )
        info["vertices_rad_s"] = [float(o) for o in prob.omegas_rad_s]
        info["delta"] = prob.delta
        info["radius"] = prob.radius
        info["dd"] = self.dd if isinstance(self.dd, (str, float, int)) else "array"
        info["total_design_time_s"] = time.perf_counter() - t0
        return info

    def _generator_reset(self) -> None:
        self.generator_.reset()

    def _generator_process(self, frame: Frame) -> np.ndarray:
        return self.generator_.process(frame)
