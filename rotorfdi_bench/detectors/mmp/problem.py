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

Unique design (issue 8): minimising gamma alone leaves (L, V) non-unique - the optimum
is flat in every direction that does not change the worst case - and an interior-point
solver stops at a point of that face that depends on the last bits of the data. The
objective is therefore gamma + rho f, f = ||X - P11 L*||_F^2 + ||V - V*||_F^2 (scaled
units, rho = :data:`SELECTION_WEIGHT` ||G_ref||_inf, in the units of gamma): in the flat
directions of (X, V) the design is the one closest to the reference (31). That still
leaves the storage P (and with P11 the gain L = P11^-1 X) free on the optimal face: a
1e-12 change of the data moved the quick suite's threshold by up to 9e-2, depending on
what had run before in the process. The design is therefore the *central point* of
these LMIs (:mod:`.central`): the minimiser of t (gamma + rho f) - sum log det of every
LMI, t = m / (:data:`CENTRAL_SUBOPTIMALITY` ||G_ref||_inf), unique and computed by
Newton's method to round-off from a Clarabel start; its objective is within
:data:`CENTRAL_SUBOPTIMALITY` ||G_ref||_inf of the LMI optimum, and a 1e-12 change of
the data moves the calibrated threshold by ~1e-11 (quick, paper-8sensor). The storage
is bounded (:data:`STORAGE_BOUND`) so that the central point exists. Where Newton's
method meets a numerically singular barrier Hessian (a single vertex at the nominal
speed, where the storage must grow like 1 / gamma) the design falls back to the
solver's optimum with status ``optimal`` and the reason in ``central_point``; the
reported gamma is the certified bound of the returned design.

