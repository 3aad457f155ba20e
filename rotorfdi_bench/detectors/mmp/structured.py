"""The barrier of the model-matching LMIs in their own structure: Newton's method without a
conic solver (issue 14: a cold 8-sensor design in seconds, not a minute).

Every LMI of :mod:`.problem` is affine in the matrix variables and of the form

.. math::

    S_c(x) = S_{c,0} + \\sum_t \\operatorname{He}(L_t X_{v(t)} R_t)
           + \\sum_k x_k D_{c,k} \\succ 0, \\qquad \\operatorname{He}(M) = M + M^T,

with small dense factors L_t (m x r), R_t (c x m) and scalar variables x_k (gamma, and
the phase-I slack). The Hessian of -log det S in the full (row-major) entries of the
matrix variables is then a sum of Kronecker-type outer products of small Gram matrices,

.. math::

    \\partial^2 / \\partial X_{ab} \\partial Y_{cd} =
    2 (R_u S^{-1} L_t)_{da} (R_t S^{-1} L_u)_{bc}
    + 2 (L_u^T S^{-1} L_t)_{ca} (R_t S^{-1} R_u^T)_{bd}

(terms t of X and u of Y), so a Newton step costs O(n_var^2) per cone plus one Cholesky
factor of the reduced Hessian, where the conic form (:mod:`.central`, cvxpy's data)
costs O(n_var^2 m^2) per cone and a Clarabel iteration more still. Symmetric variables
enter through their upper triangles (``z``), the map z -> full entries is :attr:`T`.

The function minimised is the same as :mod:`.central`'s - t (gamma + rho f) minus the sum
of log det of the same LMIs - which does not depend on how the variables are
parametrised, so its minimiser (the central point, unique) is the same design; only the
way to it differs: a phase I (minimise a common slack s of the LMIs the start violates,
until every LMI holds) and a barrier method over increasing t, each centring by the
Newton iteration of :func:`.central.newton_centre`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .central import CentralPointError, log_det_barrier, newton_centre, slack_inverse

__all__ = ["MatrixTerm", "LMI", "StructuredProblem", "barrier_method"]


@dataclass
class MatrixTerm:
    """He(L X_var R) in an LMI (L: m x r, R: c x m, X_var: r x c)."""

    var: int
    L: np.ndarray
    R: np.ndarray


@dataclass
class LMI:
    """S(x) = S0 + sum He(L X R) + sum x_k D_k > 0 (order m)."""

    S0: np.ndarray
    terms: list = field(default_factory=list)
    scalars: list = field(default_factory=list)  # (scalar index, D (m, m) symmetric)

    @property
    def order(self) -> int:
        return self.S0.shape[0]


class StructuredProblem:
    """min t (c^T z + 1/2 z^T Q z) - sum_c log det S_c(z) over the variables' entries z.

    Parameters
    ----------
    shapes : list of (rows, cols, symmetric)
        Matrix variables, in the order the terms' ``var`` index them.
    n_scalars : int
        Scalar variables (after the matrix entries in z).
    lmis : list of :class:`LMI`
    c, Q : ndarray
        Linear and quadratic objective in z (Q symmetric positive semidefinite).
    """

    def __init__(self, shapes, n_scalars: int, lmis, c, Q):
        self.shapes = [(int(r), int(k), bool(s)) for r, k, s in shapes]
        self.n_scalars = int(n_scalars)
        self.lmis = list(lmis)
        rows, cols, self.offsets, self.z_offsets = [], [], [], []
        off = zoff = 0
        for r, k, sym in self.shapes:
            self.offsets.append(off)
            self.z_offsets.append(zoff)
            i, j = np.divmod(np.arange(r * k), k)
            if sym:
                if r != k:
                    raise ValueError(f"symmetric variable must be square, got {r} x {k}")
                iu, ju = np.triu_indices(r)
                zidx = np.empty((r, r), dtype=int)
                zidx[iu, ju] = zidx[ju, iu] = np.arange(iu.size)
                zi = zidx[i, j]
                zoff_next = zoff + iu.size
            else:
                zi = np.arange(r * k)
                zoff_next = zoff + r * k
            rows.append(off + np.arange(r * k))
            cols.append(zoff + zi)
            off += r * k
            zoff = zoff_next
        self.n_full_matrix, self.n_z_matrix = off, zoff
        rows.append(off + np.arange(self.n_scalars))
        cols.append(zoff + np.arange(self.n_scalars))
        self.n_full, self.n = off + self.n_scalars, zoff + self.n_scalars
        r_, c_ = np.concatenate(rows), np.concatenate(cols)
        #: full entries (row-major per matrix, then the scalars) from z
        self.T = sp.csr_matrix((np.ones(r_.size), (r_, c_)), shape=(self.n_full, self.n))
        self.c = np.asarray(c, dtype=float)
        self.Q = np.asarray(Q, dtype=float)
        self.barrier_degree = int(sum(lmi.order for lmi in self.lmis))
        # the Newton steps' Hessian (n, n), allocated by the first one: a fresh 6 MB array
        # every step costs its page faults
        self._hessian_work = None
        #: per symmetric variable: the full (row-major) entries (a, b) and (b, a) of its
        #: coordinates a <= b, and which coordinates are diagonal
        self._symmetric_index = {}
        self._block_work: dict = {}  # (v, w) -> work arrays of :meth:`_full_block`
        for var, (r, _, sym) in enumerate(self.shapes):
            if sym:
                iu, ju = np.triu_indices(r)
                self._symmetric_index[var] = (iu * r + ju, ju * r + iu, iu == ju)

    # ------------------------------------------------------------------ variables
    def unpack(self, z: np.ndarray) -> tuple[list, np.ndarray]:
        """(matrices, scalars) of z."""
        full = self.T @ z
        mats = [full[o:o + r * k].reshape(r, k) for o, (r, k, _) in zip(self.offsets, self.shapes,
                                                                           strict=True)]
        return mats, full[self.n_full_matrix:]

    def pack(self, mats, scalars) -> np.ndarray:
        """z of symmetric / full matrices and scalars (inverse of :meth:`unpack`)."""
        parts = []
        for M, (r, _, sym) in zip(mats, self.shapes, strict=True):
            M = np.asarray(M, dtype=float)
            parts.append(M[np.triu_indices(r)] if sym else M.ravel())
        return np.concatenate([*parts, np.asarray(scalars, dtype=float).ravel()])

    def slacks(self, z: np.ndarray) -> list[np.ndarray]:
        mats, scal = self.unpack(z)
        out = []
        for lmi in self.lmis:
            U = sum((t.L @ (mats[t.var] @ t.R) for t in lmi.terms), np.zeros_like(lmi.S0))
            S = lmi.S0 + U + U.T
            for k, D in lmi.scalars:
                S = S + scal[k] * D
            out.append(S)
        return out

    # ------------------------------------------------------------------ barrier
    def barrier_value(self, z: np.ndarray) -> float:
        """-sum log det S_c(z); inf outside the interior (Cholesky)."""
        return log_det_barrier(self.slacks(z))

    def is_interior(self, z: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(z))) and np.isfinite(self.barrier_value(z))

    def barrier_derivatives(self, z: np.ndarray, out: np.ndarray | None = None,
                            ) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Hessian of -sum log det S_c in z (module docstring); the Hessian
        is written into ``out`` (an (n, n) float64 array) when given.

        The Kronecker factors of every variable pair are collected over all LMIs and each
        block of the Hessian in the full entries is formed once, by one matrix product
        (the factors stacked along its inner dimension), and reduced to z's coordinates
        right away (:meth:`_reduce`): the Hessian of all full entries, 2.5 times the size
        of z's, is never stored. Memory traffic, not flops, is the cost here. The result
        is, bit for bit, T^T (T^T H)^T of that full Hessian H (the reductions sum the same
        entries in the same order).
        """
        g = np.zeros(self.n_full)
        ns, nzm = self.n_scalars, self.n_z_matrix
        # the scalars' columns of the full Hessian, H[:n_full_matrix, base + k] (equal
        # to their rows: the same terms are added to both), and the scalar block
        h_scalar = np.zeros((self.n_full_matrix, ns))
        h_scalars = np.zeros((ns, ns))
        factors: dict = {}
        for S, lmi in zip(self.slacks(z), self.lmis, strict=True):
            self._collect_lmi(lmi, slack_inverse(S), g, h_scalar, h_scalars, factors)
        if out is None:
            Hz = np.zeros((self.n, self.n))
        else:
            if out.shape != (self.n, self.n) or out.dtype != np.float64:
                raise ValueError(f"out must be a float64 array of shape {(self.n, self.n)}, "
                                 f"got {out.dtype} {out.shape}")
            Hz = out
            Hz.fill(0.0)
        for (v, w), (ac, ad) in factors.items():
            B = self._full_block(v, w, ac, ad)
            zv, zw = self._z_block(v), self._z_block(w)
            # T_w^T (T_v^T B)^T: rows of B reduced first, then its columns
            Hz[zw, zv] = self._reduce(w, self._reduce(v, B), axis=1).T
            if v != w:  # the block (w, v) of the full Hessian is B^T: columns first
                Hz[zv, zw] = self._reduce(v, self._reduce(w, B, axis=1))
        for v in range(len(self.shapes)):
            red = self._reduce(v, h_scalar[self._block(v)])
            Hz[self._z_block(v), nzm:] = red
            Hz[nzm:, self._z_block(v)] = red.T
        Hz[nzm:, nzm:] = h_scalars.T
        return self.T.T @ g, Hz

    def _reduce(self, var: int, M: np.ndarray, axis: int = 0) -> np.ndarray:
        """T_var^T M (``axis`` 0; M T_var for ``axis`` 1) for the r k full entries of
        variable ``var`` along ``axis`` of the 2-D M: the entries (a, b) and (b, a) of a
        symmetric variable summed into its coordinate a <= b (the diagonal once); a
        general variable's entries as they are."""
        if not self.shapes[var][2]:
            return M
        upper, lower, diag = self._symmetric_index[var]
        red = np.take(M, upper, axis=axis)
        red += np.take(M, lower, axis=axis)
        if axis == 0:
            red[diag] *= 0.5
        else:
            red[:, diag] *= 0.5
        return red

    def _block(self, var: int) -> slice:
        r, k, _ = self.shapes[var]
        return slice(self.offsets[var], self.offsets[var] + r * k)

    def _z_block(self, var: int) -> slice:
        """The coordinates of variable ``var`` in z."""
        r, k, sym = self.shapes[var]
        size = r * (r + 1) // 2 if sym else r * k
        return slice(self.z_offsets[var], self.z_offsets[var] + size)

    def _collect_lmi(self, lmi: LMI, Si, g, h_scalar, h_scalars, factors: dict) -> None:
        """One LMI's gradient (into g), the scalars' Hessian columns (into ``h_scalar``,
        the scalar block into ``h_scalars``) and the Kronecker factors of its matrix
        blocks (into ``factors``).

        Term pair (t, u), variables v <= w: block[(a, b), (c, d)] = 2 G1[d, a] G2[b, c] +
        2 G3[c, a] G4[b, d] (module docstring), i.e. factor pairs (2 G3^T, G4) in the
        layout [a, c] [b, d] ("ac") and (2 G1^T, G2) in the layout [a, d] [b, c] ("ad").
        For a symmetric X_w the second is put in the "ac" layout too - that swaps its
        columns (c, d) and (d, c), which :attr:`T` merges into one coordinate anyway.
        """
        terms = lmi.terms
        SiL = [Si @ t.L for t in terms]
        RSi = [t.R @ Si for t in terms]
        for i, t in enumerate(terms):
            g[self._block(t.var)] -= 2.0 * (SiL[i].T @ t.R.T).ravel()
            for j in range(len(terms)):
                u = terms[j]
                # ordered pairs with v < w once, and with v == w both (t, u) and (u, t)
                if t.var > u.var or (t.var == u.var and j < i):
                    continue
                G1, G2 = u.R @ SiL[i], t.R @ SiL[j]
                G3, G4 = u.L.T @ SiL[i], RSi[i] @ u.R.T
                ac, ad = factors.setdefault((t.var, u.var), ([], []))
                ac.append((2.0 * G3.T, G4))
                (ac if self.shapes[u.var][2] else ad).append((2.0 * G1.T, G2))
                if t.var == u.var and j != i:  # the pair (u, t) of the same block
                    G1, G2 = t.R @ SiL[j], u.R @ SiL[i]
                    G3, G4 = t.L.T @ SiL[j], RSi[j] @ t.R.T
                    ac.append((2.0 * G3.T, G4))
                    (ac if self.shapes[t.var][2] else ad).append((2.0 * G1.T, G2))
        base = self.n_full_matrix
        SiD = [(k, Si @ D) for k, D in lmi.scalars]
        for k, SD in SiD:
            g[base + k] -= np.trace(SD)
            for k2, SD2 in SiD:
                h_scalars[k, k2] += np.sum(SD * SD2.T)
            for i, t in enumerate(terms):
                h_scalar[self._block(t.var), k] += 2.0 * (SiL[i].T @ SD.T @ t.R.T).ravel()

    def _full_block(self, v: int, w: int, ac: list, ad: list) -> np.ndarray:
        """The block (v, w) of the Hessian in the full entries: the sum of the kron-type
        products of the factor pairs (``ac`` is never empty).

        Written into work memory kept from step to step (the block and the factors'
        product are up to 8 MB each: fresh arrays cost their page faults every step);
        valid until the next call for the same (v, w).
        """
        r_v, c_v, _ = self.shapes[v]
        r_w, c_w, _ = self.shapes[w]
        work = self._block_work.get((v, w))
        if work is None:
            work = self._block_work[(v, w)] = (np.empty((r_v * c_v, r_w * c_w)),
                                                np.empty((r_v * c_v, r_w * c_w)))
        B, P = work
        view = B.reshape(r_v, c_v, r_w, c_w)
        X = np.stack([f[0] for f in ac]).reshape(len(ac), -1)
        Y = np.stack([f[1] for f in ac]).reshape(len(ac), -1)
        np.matmul(X.T, Y, out=P.reshape(r_v * r_w, c_v * c_w))
        # P + 0.0: the bits of 0.0 + P, the sum into a zero block it replaces
        np.add(P.reshape(r_v, r_w, c_v, c_w).transpose(0, 2, 1, 3), 0.0, out=view)
        if ad:
            X = np.stack([f[0] for f in ad]).reshape(len(ad), -1)
            Y = np.stack([f[1] for f in ad]).reshape(len(ad), -1)
            np.matmul(X.T, Y, out=P.reshape(r_v * c_w, c_v * r_w))
            view += P.reshape(r_v, c_w, c_v, r_w).transpose(0, 2, 3, 1)
        return B

    # ------------------------------------------------------------------ objective
    def objective(self, z: np.ndarray) -> float:
        return float(self.c @ z + 0.5 * z @ (self.Q @ z))

    def centre(self, z0: np.ndarray, t: float, decrement_tol: float | None = None,
               max_iter: int = 200, stop=None) -> tuple[np.ndarray, dict]:
        """x*(t) from the interior point z0 (``decrement_tol`` None: to round-off;
        ``stop``: see :func:`.central.newton_centre`)."""
        c, Q = self.c, self.Q
        tQ = t * Q  # the objective's Hessian, once per centring (not per Newton step)

        def value(z):
            return t * (c @ z + 0.5 * z @ (Q @ z)) + self.barrier_value(z)

        def derivatives(z):
            if self._hessian_work is None:
                self._hessian_work = np.empty((self.n, self.n))
            gb, Hb = self.barrier_derivatives(z, out=self._hessian_work)
            Hb += tQ
            return t * (c + Q @ z) + gb, Hb

        return newton_centre(value, derivatives, z0, max_iter=max_iter,
                             decrement_tol=decrement_tol, stop=stop)


