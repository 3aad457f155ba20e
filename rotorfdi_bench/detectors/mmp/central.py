"""The design as a point of the central path: a unique, smooth function of the data.

Why (issue 8): the model-matching LMIs have an optimal *face*, not an optimal point. The
selection term of :mod:`.problem` makes X and V unique, but the storage blocks P (and
with P11 the gain L = P11^-1 X) stay free on that face, and an interior-point solver
stops at a point of it that depends on the last bits of the data and on its iteration
count: a 1e-12 relative change of the model moved the quick suite's MMP threshold by up
to 9e-2. No solver tolerance repairs that - the solution set itself is not a point.

The fix defines the design as the minimiser of the barrier problem

.. math::

    x^\\star(t) = \\arg\\min_x \\; t \\left(\\tfrac12 x^T P x + q^T x\\right)
        - \\sum_c \\log\\det \\operatorname{mat}(b_c - A_c x)
    \\quad \\text{s.t. } A_0 x = b_0,

on the conic form of the same problem (cvxpy's data for Clarabel: zero cone A_0 x = b_0,
positive semidefinite cones c in the scaled upper-triangular vectorisation). The
log-det barrier is strictly convex and the map from the variables to the LMI matrices
is injective, so x*(t) is unique and, by the implicit function theorem, a smooth
function of (P, q, A, b). It is the point of the central path whose objective is
within m / t of the optimum (m = the sum of the cone orders), i.e. a gamma-suboptimal
design chosen by the analytic centre of the near-optimal set rather than by the
solver. t = m / (``suboptimality`` ||G_ref||_inf): the design's objective is at most
``suboptimality`` ||G_ref||_inf above the LMI optimum.

Newton's method with backtracking (strictly inside every cone: Cholesky factor checks)
converges to it quadratically; it stops only when the Newton decrement is at round-off,
so the iteration count does not show in the result. Start: the Clarabel solution of
the problem with every LMI tightened by ``margin`` (strictly inside the untightened
cones even where Clarabel's primal residual is a few 1e-7).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["ConicData", "central_point", "newton_centre", "log_det_barrier", "slack_inverse",
           "CentralPointError"]


#: diagonal shifts of the Jacobi-scaled Newton matrix tried in turn (0 first: plain Newton)
_HESSIAN_SHIFTS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6)


class CentralPointError(RuntimeError):
    """Newton's method did not reach the central point (not converged or not interior)."""