Numerics: the LMIs are posed on an equivalent scaled model - modal positions times
their natural frequency, a common state factor balancing input and output matrices,
outputs in units of the RMS of Dd, and time in units of 1/w0 (w0 the geometric mean of
the plant's modal frequencies); in the LMI the plant states are further scaled so that
the two paths through the plant block, w -> x and x -> eps, have the same peak gain
(:func:`_plant_block_scale`); unbalanced, its storage block P33 was 1e-3 (unscaled) or
1e3 (unit peak gain from w) times the others and the solver stopped early. State
similarity and time scaling leave every H-infinity norm unchanged (inputs B/w0), and V
absorbs the output unit, so gamma is the same. Clarabel (via cvxpy) is asked for a
relative gap of 1e-2 for the start of the central point (:data:`.solver.START_SETTINGS`,
every LMI tightened by a small margin so that the start is strictly inside); the
fallback solve asks for a gap of 1e-7 and a feasibility of 1e-8, retries an
``optimal_inaccurate`` solve with :data:`.solver.SOLVER_SETTINGS` and keeps the best;
cvxpy's warning for an inaccurate solve is recorded in ``solver_attempts`` instead of
being raised.

Every design is verified independently of the solver (:mod:`.verify`): observer stable,
its poles in the region, the H-infinity norm of G_xi_w(s, Omega) by a frequency sweep on
a fine Omega grid <= gamma (1 + tol), and gamma clearly below ||G_ref||_inf (else the
design is degenerate).
Designs are cached on disk (:mod:`rotorfdi_bench.detectors.mmp.cache`) keyed by
:meth:`MMPProblem.digest`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..lti import LinearResidualGenerator, hinf_norm_sweep, modal_scaling
from ..riccati import observer_residual_generator, reference_design
from .solver import solve_central, solve_lmis

__all__ = [
    "MMPProblem",
    "MMPDesign",
    "reference_design",
    "design_mmp",
    "augmented_system",
]

#: Bump when the design algorithm changes (invalidates cached designs).
_ALGORITHM_VERSION = "mmp-5"


@functools.lru_cache(maxsize=1)
def _design_code_digest() -> bytes:
    """Hash of the sources of the MMP design (this subpackage and the modules it solves with).

    Part of every design cache key next to :data:`_ALGORITHM_VERSION`: a manual version
    string alone let designs written by an edited, not yet re-versioned solver be served
    to the changed code (measured: a 9 % different threshold on ``quick``).
    """
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted([*here.glob("*.py"), here.parent / "riccati.py", here.parent / "lti.py"]):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.digest()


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
        h.update(_design_code_digest())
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


def _plant_block_scale(
    A_vertices: list, A_n: np.ndarray, A_ref: np.ndarray, B_w: np.ndarray
) -> float:
    """Factor k of the plant states in the LMI (x_tilde = k x) that balances the two paths
    through the plant block: k^2 = g_ex / g_xw, so that ||w -> x_tilde||_inf =
    ||x_tilde -> eps||_inf = sqrt(g_xw g_ex).

    g_xw = max_i ||(sI - A_G,i)^-1 B_w||_inf (the lightly damped plant, of order
    1 / (2 zeta) per unit input) and g_ex = max_i ||(sI - A_ref)^-1 (A_G,i - A_n)||_inf
    (the injection of the gyroscopic model error into the error dynamics, at the reference
    gains). Unbalanced, the plant's storage block P33 came out 1e-3 (unscaled) or 1e3
    (k = 1 / g_xw) times the other blocks; the solver then stopped a few 1e-5 away from
    the optimum, and a 1e-12 change of the data moved L by 1e-4 (issue 8).
    """
    n = A_n.shape[0]
    eye = np.eye(n)
    g_xw = max(hinf_norm_sweep(A, B_w, eye, None, n_grid=200)[0] for A in A_vertices)
    g_ex = max(hinf_norm_sweep(A_ref, A - A_n, eye, None, n_grid=200)[0] for A in A_vertices)
    ok = np.isfinite(g_xw) and np.isfinite(g_ex) and g_xw > 0 and g_ex > 0
    return float(np.sqrt(g_ex / g_xw)) if ok else 1.0


#: rho / ||G_ref||_inf: the design minimises gamma + rho f (module docstring), rho in
#: proportion to the scale of gamma, ||G_ref||_inf (the gamma of the zero filter)
SELECTION_WEIGHT = 4e-4
#: largest eigenvalue of the storage blocks P11 and [[P22, P23], [P23^T, P33]] in the
#: scaled units of the LMIs (the suites' designs need 1e0..1e3; at a single vertex the storage
#: grows like 1 / gamma, and 1e7 leaves gamma < 0.05 ||G_ref|| there)
STORAGE_BOUND = 1e7

#: the design is the central point whose objective is within this fraction of
#: ||G_ref||_inf above the LMI optimum (:mod:`.central`)
CENTRAL_SUBOPTIMALITY = 1e-2

#: weight of ||P11 - I||_F^2 in f (see :meth:`_ScaledLMIs.selection_term`)
SELECTION_P_WEIGHT = 0.0


@dataclass
class _ScaledLMIs:
    """Variables and constraints of (36)-(41) on the scaled model (module docstring)."""

    prob: MMPProblem

    def __post_init__(self) -> None:
        import cvxpy as cp

        prob = self.prob
        s, s_y, w0 = _scalings(prob)
        self.s, self.s_y, self.w0 = s, s_y, w0
        n, p = prob.A_nominal.shape[0], prob.C.shape[0]

        def sa(A: np.ndarray) -> np.ndarray:
            return s[:, None] * A / s[None, :] / w0

        An = sa(prob.A_nominal)
        Avs = [sa(A) for A in prob.A_vertices]
        Bs, Fs, Es = (s[:, None] * M / w0 for M in (prob.B, prob.F, prob.E_ext))
        Cs, Dds = prob.C / s[None, :] / s_y, prob.Dd / s_y
        self.Lref_s, self.Vref_s, _ = reference_design(An, Cs, Es, Dds)
        self.nw = Bs.shape[1] + Fs.shape[1] + Dds.shape[1]
        # ||G_ref||_inf from w = [u; f; d] to r_ref (33): the scale of gamma
        Zu = np.zeros((n, Bs.shape[1]))
        self.gref_hinf = hinf_norm_sweep(
            An - self.Lref_s @ Cs,
            np.hstack([Zu, Fs, Es - self.Lref_s @ Dds]),
            self.Vref_s @ Cs,
            np.hstack([np.zeros((p, Bs.shape[1] + Fs.shape[1])), self.Vref_s @ Dds]),
            n_grid=300,
        )[0]
        self.n_vertices = len(Avs)
        self.P11, self.P22, self.P33 = (cp.Variable((n, n), symmetric=True) for _ in range(3))
        self.P23, self.X, self.V = cp.Variable((n, n)), cp.Variable((n, p)), cp.Variable((p, p))
        self.gamma = cp.Variable()
        P11, X = self.P11, self.X
        delta_s, r_s = prob.delta / w0, prob.radius / w0
        eps = 1e-7
        M11 = P11 @ An - X @ Cs
        P_ref = cp.bmat([[self.P22, self.P23], [self.P23.T, self.P33]])
        self.constraints = [
            P11 >> eps * np.eye(n),
            P_ref >> eps * np.eye(2 * n),
            M11 + M11.T + 2 * delta_s * P11 << 0,
            cp.bmat([[-r_s * P11, M11], [M11.T, -r_s * P11]]) << 0,
        ]
        # bounded storage (scaled units) for the central point (:mod:`.central`), which
        # needs a bounded feasible set (at a single vertex the storage grows like 1 /
        # gamma); the fallback solve of the optimum is posed without them
        self.storage_bounds = [
            P11 << STORAGE_BOUND * np.eye(n),
            P_ref << STORAGE_BOUND * np.eye(2 * n),
        ]
        kx = _plant_block_scale(Avs, An, An - self.Lref_s @ Cs, np.hstack([Bs, Fs, Es]))
        for AG in Avs:
            self.constraints.append(self._vertex_lmi(An, AG, Bs, Fs, Es, Cs, Dds, M11, kx) << 0)

    def _vertex_lmi(self, An, AG, Bs, Fs, Es, Cs, Dds, M11, kx):
        """Bounded-real LMI (38c) at one vertex in the coordinates [eps; x_ref; x]."""
        import cvxpy as cp

        P11, P22, P23, P33, X, V = self.P11, self.P22, self.P23, self.P33, self.X, self.V
        n, p = An.shape[0], Cs.shape[0]
        nu, nf = Bs.shape[1], Fs.shape[1]
        Z = np.zeros
        Lref_s, Vref_s = self.Lref_s, self.Vref_s
        Aref, Bref_d = An - Lref_s @ Cs, Es - Lref_s @ Dds
        # the e-x_ref cancellation is structural in these coordinates, and with X = P11 L
        # the coupling P11 (L* - L) = P11 L* - X stays linear; plant states scaled by kx
        Kc = P11 @ Lref_s - X
        Bx, Fx, Ex = kx * Bs, kx * Fs, kx * Es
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
                [P23 @ Bx, P22 @ Fs + P23 @ Fx, P22 @ Bref_d + P23 @ Ex],
                [P33 @ Bx, P23.T @ Fs + P33 @ Fx, P23.T @ Bref_d + P33 @ Ex],
            ]
        )
        Cxi = cp.hstack([V @ Cs, (V - Vref_s) @ Cs, Z((p, n))])
        Dxi = cp.hstack([Z((p, nu + nf)), (V - Vref_s) @ Dds])
        return cp.bmat(
            [
                [blk + blk.T, X12, Cxi.T],
                [X12.T, -self.gamma * np.eye(self.nw), Dxi.T],
                [Cxi, Dxi, -self.gamma * np.eye(p)],
            ]
        )

    def selection_term(self):
        """f = ||X - P11 L*||_F^2 + ||V - V*||_F^2 (scaled units).

        Pulls the flat directions of the optimum towards the reference (31) (X = P11 L* is
        L = L*; V = V*). A storage term ||P11 - I||_F^2 made the design better conditioned
        on the quick suite but kept gamma far from 0 at a single vertex (where the storage
        must grow like 1 / gamma); it enters with weight :data:`SELECTION_P_WEIGHT` = 0.
        """
        import cvxpy as cp

        n = self.P11.shape[0]
        return (
            cp.sum_squares(self.X - self.P11 @ self.Lref_s)
            + cp.sum_squares(self.V - self.Vref_s)
            + SELECTION_P_WEIGHT * cp.sum_squares(self.P11 - np.eye(n))
        )