#: squared Newton decrement at which an intermediate centring (phase I, and the
#: barrier stages before the last) stops; the last centring goes to round-off
LOOSE_DECREMENT = 1e-1


def _phase_one(problem: StructuredProblem, z0: np.ndarray, bounds, mu: float,
               ) -> tuple[np.ndarray, int]:
    """A point strictly inside every LMI: min s s.t. S_c(z) + s I > 0 (barrier method).

    ``bounds``: extra LMIs (in z) that keep the phase-I set bounded (e.g. gamma below a
    cap); they are not part of the design problem. Returns the first iterate strictly
    inside every LMI of ``problem`` and the number of Newton steps.
    """
    lams = [np.linalg.eigvalsh(S)[0] for S in problem.slacks(z0)]
    lam = min(lams)
    if lam > 0:
        return z0, 0
    k = problem.n_scalars
    # the slack only where z0 is outside: the LMIs z0 satisfies stay hard constraints, so
    # s* is set by the violated ones (an absolute slack shared with, e.g., P11 > P_MIN I
    # would have to go down to the smallest eigenvalue scale of the whole design)
    lmis = [LMI(lmi.S0, lmi.terms, [*lmi.scalars, (k, np.eye(lmi.order))]) if la <= 0 else lmi
            for lmi, la in zip(problem.lmis, lams, strict=True)]
    lmis += list(bounds)
    c = np.zeros(problem.n + 1)
    c[-1] = 1.0
    one = StructuredProblem(problem.shapes, k + 1, lmis, c, np.zeros((c.size, c.size)))
    s0 = -2.0 * lam
    y = np.concatenate([z0, [s0]])
    # at t = m / s0 the central slack is of the order of s0 (the start's own)
    t = one.barrier_degree / s0
    steps = 0

    def feasible(y):
        return problem.is_interior(y[:-1])

    for _ in range(60):
        y, info = one.centre(y, t, decrement_tol=LOOSE_DECREMENT, stop=feasible)
        steps += info["iterations"]
        if feasible(y):
            return y[:-1], steps
        if y[-1] > 2.0 * one.barrier_degree / t:
            # near-central: s* >= s - m / t (with a margin for the loose centring) > 0
            raise CentralPointError(f"phase I: the LMIs have no strictly feasible point "
                                    f"(common slack >= {y[-1] - 2.0 * one.barrier_degree / t:.3g})")
        t *= mu
    raise CentralPointError(f"phase I found no strictly feasible point (slack {y[-1]:.3g})")


