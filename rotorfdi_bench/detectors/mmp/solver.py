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
    # on the balanced model (:func:`.lmis._plant_block_scale`) Clarabel's default static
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


#: Clarabel settings for the start point of the central-point design (loose: the start
#: only has to lie strictly inside the cones; Newton's method does the rest), tried in
#: turn with the LMI margins of :data:`START_MARGINS`.
START_SETTINGS = (
    # a relative gap near the central point's own (CENTRAL_SUBOPTIMALITY ||G_ref|| over
    # gamma, ~1e-2): the start is then close to it on the central path
    {"tol_gap_rel": 1e-2, "tol_feas": 1e-6, "static_regularization_constant": 1e-8},
    {"tol_gap_rel": 1e-2, "tol_feas": 1e-5, "static_regularization_constant": 1e-6},
)
#: every LMI of the start problem is tightened by this much (scaled units) so that the
#: start is strictly inside the untightened cones despite Clarabel's primal residual
START_MARGINS = (1e-4, 1e-3, 1e-2)


def solve_central(problem, variables, gamma_scale: float, suboptimality: float,
                  max_iter: int, verbose: bool):
    """The central-point design of ``problem`` (:mod:`.central`).

    ``(status, values or None, attempts, central_info)``: status ``"central_point"``
    when Newton's method converged from a Clarabel start, ``"failed"`` otherwise;
    ``values`` of ``variables`` at the central point with t = m / (``suboptimality``
    ``gamma_scale``); ``attempts`` the start solves.
    """
    import types

    import clarabel
    import cvxpy as cp
    import scipy.sparse as sp

    from .central import CentralPointError, ConicData, central_point

    data, chain, inverse = problem.get_problem_data(cp.CLARABEL)
    dims = data["dims"]
    if dims.nonneg or dims.soc or dims.exp or dims.p3d or dims.pnd:
        raise ValueError(f"central point: only zero and PSD cones are supported, got {dims}")
    conic = ConicData(data["P"], data["c"], data["A"], data["b"], dims.zero, dims.psd)
    cones = [clarabel.ZeroConeT(dims.zero)] if dims.zero else []
    cones += [clarabel.PSDTriangleConeT(m) for m in dims.psd]
    P_upper = sp.triu(conic.P).tocsc()
    A = sp.csc_matrix(data["A"])
    attempts, start = [], None
    for margin in START_MARGINS:
        for opts in START_SETTINGS:
            settings = clarabel.DefaultSettings()
            settings.verbose = bool(verbose)
            settings.max_iter = int(max_iter)
            settings.tol_gap_rel = settings.tol_gap_abs = opts["tol_gap_rel"]
            settings.tol_feas = opts["tol_feas"]
            settings.static_regularization_constant = opts["static_regularization_constant"]
            sol = clarabel.DefaultSolver(P_upper, conic.q, A, conic.tightened_b(margin), cones,
                                         settings).solve()
            status = str(sol.status)
            x = np.array(sol.x, dtype=float)
            interior = status in ("Solved", "AlmostSolved") and conic.is_interior(x)
            attempts.append({**opts, "margin": margin, "status": status,
                             "iterations": int(sol.iterations),
                             "solve_time_s": float(sol.solve_time), "interior": bool(interior)})
            if interior:
                start = x
                break
        if start is not None:
            break
    if start is None:
        return "failed", None, attempts, {}
    t = conic.barrier_degree / (suboptimality * gamma_scale)
    try:
        x, info = central_point(conic, start, t)
    except CentralPointError as exc:
        return "failed", None, attempts, {"error": str(exc)}
    obj = float(0.5 * x @ (conic.P @ x) + conic.q @ x)
    fake = types.SimpleNamespace(x=x, z=None, s=None, status="Solved", obj_val=obj,
                                 solve_time=0.0, iterations=info["iterations"])
    # cvxpy maps the solver's x back to the problem's variables (symmetric variables are
    # stored as triangles); its Clarabel interface reads solver options from that record
    if getattr(inverse[-1], "solver_options", {}) is None:
        inverse[-1].solver_options = {}
    problem.unpack_results(fake, chain, inverse)
    values = [np.array(v.value, dtype=float) for v in variables]
    info["objective"] = obj
    return "central_point", values, attempts, info
