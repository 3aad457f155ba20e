"""The LMIs of the model-matching design on the scaled model, in two forms.

:class:`ScaledModel` is the design problem on the equivalent scaled model of
:mod:`.problem` (state, output and time units; the plant block scale). From it,

* :class:`CvxpyLMIs` poses (36)-(41) with cvxpy (the conic form the Clarabel routes of
  :mod:`.solver` solve), and
* :func:`structured_lmis` poses the same LMIs, matrix by matrix, as a
  :class:`.structured.StructuredProblem` whose barrier Newton's method evaluates without a
  conic solver.

Both forms hold the same matrices (tests compare their slack matrices entry by entry), so
the barrier function, and with it the central point, is the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lti import hinf_norm_sweep, modal_scaling
from ..riccati import reference_design
from .structured import LMI, MatrixTerm, StructuredProblem

__all__ = ["ScaledModel", "CvxpyLMIs", "structured_lmis", "storage_caps", "SELECTION_WEIGHT",
           "STORAGE_BOUND",
           "CENTRAL_SUBOPTIMALITY", "SELECTION_P_WEIGHT", "P_MIN"]

#: P11 > P_MIN I and P_ref > P_MIN I (scaled units)
P_MIN = 1e-7


def _scalings(prob) -> tuple[np.ndarray, float, float]:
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

#: weight of ||P11 - I||_F^2 in f (see :meth:`CvxpyLMIs.selection_term`)
SELECTION_P_WEIGHT = 0.0


@dataclass
class ScaledModel:
    """The scaled matrices of one design problem (module docstring of :mod:`.problem`).

    Attributes: state scale ``s`` (x_s = s * x), output unit ``s_y`` (m), time unit
    ``1 / w0`` (w0 in rad/s); ``An``, ``Avs`` (vertices), ``Bs``, ``Fs``, ``Es``, ``Cs``,
    ``Dds`` scaled; the reference gains ``Lref_s``, ``Vref_s``; ``gref_hinf`` =
    ||G_ref||_inf; ``kx`` the plant block scale; ``delta_s``, ``r_s`` the pole region.
    """

    prob: object

    def __post_init__(self) -> None:
        prob = self.prob
        s, s_y, w0 = _scalings(prob)
        self.s, self.s_y, self.w0 = s, s_y, w0
        n, p = prob.A_nominal.shape[0], prob.C.shape[0]
        self.n, self.p = n, p

        def sa(A: np.ndarray) -> np.ndarray:
            return s[:, None] * A / s[None, :] / w0

        self.An = An = sa(prob.A_nominal)
        self.Avs = [sa(A) for A in prob.A_vertices]
        self.Bs, self.Fs, self.Es = (s[:, None] * M / w0 for M in (prob.B, prob.F, prob.E_ext))
        self.Cs, self.Dds = prob.C / s[None, :] / s_y, prob.Dd / s_y
        self.Lref_s, self.Vref_s, _ = reference_design(An, self.Cs, self.Es, self.Dds)
        self.nw = self.Bs.shape[1] + self.Fs.shape[1] + self.Dds.shape[1]
        # ||G_ref||_inf from w = [u; f; d] to r_ref (33): the scale of gamma
        Zu = np.zeros((n, self.Bs.shape[1]))
        self.gref_hinf = hinf_norm_sweep(
            An - self.Lref_s @ self.Cs,
            np.hstack([Zu, self.Fs, self.Es - self.Lref_s @ self.Dds]),
            self.Vref_s @ self.Cs,
            np.hstack([np.zeros((p, self.Bs.shape[1] + self.Fs.shape[1])),
                       self.Vref_s @ self.Dds]),
            n_grid=300,
        )[0]
        self.n_vertices = len(self.Avs)
        self.delta_s, self.r_s = prob.delta / w0, prob.radius / w0
        self.kx = _plant_block_scale(self.Avs, An, An - self.Lref_s @ self.Cs,
                                     np.hstack([self.Bs, self.Fs, self.Es]))

    @property
    def selection_weight(self) -> float:
        """rho of the objective gamma + rho f (units of gamma)."""
        return SELECTION_WEIGHT * self.gref_hinf

    def vertex_blocks(self, AG: np.ndarray) -> dict:
        """The fixed matrices of the bounded-real LMI (38c) at the vertex A_G (scaled)."""
        kx, Lref, Cs, Dds = self.kx, self.Lref_s, self.Cs, self.Dds
        return {"Aref": self.An - Lref @ Cs, "Bref_d": self.Es - Lref @ Dds,
                "Bx": kx * self.Bs, "Fx": kx * self.Fs, "Ex": kx * self.Es,
                "dA": (AG - self.An) / kx}


class CvxpyLMIs:
    """Variables and constraints of (36)-(41) with cvxpy (on a :class:`ScaledModel`)."""

    def __init__(self, model: ScaledModel) -> None:
        import cvxpy as cp

        self.model = mo = model
        n, p, An, Cs = mo.n, mo.p, mo.An, mo.Cs
        self.P11, self.P22, self.P33 = (cp.Variable((n, n), symmetric=True) for _ in range(3))
        self.P23, self.X, self.V = cp.Variable((n, n)), cp.Variable((n, p)), cp.Variable((p, p))
        self.gamma = cp.Variable()
        P11, X = self.P11, self.X
        M11 = P11 @ An - X @ Cs
        P_ref = cp.bmat([[self.P22, self.P23], [self.P23.T, self.P33]])
        self.constraints = [
            P11 >> P_MIN * np.eye(n),
            P_ref >> P_MIN * np.eye(2 * n),
            M11 + M11.T + 2 * mo.delta_s * P11 << 0,
            cp.bmat([[-mo.r_s * P11, M11], [M11.T, -mo.r_s * P11]]) << 0,
        ]
        # bounded storage (scaled units) for the central point (:mod:`.central`), which
        # needs a bounded feasible set (at a single vertex the storage grows like 1 /
        # gamma); the fallback solve of the optimum is posed without them
        self.storage_bounds = [
            P11 << STORAGE_BOUND * np.eye(n),
            P_ref << STORAGE_BOUND * np.eye(2 * n),
        ]
        for AG in mo.Avs:
            self.constraints.append(self._vertex_lmi(AG, M11) << 0)

    def _vertex_lmi(self, AG, M11):
        """Bounded-real LMI (38c) at one vertex in the coordinates [eps; x_ref; x]."""
        import cvxpy as cp

        mo = self.model
        P11, P22, P23, P33, X, V = self.P11, self.P22, self.P23, self.P33, self.X, self.V
        n, p, Cs, Dds = mo.n, mo.p, mo.Cs, mo.Dds
        nu, nf = mo.Bs.shape[1], mo.Fs.shape[1]
        Z = np.zeros
        vb = self.model.vertex_blocks(AG)
        Aref, Bref_d, Bx, Fx, Ex, dA = (vb[k] for k in ("Aref", "Bref_d", "Bx", "Fx", "Ex", "dA"))
        Fs = mo.Fs
        # the e-x_ref cancellation is structural in these coordinates, and with X = P11 L
        # the coupling P11 (L* - L) = P11 L* - X stays linear; plant states scaled by kx
        Kc = P11 @ mo.Lref_s - X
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
        Cxi = cp.hstack([V @ Cs, (V - mo.Vref_s) @ Cs, Z((p, n))])
        Dxi = cp.hstack([Z((p, nu + nf)), (V - mo.Vref_s) @ Dds])
        return cp.bmat(
            [
                [blk + blk.T, X12, Cxi.T],
                [X12.T, -self.gamma * np.eye(mo.nw), Dxi.T],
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
            cp.sum_squares(self.X - self.P11 @ self.model.Lref_s)
            + cp.sum_squares(self.V - self.model.Vref_s)
            + SELECTION_P_WEIGHT * cp.sum_squares(self.P11 - np.eye(n))
        )




#: variables of :func:`structured_lmis`: P11, P_ref = [[P22, P23], [P23^T, P33]], X, V
#: (matrices, in this order) and gamma (scalar 0)
P11_, PREF_, X_, V_ = range(4)


def _selector(m: int, start: int, size: int) -> np.ndarray:
    """Columns ``start:start + size`` of the m x m identity (embeds a block row)."""
    E = np.zeros((m, size))
    E[start:start + size] = np.eye(size)
    return E


def _vertex_structured(mo: ScaledModel, AG: np.ndarray) -> LMI:
    """-(38c) at one vertex as S = He(-U) > 0, the LMI matrix being He(U) (see
    :meth:`CvxpyLMIs._vertex_lmi`): U = [[blk, X12, 0], [0, -gamma/2, 0], [Cxi, Dxi,
    -gamma/2]] with rows [eps; x_ref; x | w | xi]."""
    n, p, nw = mo.n, mo.p, mo.nw
    nu, nf = mo.Bs.shape[1], mo.Fs.shape[1]
    m = 3 * n + nw + p
    vb = mo.vertex_blocks(AG)
    Cs, Dds, Lref = mo.Cs, mo.Dds, mo.Lref_s
    Z = np.zeros
    w_d = np.hstack([Z((Dds.shape[0], nu + nf)), Dds])  # d columns of w
    R_P11 = np.hstack([mo.An, Lref @ Cs, vb["dA"], Lref @ w_d, Z((n, p))])
    R_X = -np.hstack([Cs, Cs, Z((p, n)), w_d, Z((p, p))])
    A_ref_blk = np.block([[vb["Aref"], Z((n, n))], [Z((n, n)), AG]])
    W_ref = np.block([[Z((n, nu)), mo.Fs, vb["Bref_d"]], [vb["Bx"], vb["Fx"], vb["Ex"]]])
    R_Pref = np.hstack([Z((2 * n, n)), A_ref_blk, W_ref, Z((2 * n, p))])
    R_V = np.hstack([Cs, Cs, Z((p, n)), w_d, Z((p, p))])
    E_e, E_rx, E_xi = _selector(m, 0, n), _selector(m, n, 2 * n), _selector(m, 3 * n + nw, p)
    U0 = E_xi @ np.hstack([Z((p, n)), -mo.Vref_s @ Cs, Z((p, n)), -mo.Vref_s @ w_d, Z((p, p))])
    D_gamma = np.diag(np.r_[np.zeros(3 * n), np.ones(nw + p)])
    terms = [MatrixTerm(P11_, -E_e, R_P11), MatrixTerm(X_, -E_e, R_X),
             MatrixTerm(PREF_, -E_rx, R_Pref), MatrixTerm(V_, -E_xi, R_V)]
    return LMI(-(U0 + U0.T), terms, [(0, D_gamma)])


def storage_caps(n: int, cap: float) -> list[LMI]:
    """P11 < cap I and P_ref < cap I (scaled units) as structured LMIs (n: states)."""
    return [LMI(cap * np.eye(m), [MatrixTerm(var, -np.eye(m), 0.5 * np.eye(m))])
            for var, m in ((P11_, n), (PREF_, 2 * n))]


def structured_lmis(mo: ScaledModel, storage_bounds: bool = True) -> StructuredProblem:
    """The LMIs and objective of :class:`CvxpyLMIs` as a :class:`.structured.StructuredProblem`.

    Objective gamma + rho f (f: :meth:`CvxpyLMIs.selection_term`), LMIs in the order of
    :class:`CvxpyLMIs`: P11 > P_MIN, P_ref > P_MIN, the region (41) (two LMIs), the vertex
    LMIs, then (``storage_bounds``) P11 < STORAGE_BOUND and P_ref < STORAGE_BOUND.
    """
    n, p = mo.n, mo.p
    I_n, I_2n = np.eye(n), np.eye(2 * n)
    half = 0.5
    lmis = [
        LMI(-P_MIN * I_n, [MatrixTerm(P11_, I_n, half * I_n)]),
        LMI(-P_MIN * I_2n, [MatrixTerm(PREF_, I_2n, half * I_2n)]),
        # -(He(P11 An - X Cs) + 2 delta P11) = He(-P11 (An + delta) + X Cs)
        LMI(np.zeros((n, n)), [MatrixTerm(P11_, -I_n, mo.An + mo.delta_s * I_n),
                               MatrixTerm(X_, I_n, mo.Cs)]),
        # [[r P11, -M11], [-M11^T, r P11]] = He([[r/2 P11, -P11 An + X Cs], [0, r/2 P11]])
        LMI(np.zeros((2 * n, 2 * n)), [
            MatrixTerm(P11_, _selector(2 * n, 0, n), np.hstack([half * mo.r_s * I_n, -mo.An])),
            MatrixTerm(P11_, _selector(2 * n, n, n),
                       np.hstack([np.zeros((n, n)), half * mo.r_s * I_n])),
            MatrixTerm(X_, _selector(2 * n, 0, n), np.hstack([np.zeros((p, n)), mo.Cs])),
        ]),
        *[_vertex_structured(mo, AG) for AG in mo.Avs],
    ]
    if storage_bounds:
        lmis += storage_caps(n, STORAGE_BOUND)
    shapes = [(n, n, True), (2 * n, 2 * n, True), (n, p, False), (p, p, False)]
    # objective gamma + rho (||X - P11 L*||^2 + ||V - V*||^2 + w ||P11 - I||^2): a
    # least-squares map J of the full entries, residual J x - r0
    skeleton = StructuredProblem(shapes, 1, [], np.zeros(1), np.zeros((1, 1)))
    o = skeleton.offsets
    nf = skeleton.n_full
    rows_X = np.zeros((n * p, nf))
    rows_X[:, o[X_]:o[X_] + n * p] = np.eye(n * p)
    rows_X[:, o[P11_]:o[P11_] + n * n] = -np.kron(I_n, mo.Lref_s.T)
    rows_V = np.zeros((p * p, nf))
    rows_V[:, o[V_]:o[V_] + p * p] = np.eye(p * p)
    rows_P = np.zeros((n * n, nf))
    rows_P[:, o[P11_]:o[P11_] + n * n] = np.sqrt(SELECTION_P_WEIGHT) * np.eye(n * n)
    J = np.vstack([rows_X, rows_V, rows_P]) @ skeleton.T
    r0 = np.concatenate([np.zeros(n * p), mo.Vref_s.ravel(),
                         np.sqrt(SELECTION_P_WEIGHT) * I_n.ravel()])
    rho = mo.selection_weight
    c = -2.0 * rho * (J.T @ r0)
    c[skeleton.n - 1] += 1.0  # gamma
    Q = 2.0 * rho * (J.T @ J)
    return StructuredProblem(shapes, 1, lmis, c, Q)
