"""Model-matching design problem: the LMI formulation of paper eqs. (31)-(41).

Residual generator (27): x_hat' = A_n x_hat + B u + L (y - C x_hat), r = V (y - C x_hat).

Disturbance channel and Dd
--------------------------
The plant (6) with unknown inputs d: x' = A_G(Omega) x + B u + E d + F f,
y = C x + Dd d, d = [d_E; v] extended by a sensor-noise channel, E_ext = [E, 0],
Dd = [0, sigma I_p] (E scaled so that d_E has unit RMS, see
:mod:`~rotorfdi_bench.detectors.estimation`). Then E Dd^T = 0, Q = sigma^2 I and
(31)-(32) reduce to the steady-state Kalman filter with process noise E E^T. How sigma
is chosen (``dd="auto"``, the fault-to-healthy residual criterion) is documented in
:mod:`~rotorfdi_bench.detectors.riccati`; an explicit (p, n_d) array, n_d >= q, is
also accepted (E is padded with zero columns to n_d).

Step 1 - reference (31)-(33) on the nominal model A_n = A_G(Omega_n) (centre of the range):
``L* = (E Dd^T + Y C^T) Q^-1``, ``V* = Q^-1/2``, Y >= 0 stabilising solution of
Y At^T + At Y - Y C^T Q^-1 C Y + E (I - Dd^T Q^-1 Dd) E^T = 0, At = A_n - E Dd^T Q^-1 C;
``A_ref = A_n - L* C``, ``B_ref,f = F``, ``B_ref,d = E - L* Dd``, ``C_ref = V* C``,
``D_ref,d = V* Dd``.

Step 2 - model matching (34)-(39), (41): minimise gamma over P11, P22, P23, P33,
X = P11 L and V subject to the bounded-real LMI (38c) at every vertex Omega_i, with the
structured P of (37), plus the pole region (41): He(P11 A_n - X C) + 2 delta P11 < 0 and
``[[-r P11, P11 A_n - X C], [*, -r P11]] < 0`` (delta = 15 /s, r = 1e5 /s). The physical
model is affine in Omega, so the two ends of the design speed range bound the whole
range; an identified model uses a grid of identified A_G(Omega_i).

Coordinates of the LMI (a similarity of (35), so every norm is the same): the state is
[eps; x_ref; x] with eps = (x - x_hat) - x_ref, where (35) uses [x - x_hat; x_ref; x]:

    eps' = (A_n - L C) eps + (L* - L) C x_ref + Delta A(Omega) x + (L* - L) Dd d,
    xi   = V C eps + (V - V*) C x_ref + (V - V*) Dd d.

With P11 decoupled from the x_ref block as (37) requires, the paper's coordinates cannot
certify that r cancels r_ref: the block-diagonal storage bounds the two paths
separately, so the LMI optimum was gamma = ||G_ref||_inf (the zero filter V = 0) even at
Omega = Omega_n, where L = L*, V = V* gives xi = 0. In the coordinates above the
cancellation is structural and X = P11 L keeps every block linear
(P11 (L* - L) = P11 L* - X); at a single vertex Omega = Omega_n the optimum is gamma
close to 0 (tests).

Numerics: the LMIs are posed on an equivalent scaled model - modal positions times
their natural frequency, a common state factor balancing input and output matrices,
outputs in units of the RMS of Dd, and time in units of 1/w0 (w0 the geometric mean of
the plant's modal frequencies); in the LMI the plant states are further scaled to unit
peak gain from w (:func:`_plant_block_scale`), without which the lightly damped plant's
storage block is about 1e-3 of the others and the solver tolerance let the certified
gamma come out a few % below the true norm. State similarity and time scaling leave
every H-infinity norm unchanged (inputs B/w0), and V absorbs the output unit, so gamma
is the same. Clarabel (via cvxpy) is asked for a relative gap of 1e-4; a solve that
is only ``optimal_inaccurate`` is retried with a larger regularisation and a looser
gap, and the best solve is kept (:data:`_SOLVER_SETTINGS`); cvxpy's warning for an
inaccurate solve is recorded in ``solver_attempts`` instead of being raised.

Every design is verified independently of the solver (:mod:`.verify`): observer stable,
its poles in the region, the H-infinity norm of G_xi_w(s, Omega) by a frequency sweep on
a fine Omega grid <= gamma (1 + tol), and gamma clearly below ||G_ref||_inf (else the
design is degenerate).
Designs are cached on disk (:mod:`rotorfdi_bench.detectors.mmp.cache`) keyed by
:meth:`MMPProblem.digest`.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..lti import LinearResidualGenerator, hinf_norm_sweep, modal_scaling
from ..riccati import observer_residual_generator, reference_design

__all__ = [
    "MMPProblem",
    "MMPDesign",
    "reference_design",
    "design_mmp",
    "augmented_system",
]

#: Bump when the design algorithm changes (invalidates cached designs).
_ALGORITHM_VERSION = "mmp-4"


@dataclass
class MMPProblem:
    """All inputs of a model-matching design (physical units).

    Attributes
    ----------
    A_vertices : list of (n, n) ndarrays
        A_G(Omega_i) at the vertex / grid speeds.
    A_nominal : (n, n) ndarray
        A_n.
    B, C, E, F : ndarrays
        Actuator (per V), outputs (m), unknown input (unit-RMS d), fault (N).
    Dd : (p, n_d) ndarray
        Output influence of the extended disturbance (m), Q = Dd Dd^T invertible.
    omegas_rad_s : ndarray
        Speeds of ``A_vertices``.
    delta, radius : float
        Pole region: Re < -delta, abs(s) < radius (1/s).
    """

    A_vertices: list
    A_nominal: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray
    F: np.ndarray
    Dd: np.ndarray
    omegas_rad_s: np.ndarray
    delta: float = 15.0
    radius: float = 1e5

    def __post_init__(self) -> None:
        n = self.A_nominal.shape[0]
        p = self.C.shape[0]
        self.Dd = np.atleast_2d(np.asarray(self.Dd, dtype=float))
        if self.Dd.shape[0] != p:
            raise ValueError(f"Dd must have {p} rows (one per sensor), got {self.Dd.shape}")
        q = self.E.shape[1]
        if self.Dd.shape[1] < q:
            raise ValueError(f"Dd must have at least q = {q} columns, got {self.Dd.shape[1]}")
        if self.E.shape[0] != n:
            raise ValueError(f"E must have {n} rows, got {self.E.shape}")
        Q = self.Dd @ self.Dd.T
        if np.linalg.matrix_rank(Q) < p:
            raise ValueError(
                "Dd Dd^T must be invertible (Dd of full row rank); "
                "use dd='noise' or add a sensor-noise channel"
            )
        if not self.delta > 0 or not self.radius > self.delta:
            raise ValueError(
                f"need radius > delta > 0 (1/s), got delta={self.delta!r}, radius={self.radius!r}"
            )

    @property
    def E_ext(self) -> np.ndarray:
        n_d = self.Dd.shape[1]
        return np.hstack([self.E, np.zeros((self.E.shape[0], n_d - self.E.shape[1]))])

    def digest(self, extra: dict | None = None) -> str:
        h = hashlib.sha256(_ALGORITHM_VERSION.encode())
        for M in [
            *self.A_vertices,
            self.A_nominal,
            self.B,
            self.C,
            self.E,
            self.F,
            self.Dd,
            self.omegas_rad_s,
        ]:
            a = np.ascontiguousarray(np.asarray(M, dtype=np.float64))
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        h.update(
            json.dumps(
                {"delta": self.delta, "radius": self.radius, **(extra or {})}, sort_keys=True
            ).encode()
        )
        return h.hexdigest()


def augmented_system(
    A_G: np.ndarray,
    A_n: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    E_ext: np.ndarray,
    F: np.ndarray,
    Dd: np.ndarray,
    L: np.ndarray,
    V: np.ndarray,
    Lref: np.ndarray,
    Vref: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A_xiw, B_xiw, C_xiw, D_xiw) of (35) at one speed, w = [u; f; d], xi = r - r_ref."""
    n = A_n.shape[0]
    p = C.shape[0]
    nu, nf = B.shape[1], F.shape[1]
    Z = np.zeros
    Aref = A_n - Lref @ C
    A = np.block(
        [
            [A_n - L @ C, Z((n, n)), A_G - A_n],
            [Z((n, n)), Aref, Z((n, n))],
            [Z((n, n)), Z((n, n)), A_G],
        ]
    )
    Bm = np.block(
        [[Z((n, nu)), F, E_ext - L @ Dd], [Z((n, nu)), F, E_ext - Lref @ Dd], [B, F, E_ext]]
    )
    Cm = np.hstack([V @ C, -Vref @ C, Z((p, n))])
    Dm = np.hstack([Z((p, nu + nf)), V @ Dd - Vref @ Dd])
    return A, Bm, Cm, Dm