def barrier_method(problem: StructuredProblem, z0: np.ndarray, t_target: float,
                   bounds=(), mu: float = 10.0, lower_bound: float = 0.0,
                   phase_one_mu: float = 10.0) -> tuple[np.ndarray, dict]:
    """The central point x*(t_target): phase I from ``z0``, then centring over t -> t_target.

    The stages are t_target / mu^k, ..., t_target / mu, t_target, from the first one at
    or above m / (objective - ``lower_bound``) at the phase-I point (a central point at t
    is m / t from the optimum). Returns ``(z, info)``; info as
    :func:`.central.newton_centre` for the last centring, plus ``total_newton_steps``
    (phase I included), ``phase_one_steps`` and ``barrier_stages``.
    """
    z, phase_one = _phase_one(problem, z0, bounds, phase_one_mu)
    steps = phase_one
    gap = problem.objective(z) - lower_bound
    t0 = problem.barrier_degree / gap if gap > 0 else t_target
    k = int(np.floor(np.log(t_target / t0) / np.log(mu))) if t0 < t_target else 0
    for j in range(k, -1, -1):
        z, info = problem.centre(z, t_target / mu ** j, None if j == 0 else LOOSE_DECREMENT)
        steps += info["iterations"]
    info.update(total_newton_steps=steps, phase_one_steps=phase_one, barrier_stages=k + 1)
    return z, info
