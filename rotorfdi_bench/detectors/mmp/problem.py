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
(:func:`.lmis._plant_block_scale`); unbalanced, its storage block P33 was 1e-3 (unscaled)
or 1e3 (unit peak gain from w) times the others and the solver stopped early. State
similarity and time scaling leave every H-infinity norm unchanged (inputs B/w0), and V
absorbs the output unit, so gamma is the same.

Solution (issue 14): the central point is computed without a conic solver, on the LMIs'
own structure (:mod:`.structured`: a Newton step costs O(n_var^2) per LMI, where the
conic form costs a Clarabel iteration of seconds): a phase I from P = I, L = L*, V = V*
(:data:`PHASE_ONE_CAPS`), then a barrier method up to the design's t, the last centring
to round-off. On the 8-sensor rig this takes ~70 Newton steps and a few seconds (it was
a Clarabel start of ~45 iterations, ~30 s); the result is the same point (gamma equal
to 3e-12 relative; tests). Fallbacks, in turn: the same central point from a Clarabel
start on cvxpy's conic data (:func:`.solver.solve_central`: relative gap 1e-2, every LMI
tightened by a small margin so that the start is strictly inside), then the Clarabel
optimum (gap 1e-7, feasibility 1e-8, an ``optimal_inaccurate`` solve retried with
:data:`.solver.SOLVER_SETTINGS`, the best kept; cvxpy's warning for an inaccurate solve
recorded in ``solver_attempts`` instead of being raised).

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

from ..lti import LinearResidualGenerator
from ..riccati import observer_residual_generator, reference_design
from .central import CentralPointError
from .lmis import (
    CENTRAL_SUBOPTIMALITY,
    STORAGE_BOUND,
    CvxpyLMIs,
    ScaledModel,
    storage_caps,
    structured_lmis,
)
from .solver import solve_central, solve_lmis
from .structured import LMI, barrier_method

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


#: (gamma cap / ||G_ref||_inf, storage cap in scaled units) of phase I, tried in turn until
#: it finds an interior point
PHASE_ONE_CAPS = ((10.0, 1e2), (1e3, 1e4), (1e5, STORAGE_BOUND))


def _structured_central_point(mo: ScaledModel) -> tuple[list, dict]:
    """The central point by :func:`.structured.barrier_method` (no conic solver).

    Phase I starts from P11 = I, P_ref = I, L = L* (X = L*), V = V*, gamma = 2 ||G_ref||
    and caps gamma and the storage (:data:`PHASE_ONE_CAPS`, phase I only). Returns
    ``([P11, X, V, gamma], info)``.
    """
    sp_ = structured_lmis(mo)
    n, g = mo.n, mo.gref_hinf
    z0 = sp_.pack([np.eye(n), np.eye(2 * n), mo.Lref_s, mo.Vref_s], [2.0 * g])
    t = sp_.barrier_degree / (CENTRAL_SUBOPTIMALITY * g)
    for gamma_cap, cap in PHASE_ONE_CAPS:
        # phase I only: gamma and the storage capped (the storage bound of the design is
        # far above what designs need, and phase I's centre would sit near it)
        bounds = [LMI(np.array([[gamma_cap * g]]), [], [(0, -np.ones((1, 1)))]),
                  *storage_caps(n, cap)]
        try:
            z, info = barrier_method(sp_, z0, t, bounds=bounds)
            break
        except CentralPointError as exc:
            # larger caps only help phase I
            if cap == PHASE_ONE_CAPS[-1][1] or not str(exc).startswith("phase I"):
                raise
    (P11, _, X, V), (gamma,) = sp_.unpack(z)
    f = np.sum((X - P11 @ mo.Lref_s) ** 2) + np.sum((V - mo.Vref_s) ** 2)
    info.update(barrier_degree=sp_.barrier_degree, t=float(t), method="structured barrier",
                objective=float(gamma + mo.selection_weight * f), phase_one_caps=[gamma_cap, cap])
    return [P11, X, V, gamma], info


def design_mmp(
    prob: MMPProblem,
    tol_gap_rel: float = 1e-7,
    tol_feas: float = 1e-8,
    max_iter: int = 200,
    verbose: bool = False,
) -> MMPDesign:
    """Solve steps 1 and 2 on the scaled model (see module doc): the central point.

    Minimises gamma + :data:`.lmis.SELECTION_WEIGHT` ||G_ref||_inf f over the LMIs
    (36)-(41) on the central path (:mod:`.central`), by the structured barrier method
    (:mod:`.structured`); where that fails, from a Clarabel start on cvxpy's conic data,
    and where that fails too, the Clarabel optimum. ``tol_gap_rel`` and ``tol_feas`` are
    Clarabel's relative gap and feasibility tolerances of that last fallback (the
    retries of :data:`.solver.SOLVER_SETTINGS` scale them).
    """
    t0 = time.perf_counter()
    mo = ScaledModel(prob)
    t_build = time.perf_counter() - t0
    attempts, values = [], None
    try:
        values, central = _structured_central_point(mo)
        status = "central_point"
    except CentralPointError as exc:
        central = {"structured_error": str(exc)}
    if values is None:
        status, values, attempts, more = _conic_design(mo, tol_gap_rel, tol_feas, max_iter,
                                                       verbose)
        central.update(more)
    P11v, Xv, Vv, gv = values
    s, s_y, w0 = mo.s, mo.s_y, mo.w0
    # back to physical units: x_s = s * x, y_s = y / s_y, t_s = w0 t
    L = w0 * (np.linalg.solve(P11v, Xv) / s[:, None]) / s_y
    Lref = w0 * (mo.Lref_s / s[:, None]) / s_y
    n, p = prob.A_nominal.shape[0], prob.C.shape[0]
    info = {
        "gamma": float(gv),
        "solver": "structured barrier" if not attempts else "CLARABEL",
        "solver_status": status,
        "solver_attempts": attempts,
        "central_point": central,
        "solver_iterations": sum(a["iterations"] or 0 for a in attempts)
        + int(central.get("total_newton_steps", central.get("iterations", 0)) or 0),
        "solve_time_s": time.perf_counter() - t0 - t_build,
        "build_time_s": t_build,
        "lmi_size": int(3 * n + mo.nw + p),
        "n_vertices": mo.n_vertices,
        "selection_weight": mo.selection_weight,
        "p11_condition": float(np.linalg.cond(P11v)),
        "scaling": {
            "w0_rad_s": w0,
            "output_unit_m": s_y,
            "state_scale_min": float(s.min()),
            "state_scale_max": float(s.max()),
        },
    }
    info["design_time_s"] = time.perf_counter() - t0
    return MMPDesign(L, Vv / s_y, Lref, mo.Vref_s / s_y, float(gv), status, info)


def _conic_design(mo: ScaledModel, tol_gap_rel, tol_feas, max_iter, verbose):
    """The fallback routes through cvxpy and Clarabel: ``(status, values, attempts,
    central_info)``; raises ValueError when both fail."""
    import cvxpy as cp

    lm = CvxpyLMIs(mo)
    variables = (lm.P11, lm.X, lm.V, lm.gamma)
    objective = cp.Minimize(lm.gamma + mo.selection_weight * lm.selection_term())
    problem = cp.Problem(objective, lm.constraints + lm.storage_bounds)
    status, values, attempts, central = solve_central(
        problem, variables, mo.gref_hinf, CENTRAL_SUBOPTIMALITY, max_iter, verbose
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
    return status, values, attempts, central
