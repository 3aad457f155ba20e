"""Clarabel solve of the model-matching LMIs with fallback settings (used by :mod:`.problem`).

A solve that is only ``optimal_inaccurate`` is retried with the next entry of
:data:`SOLVER_SETTINGS`; the best solve is kept (optimal over optimal_inaccurate), and every
attempt is recorded. cvxpy's warning for an inaccurate solution is not raised: the status
is decided on here and in the independent verification (:mod:`.verify`).
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["SOLVER_SETTINGS", "solve_lmis"]

#: Clarabel settings tried in turn until a solve is "optimal" (tol_gap_rel and tol_feas are
#: factors of the caller's tolerances); the best solve is kept (optimal over
#: optimal_inaccurate).
SOLVER_SETTINGS = (
    # on the balanced model (:func:`.problem._plant_block_scale`) Clarabel's default static
    # regularisation usually solves to optimal; the fallbacks: a larger regularisation,
    # then a 10x looser feasibility tolerance (the dual residual of the 8-sensor problem
    # stalls at 3e-8)
    {"tol_gap_rel": 1.0, "tol_feas": 1.0, "static_regularization_constant": 1e-8},
    {"tol_gap_rel": 1.0, "tol_feas": 1.0, "static_regularization_constant": 1e-6},
    {"tol_gap_rel": 1.0, "tol_feas": 10.0, "static_regularization_constant": 1e-8},
    {"tol_gap_rel": 10.0, "tol_feas": 100.0, "static_regularization_constant": 1e-5},
)


def solve_lmis(problem, variables, tol_gap_rel, tol_feas, max_iter, verbose):
    """Solve with the :data:`SOLVER_SETTINGS` in turn until "optimal"; returns
    ``(status, values or None, attempts)``."""
    import cvxpy as cp

    attempts, best = [], None
    for opts in SOLVER_SETTINGS:
        tol = opts["tol_gap_rel"] * tol_gap_rel
        feas = opts["tol_feas"] * tol_feas
        extra = {k: v for k, v in opts.items() if k not in ("tol_gap_rel", "tol_feas")}
        # cvxpy warns (UserWarning) on an inaccurate solution: the status is recorded and
        # decided on here and in the verification instead
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            try:
                problem.solve(
                    solver="CLARABEL",
                    verbose=verbose,
                    tol_gap_rel=tol,
                    tol_gap_abs=tol,
                    tol_feas=feas,
                    max_iter=max_iter,
                    **extra,
                )
                status = str(problem.status)
            except cp.error.SolverError as exc:
                status = f"solver_error: {exc}"
        stats = problem.solver_stats
        attempts.append(
            {
                **opts,
                "tol_gap_rel": tol,
                "tol_feas": feas,
                "status": status,
                "iterations": int(stats.num_iters)
                if stats is not None and stats.num_iters
                else None,
                "solve_time_s": float(stats.solve_time)
                if stats is not None and stats.solve_time
                else None,
            }
        )
        if status in ("optimal", "optimal_inaccurate") and all(
            v.value is not None for v in variables
        ):
            if best is None or status == "optimal":
                best = (status, [np.array(v.value, dtype=float) for v in variables])
            if status == "optimal":
                break
    if best is None:
        return "failed", None, attempts
    return best[0], best[1], attempts
