"""Model-matching design problem: the LMI formulation of paper eqs. (31)-(41).

Residual generator (27): x_hat' = A_n x_hat + B u + L (y - C x_hat), r = V (y - C x_hat).

Disturbance channel and Dd
--------------------------
The plant (6) with unknown inputs d: x' = A_G(Omega) x + B u + E d + F f,
y = C x + Dd d. The reference solution (31) needs Q = Dd Dd^T invertible, which a
q-column E with q < p cannot provide by itself. The choice documented here (and the
default, ``dd="noise"``) is the standard one of the cited unified solution: d is
extended by the sensor noise, d = [d_E; v], E_ext = [E, 0], Dd = [0, sigma_n I_p]
with sigma_n = the kit's noise std (m) and E scaled so that d_E has unit RMS (see
:mod:`~rotorfdi_bench.detectors.estimation`). Then E Dd^T = 0, Q = sigma_n^2 I and
(31)-(32) reduce to the steady-state Kalman filter with process noise E E^T.
``dd`` may also be a float (sigma_n in m) or an explicit (p, n_d) array, n_d >= q
(E is padded with zero columns to n_d).

Step 1 - reference (31)-(33) on the nominal model A_n = A_G(Omega_max / 2):
L* = (E Dd^T + Y C^T) Q^-1, V* = Q^-1/2, Y >= 0 stabilising solution of
Y At^T + At Y - Y C^T Q^-1 C Y + E (I - Dd^T Q^-1 Dd) E^T = 0, At = A_n - E Dd^T Q^-1 C;
A_ref = A_n - L* C, B_ref,f = F, B_ref,d = E - L* Dd, C_ref = V* C, D_ref,d = V* Dd.

Step 2 - model matching (34)-(39), (41): minimise gamma over P11, P22, P23, P33,
X = P11 L and V subject to the bounded-real LMI (38c) at every vertex Omega_i, with the
structured P of (37), plus the pole region (41): He(P11 A_n - X C) + 2 delta P11 < 0 and
[[-r P11, P11 A_n - X C], [*, -r P11]] < 0 (delta = 15 /s, r = 1e5 /s). The physical
model is affine in Omega, so the vertices 0 and Omega_max bound the whole range; an
identified model uses a grid of identified A_G(Omega_i).

Numerics: the LMIs are posed on an equivalent scaled model - modal positions times
their natural frequency, a common state factor balancing input and output matrices,
outputs in units of sigma_n, and time in units of 1/w0 (w0 the geometric mean of the
plant's modal frequencies). State similarity and time scaling leave every H-infinity
norm unchanged (inputs B/w0), and V absorbs the output unit, so gamma is the same.
Clarabel (via cvxpy) exploits the block sparsity through its chordal decomposition.

Every design is verified independently of the solver: observer stable, its poles in
the region (real part < -delta, modulus < r, relative tolerance), and the H-infinity
norm of G_xi_w(s, Omega) by a frequency sweep on a fine Omega grid <= gamma (1 + tol).
Designs are cached on disk (:mod:`.cache`) keyed by :meth:`MMPProblem.digest`.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from ..lti import LinearInitialState, LinearResidualGenerator, hinf_norm_sweep, modal_scaling

__all__ = [
    "MMPProblem",
    "MMPDesign",
    "reference_design",
    "design_mmp",
    "verify_mmp",
    "augmented_system",
]

#: Bump when the design algorithm changes (invalidates cached designs).
_ALGORITHM_VERSION = "mmp-3"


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
        Pole region: Re < -delta, |s| < radius (1/s).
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


def reference_design(
    A_n: ArrayLike, C: np.ndarray, E_ext: np.ndarray, Dd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 1 (31)-(32): (L*, V*, Y) of the optimal nominal fault detection observer."""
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
        p = C.shape[0]
        Cpinv = np.linalg.pinv(C)
        return LinearResidualGenerator(
            A_n - self.L @ C,
            B,
            self.L,
            -self.V @ C,
            np.zeros((p, B.shape[1])),
            self.V,
            dt_s,
            x0_of_y=LinearInitialState(Cpinv),
        )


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
    Cref, Dref_d = Vref_s @ Cs, Vref_s @ Dds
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
    Cxi = cp.hstack([V @ Cs, -Cref, Z((p, n))])
    Dxi = cp.hstack([Z((p, nu + nf)), V @ Dds - Dref_d])
    for AG in Avs:
        dA = AG - An
        blk = cp.bmat(
            [
                [M11, Z((n, n)), P11 @ dA],
                [Z((n, n)), P22 @ Aref, P23 @ AG],
                [Z((n, n)), P23.T @ Aref, P33 @ AG],
            ]
        )
        X12 = cp.bmat(
            [
                [Z((n, nu)), P11 @ Fs, P11 @ Es - X @ Dds],
                [P23 @ Bs, P22 @ Bref_f + P23 @ Fs, P22 @ Bref_d + P23 @ Es],
                [P33 @ Bs, P23.T @ Bref_f + P33 @ Fs, P23.T @ Bref_d + P33 @ Es],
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
    attempts = []
    status = "not_solved"
    # gamma is verified independently afterwards, so a relative gap of 1e-4 is ample; on a
    # numerical failure near convergence retry once with a looser tolerance
    # (a slightly larger static regularisation than Clarabel's default 1e-8 avoids
    # NumericalError stalls seen on some rigs near convergence)
    settings = (
        {"tol_gap_rel": tol_gap_rel, "static_regularization_constant": 1e-7},
        {"tol_gap_rel": 10.0 * tol_gap_rel, "static_regularization_constant": 1e-6},
        {"tol_gap_rel": 10.0 * tol_gap_rel, "equilibrate_max_iter": 50},
    )
    for opts in settings:
        tol = opts["tol_gap_rel"]
        extra = {k: v for k, v in opts.items() if k != "tol_gap_rel"}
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
            attempts.append({**opts, "status": status})
            if X.value is not None and gamma.value is not None:
                break
        except cp.error.SolverError as exc:
            attempts.append({**opts, "status": f"solver_error: {exc}"})
            status = "solver_error"
    if X.value is None or gamma.value is None:
        raise ValueError(
            f"MMP LMI solve failed (status {status}); the problem may be infeasible "
            "for this pole region (delta, radius) or badly scaled"
        )
    L_s = np.linalg.solve(P11.value, X.value)
    # back to physical units: x_s = s * x, y_s = y / s_y, t_s = w0 t
    L = w0 * (L_s / s[:, None]) / s_y
    Vphys = V.value / s_y
    Lref = w0 * (Lref_s / s[:, None]) / s_y
    Vref = Vref_s / s_y
    stats = problem.solver_stats
    info = {
        "gamma": float(gamma.value),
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
    return MMPDesign(L, Vphys, Lref, Vref, float(gamma.value), status, info)


def verify_mmp(
    prob: MMPProblem,
    design: MMPDesign,
    omega_grid_rad_s: ArrayLike,
    A_of_omega: Callable[[float], np.ndarray],
    rtol: float = 1e-2,
) -> dict:
    """Independent check of a design (no LMI involved).

    Parameters
    ----------
    omega_grid_rad_s : array_like
        Fine speed grid (rad/s) for the H-infinity sweep.
    A_of_omega : callable
        Omega -> A_G(Omega) (the model family the design claims to cover).
    rtol : float
        Relative tolerance on the pole region and on ||G_xi_w|| <= gamma.
    """
    An = prob.A_nominal
    poles = np.linalg.eigvals(An - design.L @ prob.C)
    stable = bool(np.max(poles.real) < 0)
    in_region = bool(
        np.max(poles.real) <= -prob.delta * (1 - rtol)
        and np.max(np.abs(poles)) <= prob.radius * (1 + rtol)
    )
    worst, worst_omega = 0.0, float("nan")
    norms = []
    for om in np.asarray(omega_grid_rad_s, dtype=float):
        A, B, C, D = augmented_system(
            A_of_omega(om),
            An,
            prob.B,
            prob.C,
            prob.E_ext,
            prob.F,
            prob.Dd,
            design.L,
            design.V,
            design.L_ref,
            design.V_ref,
        )
        g, _ = hinf_norm_sweep(A, B, C, D, n_grid=300)
        norms.append(g)
        if g > worst:
            worst, worst_omega = g, float(om)
    bound_ok = bool(worst <= design.gamma * (1 + rtol))
    return {
        "verified": bool(stable and in_region and bound_ok),
        "observer_stable": stable,
        "poles_in_region": in_region,
        "hinf_max_over_grid": float(worst),
        "hinf_worst_omega_rad_s": worst_omega,
        "hinf_bound_holds": bound_ok,
        "verify_rtol": rtol,
        "verify_grid_points": int(len(norms)),
        "poles_re_im": [
            [float(z.real), float(z.imag)] for z in poles[np.lexsort((poles.imag, poles.real))]
        ],
        "pole_max_real": float(np.max(poles.real)),
        "pole_max_modulus": float(np.max(np.abs(poles))),
    }