@dataclass
class MMPDesign:
    """Result of :func:`design_mmp` in physical units."""

    L: np.ndarray
    V: np.ndarray
    L_ref: np.ndarray
    V_ref: np.ndarray
    gamma: float
    solver_status: str
    info: dict = field(default_factory=dict)

    def residual_generator(
        self, A_n: np.ndarray, B: np.ndarray, C: np.ndarray, dt_s: float
    ) -> LinearResidualGenerator:
        """r = V (y - C x_hat), x_hat' = (A_n - L C) x_hat + B u + L y, triangle hold."""
        return observer_residual_generator(A_n, B, C, self.L, self.V, dt_s)


def _scalings(prob: MMPProblem) -> tuple[np.ndarray, float, float]:
    """State scale vector s (x_s = s * x), output unit s_y (m) and time unit 1/w0."""
    An = np.asarray(prob.A_nominal, dtype=float)
    d = modal_scaling(np.asarray(prob.A_vertices[0], dtype=float))
    lam = np.abs(np.linalg.eigvals(An))
    lam = lam[lam > 0]
    w0 = float(np.sqrt(lam.min() * lam.max())) if lam.size else 1.0
    s_y = float(np.sqrt(np.mean(np.diag(prob.Dd @ prob.Dd.T))))
    Cs = prob.C / d[None, :] / s_y
    Bs = d[:, None] * np.hstack([prob.B, prob.F, prob.E_ext]) / w0
    c = float(np.sqrt(np.linalg.norm(Cs, 2) / max(np.linalg.norm(Bs, 2), 1e-300)))
    return c * d, s_y, w0