def design_mmp(
    prob: MMPProblem,
    tol_gap_rel: float = 1e-7,
    tol_feas: float = 1e-8,
    max_iter: int = 200,
    verbose: bool = False,
) -> MMPDesign:
    """Solve steps 1 and 2 with cvxpy + clarabel on the scaled model (see module doc).

    Minimises gamma + :data:`SELECTION_WEIGHT` ||G_ref||_inf f over the LMIs (36)-(41);
    ``tol_gap_rel`` and ``tol_feas`` are Clarabel's relative gap and feasibility
    tolerances (the fallbacks of :data:`.solver.SOLVER_SETTINGS` scale them).
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    lm = _ScaledLMIs(prob)
    variables = (lm.P11, lm.X, lm.V, lm.gamma)
    # gamma alone has a flat optimum in (L, V): a 1e-12 change of the data moved L by 1e-4;
    # the strictly convex selection term makes the minimiser unique (module docstring)
    rho = SELECTION_WEIGHT * lm.gref_hinf
    objective = cp.Minimize(lm.gamma + rho * lm.selection_term())
    problem = cp.Problem(objective, lm.constraints + lm.storage_bounds)
    t_build = time.perf_counter() - t0
    status, values, attempts, central = solve_central(
        problem, variables, lm.gref_hinf, CENTRAL_SUBOPTIMALITY, max_iter, verbose
    )
    if values is None:
        # no central point (Newton's method met a numerically singular barrier Hessian,
        # e.g. at a single vertex where the storage must grow like 1 / gamma): the
        # solver's optimum, which is not unique (module docstring); reported as such
        status, values, more = solve_lmis(cp.Problem(objective, lm.constraints), variables,
                                          tol_gap_rel, tol_feas, max_iter, verbose)
        attempts = attempts + more
    if values is None:
        raise ValueError(
            f"MMP LMI solve failed (start attempts {attempts}; {central.get('error', '')}); "
            "the problem may be infeasible for this pole region (delta, radius) or badly "
            "scaled"
        )
    P11v, Xv, Vv, gv = values
    s, s_y, w0 = lm.s, lm.s_y, lm.w0
    # back to physical units: x_s = s * x, y_s = y / s_y, t_s = w0 t
    L = w0 * (np.linalg.solve(P11v, Xv) / s[:, None]) / s_y
    Lref = w0 * (lm.Lref_s / s[:, None]) / s_y
    n, p = prob.A_nominal.shape[0], prob.C.shape[0]
    info = {
        "gamma": float(gv),
        "solver": "CLARABEL",
        "solver_status": status,
        "solver_attempts": attempts,
        "central_point": central,
        "solver_iterations": sum(a["iterations"] or 0 for a in attempts),
        "solve_time_s": sum(a["solve_time_s"] or 0.0 for a in attempts),
        "build_time_s": t_build,
        "lmi_size": int(3 * n + lm.nw + p),
        "n_vertices": lm.n_vertices,
        "selection_weight": rho,
        "p11_condition": float(np.linalg.cond(P11v)),
        "scaling": {
            "w0_rad_s": w0,
            "output_unit_m": s_y,
            "state_scale_min": float(s.min()),
            "state_scale_max": float(s.max()),
        },
    }
    info["design_time_s"] = time.perf_counter() - t0
    return MMPDesign(L, Vv / s_y, Lref, lm.Vref_s / s_y, float(gv), status, info)