@functools.lru_cache(maxsize=64)
def _triangle(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column and scale of the entries of the scaled upper-triangular vectorisation
    (column by column, off-diagonal entries times sqrt 2) of an m x m symmetric matrix."""
    cols = np.concatenate([np.full(j + 1, j) for j in range(m)])
    rows = np.concatenate([np.arange(j + 1) for j in range(m)])
    scale = np.where(rows == cols, 1.0, np.sqrt(2.0))
    return rows, cols, scale


def _mat(v: np.ndarray, m: int) -> np.ndarray:
    """Symmetric matrix(es) of scaled triangle vector(s) ``v`` (..., m(m+1)/2)."""
    rows, cols, scale = _triangle(m)
    M = np.zeros((*v.shape[:-1], m, m))
    w = v / scale
    M[..., rows, cols] = w
    M[..., cols, rows] = w
    return M


def _svec(M: np.ndarray) -> np.ndarray:
    rows, cols, scale = _triangle(M.shape[-1])
    return M[..., rows, cols] * scale


class ConicData:
    """min 1/2 x^T P x + q^T x s.t. A x + s = b, s in {0}^z x PSD(m_1) x ... (Clarabel form).

    Parameters
    ----------
    P : sparse (N, N), symmetric
    q : (N,) ndarray
    A : sparse (M, N)
    b : (M,) ndarray
    n_zero : int
        Rows of the zero cone (first).
    psd_orders : sequence of int
        Orders of the positive semidefinite cones, in row order after the zero cone.
    """

    def __init__(self, P, q, A, b, n_zero: int, psd_orders):
        self.P = sp.csr_matrix(P)
        self.q = np.asarray(q, dtype=float)
        A = sp.csc_matrix(A)
        self.b = np.asarray(b, dtype=float)
        self.n_zero = int(n_zero)
        self.psd_orders = [int(m) for m in psd_orders]
        dims = [m * (m + 1) // 2 for m in self.psd_orders]
        if A.shape[0] != self.n_zero + sum(dims) or self.b.shape != (A.shape[0],):
            raise ValueError(f"A {A.shape} / b {self.b.shape} do not match the cones "
                             f"(zero {self.n_zero}, psd {self.psd_orders})")
        self.A0 = A[: self.n_zero].toarray()
        self.b0 = self.b[: self.n_zero]
        self.cones = []  # (order, b_c, A_c restricted to its columns (sparse), columns)
        off = self.n_zero
        for m, d in zip(self.psd_orders, dims, strict=True):
            Ac = A[off:off + d]
            cols = np.flatnonzero(np.diff(Ac.indptr))
            self.cones.append((m, self.b[off:off + d], sp.csr_matrix(Ac[:, cols]), cols))
            off += d
        self.n = A.shape[1]
        self.barrier_degree = int(sum(self.psd_orders))

    def slacks(self, x: np.ndarray) -> list[np.ndarray]:
        """mat(b_c - A_c x) for every PSD cone."""
        return [_mat(bc - Ac @ x[cols], m) for m, bc, Ac, cols in self.cones]

    def is_interior(self, x: np.ndarray) -> bool:
        """Every slack matrix positive definite (Cholesky), as Newton's method needs."""
        return bool(np.all(np.isfinite(x))) and np.isfinite(_barrier_value(self, x))

    def tightened_b(self, margin: float) -> np.ndarray:
        """b with every PSD cone shifted to mat(b_c - A_c x) - margin I >= 0."""
        b = self.b.copy()
        off = self.n_zero
        for m in self.psd_orders:
            d = m * (m + 1) // 2
            b[off:off + d] -= margin * _svec(np.eye(m))
            off += d
        return b


def _barrier_derivatives(data: ConicData, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient and Hessian of -sum log det mat(b_c - A_c x) at an interior ``x``."""
    g = np.zeros(data.n)
    H = np.zeros((data.n, data.n))
    for S, (_, _, Ac, cols) in zip(data.slacks(x), data.cones, strict=True):
        Sinv = slack_inverse(S)
        g[cols] += Ac.T @ _svec(Sinv)
        # H = A_c^T M A_c, M the Hessian of -log det in the scaled triangle coordinates
        AtM = np.asarray((Ac.T @ _logdet_hessian(Sinv)))
        H[np.ix_(cols, cols)] += np.asarray((Ac.T @ AtM.T)).T
    return g, H


def slack_inverse(S: np.ndarray) -> np.ndarray:
    """S^-1 of a positive definite slack from its Cholesky factor, S^-1 = L^-T L^-1
    (symmetric by construction, unlike a general solve)."""
    Li = np.linalg.solve(np.linalg.cholesky(S), np.eye(S.shape[0]))
    return Li.T @ Li


def _logdet_hessian(Sinv: np.ndarray) -> np.ndarray:
    """Hessian of -log det mat(s) in the scaled triangle coordinates at S = Sinv^-1.

    M_pq = tr(S^-1 E_p S^-1 E_q) for the unit matrices E_p = a_p (e_i e_j^T + e_j e_i^T)
    of p = (i, j), a_p = 1/2 on the diagonal and 1/sqrt 2 off it:
    M_pq = 2 a_p a_q (S^-1_ik S^-1_jl + S^-1_il S^-1_jk), q = (k, l).
    """
    rows, cols, scale = _triangle(Sinv.shape[0])
    a = np.where(rows == cols, 0.5, 1.0 / np.sqrt(2.0))
    M = Sinv[np.ix_(rows, rows)] * Sinv[np.ix_(cols, cols)]
    M += Sinv[np.ix_(rows, cols)] * Sinv[np.ix_(cols, rows)]
    M *= 2.0 * a[:, None] * a[None, :]
    return M


def _barrier_value(data: ConicData, x: np.ndarray) -> float:
    """-sum log det mat(b_c - A_c x), inf outside the interior (Cholesky factors only)."""
    return log_det_barrier(data.slacks(x))


def log_det_barrier(slacks) -> float:
    """-sum log det S over the symmetric matrices ``slacks``; inf unless every one is
    positive definite (Cholesky factors only)."""
    val = 0.0
    for S in slacks:
        try:
            Lc = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return np.inf
        val -= 2.0 * np.sum(np.log(np.diag(Lc)))
    return val


def _newton_direction(H: np.ndarray, g: np.ndarray, it: int) -> tuple[np.ndarray, float]:
    """Newton step -H^-1 g of the reduced problem and the diagonal shift it needed (0: none)."""
    # symmetric diagonal (Jacobi) scaling: near the boundary of a cone the curvature
    # of a few coordinates is ~1e15 times that of the others
    d = np.diag(H)
    if not (np.all(np.isfinite(H)) and np.all(d > 0)):
        raise CentralPointError(f"Hessian not positive definite at iteration {it}: "
                                f"diagonal min {np.min(d):.3g} or not finite")
    dj = np.sqrt(d)
    Hs = H / dj[:, None]
    Hs /= dj[None, :]
    Hc = None
    for shift in _HESSIAN_SHIFTS:
        # the barrier Hessian is positive definite; where round-off makes the scaled
        # matrix indefinite (condition >~ 1e16 far from the centre) a small diagonal
        # shift (Levenberg-Marquardt) still gives a descent direction. The minimiser
        # does not depend on it (it is where the gradient vanishes). Where the Hessian
        # stays that ill-conditioned at the centre (a 4-sensor rig: scaled condition
        # > 1e16), a shift of 1e-12 changes the steps only in directions of scaled
        # curvature below 1e-12, which the solution does not resolve anyway
        try:
            Hc = sla.cho_factor(Hs + shift * np.eye(Hs.shape[0]) if shift else Hs,
                                check_finite=False)
        except np.linalg.LinAlgError:
            continue
        break
    if Hc is None:
        w = np.linalg.eigvalsh(Hs)
        raise CentralPointError(f"Hessian not positive definite at iteration {it}: "
                                f"eigenvalues of the scaled Hessian {w[:3]} .. "
                                f"{w[-1]:.3g}")
    return -sla.cho_solve(Hc, g / dj, check_finite=False) / dj, shift


def central_point(data: ConicData, x0: np.ndarray, t: float, max_iter: int = 200,
                  ) -> tuple[np.ndarray, dict]:
    """Newton's method for x*(t) (module docstring) from a strictly feasible ``x0``.

    Returns ``(x, info)``; info has ``iterations``, ``newton_decrement`` (the last one,
    squared) and ``barrier_degree``. Raises :class:`CentralPointError` if ``x0`` is not
    strictly inside every cone or the decrement does not reach round-off.
    """
    if not t > 0:
        raise ValueError(f"t must be > 0, got {t!r}")
    # equality constraints: x = x_p + N z (A_0 has full row rank in cvxpy's data)
    if data.n_zero:
        U, sv, Vt = np.linalg.svd(data.A0, full_matrices=True)
        r = int(np.sum(sv > 1e-12 * sv[0]))
        N = Vt[r:].T
        x = x0 - Vt[:r].T @ ((U[:, :r].T @ (data.A0 @ x0 - data.b0)) / sv[:r])
    else:
        N = np.eye(data.n)
        x = np.array(x0, dtype=float)
    P, q = data.P, data.q

    def value(x):
        return t * (0.5 * x @ (P @ x) + q @ x) + _barrier_value(data, x)

    def derivatives(x):
        gb, Hb = _barrier_derivatives(data, x)
        Hb += t * P.toarray()
        return N.T @ (t * (P @ x + q) + gb), N.T @ (Hb @ N)

    x, info = newton_centre(value, derivatives, x, max_iter=max_iter, lift=lambda dz: N @ dz)
    info.update(barrier_degree=data.barrier_degree, t=float(t))
    return x, info


def newton_centre(value, derivatives, x0: np.ndarray, max_iter: int = 200, lift=None,
                  decrement_tol: float | None = None, stop=None) -> tuple[np.ndarray, dict]:
    """Minimise a self-concordant ``value`` (inf outside its domain) by Newton's method.

    ``derivatives(x)`` gives the gradient and Hessian in the reduced coordinates of the
    step, ``lift`` maps a reduced step to x (identity if None). Armijo backtracking inside
    the domain while the squared decrement is >= 1e-6, then pure Newton steps until it is
    below 1e-13 (one more step puts the error at round-off); with ``decrement_tol`` the
    iteration stops as soon as the squared decrement is below it (a loose centring), and
    with ``stop`` as soon as ``stop(x)`` is true after a step.
    Returns ``(x, info)``; raises :class:`CentralPointError` if x0 is outside the domain,
    a line search fails or ``max_iter`` steps do not converge.
    """
    x = np.array(x0, dtype=float)
    f = value(x)
    if not np.isfinite(f):
        raise CentralPointError("the start point is not strictly inside every cone")
    history, shifted = [], []
    for it in range(1, max_iter + 1):
        g, H = derivatives(x)
        dz, shift = _newton_direction(H, g, it)
        if shift:
            shifted.append(it)
        lam2 = float(-g @ dz)
        history.append(lam2)
        if decrement_tol is not None and lam2 < decrement_tol:
            break
        dx = dz if lift is None else lift(dz)
        if lam2 < 1e-6:
            # pure Newton in the quadratic region (decreases of lam2 / 2 are then near the
            # round-off of f, so no line search; only the interior is checked); once
            # lam2 < 1e-13 one more step puts the error at round-off (~lam2^2) and ends
            fn = value(x + dx)
            if not np.isfinite(fn):
                raise CentralPointError(f"full Newton step left the cones at iteration {it}")
            x, f = x + dx, fn
            if lam2 < 1e-13:
                break
            continue
        # backtracking (Armijo) from the full step, inside the cones
        step = 1.0
        while True:
            fn = value(x + step * dx)
            if np.isfinite(fn) and fn <= f - 0.25 * step * lam2:
                break
            step *= 0.5
            if step < 1e-12:
                raise CentralPointError(f"line search failed at iteration {it} "
                                        f"(decrement^2 {lam2:.3g})")
        x = x + step * dx
        f = fn
        if stop is not None and stop(x):
            break
    else:
        raise CentralPointError(f"no convergence in {max_iter} Newton steps "
                                f"(decrement^2 {history[-1]:.3g})")
    return x, {"iterations": it, "newton_decrement_sq": history[-1],
               "shifted_iterations": shifted,
               "decrement_history": [float(h) for h in history]}