#: Clarabel settings tried in turn until a solve is "optimal" (tol_gap_rel relative to the
#: first); the best solve is kept (optimal over optimal_inaccurate).
_SOLVER_SETTINGS = (
    # Clarabel's default static regularisation (1e-8) and 1e-7 stop with a numerical
    # error in the first factorisations on the 8-sensor problem; 1e-6 solves to optimal
    {"tol_gap_rel": 1e-4, "static_regularization_constant": 1e-6},
    {"tol_gap_rel": 1e-3, "static_regularization_constant": 1e-5},
)


def _plant_block_scale(A_vertices, B_w) -> float:
    """Factor k of the plant states in the LMI (x_tilde = k x): 1 / the largest peak gain
    ||(sI - A_G,i)^-1 B_w||_inf over the vertices.

    The lightly damped plant (1 % modal damping) has a peak gain of order 1 / (2 zeta)
    from w to x; unscaled, its storage block P33 comes out about 1e-3 of the others and
    the solver's feasibility tolerance then corresponds to a bound a few % too small
    (the independent sweep exceeded gamma). With unit peak gain the blocks are balanced.
    """
    n = A_vertices[0].shape[0]
    peak = max(
        hinf_norm_sweep(A, B_w, np.eye(n), None, n_grid=200)[0] for A in A_vertices
    )
    return 1.0 / peak if np.isfinite(peak) and peak > 0 else 1.0


def design_mmp(
    prob: MMPProblem,
    tol_gap_rel: float = 1e-4,
    tol_feas: float = 1e-7,
    max_iter: int = 100,
    verbose: bool = False,
) -> MMPDesign:
    """Solve steps 1 and 2 with cvxpy + clarabel on the scaled model (see module doc)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    s, s_y, w0 = _scalings(prob)
    Ssc = s[:, None]
    n = prob.A_nominal.shape[0]
    p = prob.C.shape[0]

    def sa(A: np.ndarray) -> np.ndarray:
        return Ssc * A / s[None, :] / w0

    An = sa(prob.A_nominal)
    Avs = [sa(A) for A in prob.A_vertices]
    Bs = Ssc * prob.B / w0
    Fs = Ssc * prob.F / w0
    Es = Ssc * prob.E_ext / w0
    Cs = prob.C / s[None, :] / s_y
    Dds = prob.Dd / s_y
    Lref_s, Vref_s, _ = reference_design(An, Cs, Es, Dds)
    Aref = An - Lref_s @ Cs
    Bref_f, Bref_d = Fs, Es - Lref_s @ Dds
    nu, nf, nd = Bs.shape[1], Fs.shape[1], Dds.shape[1]
    nw = nu + nf + nd
    Z = np.zeros

    P11 = cp.Variable((n, n), symmetric=True)
    P22 = cp.Variable((n, n), symmetric=True)
    P33 = cp.Variable((n, n), symmetric=True)
    P23 = cp.Variable((n, n))
    X = cp.Variable((n, p))
    V = cp.Variable((p, p))
    gamma = cp.Variable()
    delta_s, r_s = prob.delta / w0, prob.radius / w0
    eps = 1e-7
    M11 = P11 @ An - X @ Cs
    cons = [
        P11 >> eps * np.eye(n),
        cp.bmat([[P22, P23], [P23.T, P33]]) >> eps * np.eye(2 * n),
        M11 + M11.T + 2 * delta_s * P11 << 0,
        cp.bmat([[-r_s * P11, M11], [M11.T, -r_s * P11]]) << 0,
    ]
    # coordinates [eps; x_ref; x], eps = (x - x_hat) - x_ref (see the module docstring):
    # the e-x_ref cancellation is then structural and the block-diagonal P of (37) can
    # certify it; with X = P11 L the coupling P11 (L* - L) = P11 L* - X stays linear
    Kc = P11 @ Lref_s - X
    Cxi = cp.hstack([V @ Cs, (V - Vref_s) @ Cs, Z((p, n))])
    Dxi = cp.hstack([Z((p, nu + nf)), (V - Vref_s) @ Dds])
    kx = _plant_block_scale(Avs, np.hstack([Bs, Fs, Es]))
    Bx, Fx, Ex = kx * Bs, kx * Fs, kx * Es
    for AG in Avs:
        dA = (AG - An) / kx
        blk = cp.bmat(
            [
                [M11, Kc @ Cs, P11 @ dA],
                [Z((n, n)), P22 @ Aref, P23 @ AG],
                [Z((n, n)), P23.T @ Aref, P33 @ AG],
            ]
        )
        X12 = cp.bmat(
            [
                [Z((n, nu)), Z((n, nf)), Kc @ Dds],
                [P23 @ Bx, P22 @ Bref_f + P23 @ Fx, P22 @ Bref_d + P23 @ Ex],
                [P33 @ Bx, P23.T @ Bref_f + P33 @ Fx, P23.T @ Bref_d + P33 @ Ex],
            ]
        )
        lmi = cp.bmat(
            [
                [blk + blk.T, X12, Cxi.T],
                [X12.T, -gamma * np.eye(nw), Dxi.T],
                [Cxi, Dxi, -gamma * np.eye(p)],
            ]
        )
        cons.append(lmi << 0)
    problem = cp.Problem(cp.Minimize(gamma), cons)
    t_build = time.perf_counter() - t0
    attempts, best = [], None
    variables = (P11, X, V, gamma)
    for opts in _SOLVER_SETTINGS:
        tol = opts["tol_gap_rel"] * tol_gap_rel / _SOLVER_SETTINGS[0]["tol_gap_rel"]
        extra = {k: v for k, v in opts.items() if k != "tol_gap_rel"}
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
                    tol_feas=tol_feas,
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
                "status": status,
                "iterations": int(stats.num_iters) if stats and stats.num_iters else None,
            }
        )
        if status in ("optimal", "optimal_inaccurate") and all(
            v.value is not None for v in variables
        ):
            if best is None or status == "optimal":
                best = (status, [np.array(v.value, dtype=float) for v in variables], stats)
            if status == "optimal":
                break
    if best is None:
        raise ValueError(
            f"MMP LMI solve failed (attempts {attempts}); the problem may be infeasible "
            "for this pole region (delta, radius) or badly scaled"
        )
    status, (P11v, Xv, Vv, gv), stats = best
    L_s = np.linalg.solve(P11v, Xv)
    # back to physical units: x_s = s * x, y_s = y / s_y, t_s = w0 t
    L = w0 * (L_s / s[:, None]) / s_y
    Vphys = Vv / s_y
    Lref = w0 * (Lref_s / s[:, None]) / s_y
    Vref = Vref_s / s_y
    info = {
        "gamma": float(gv),
        "solver": "CLARABEL",
        "solver_status": status,
        "solver_attempts": attempts,
        "solver_iterations": int(stats.num_iters) if stats.num_iters is not None else None,
        "solve_time_s": float(stats.solve_time) if stats.solve_time is not None else None,
        "build_time_s": t_build,
        "lmi_size": int(3 * n + nw + p),
        "n_vertices": len(Avs),
        "scaling": {
            "w0_rad_s": w0,
            "output_unit_m": s_y,
            "state_scale_min": float(s.min()),
            "state_scale_max": float(s.max()),
        },
    }
    info["design_time_s"] = time.perf_counter() - t0
    return MMPDesign(L, Vphys, Lref, Vref, float(gv), status, info)
