"""The central-point solver of the MMP design against closed-form references (issue 8)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize as so
import scipy.sparse as sp

from rotorfdi_bench.detectors.mmp.central import (
    CentralPointError,
    ConicData,
    _logdet_hessian,
    _mat,
    _newton_direction,
    _svec,
    central_point,
)


def _spd(m: int, seed: int) -> np.ndarray:
    G = np.random.default_rng(seed).standard_normal((m, m))
    return G @ G.T + m * np.eye(m)


def _identity_cone_data(C: np.ndarray, A0=None, b0=None) -> ConicData:
    """min tr(C X) (x = svec X) s.t. X >= 0 [and A0 x = b0]: s = b - A x = x."""
    m = C.shape[0]
    d = m * (m + 1) // 2
    rows_A = [sp.csr_matrix(A0)] if A0 is not None else []
    A = sp.vstack([*rows_A, -sp.identity(d)]).tocsc()
    b = np.concatenate([b0 if b0 is not None else np.zeros(0), np.zeros(d)])
    return ConicData(sp.csr_matrix((d, d)), _svec(C), A, b, 0 if A0 is None else len(b0), [m])


def test_svec_mat_round_trip_and_inner_product():
    rng = np.random.default_rng(0)
    S, U = _spd(5, 1), rng.standard_normal((5, 5))
    U = U + U.T
    np.testing.assert_allclose(_mat(_svec(S), 5), S)
    assert _svec(S) @ _svec(U) == pytest.approx(np.trace(S @ U), rel=1e-13)


def test_logdet_hessian_matches_finite_differences():
    m = 4
    S = _spd(m, 2)
    M = _logdet_hessian(np.linalg.inv(S))
    s0, h = _svec(S), 1e-6

    def grad(s):  # gradient of -log det mat(s) in the scaled triangle coordinates
        return -_svec(np.linalg.inv(_mat(s, m)))

    fd = np.column_stack([(grad(s0 + h * e) - grad(s0 - h * e)) / (2 * h)
                          for e in np.eye(s0.size)])
    np.testing.assert_allclose(M, fd, rtol=1e-6, atol=1e-9 * np.abs(M).max())


def test_central_point_of_trace_objective_is_the_inverse():
    """min t tr(C X) - log det X  =>  X = (t C)^-1."""
    C, t = _spd(4, 3), 7.0
    data = _identity_cone_data(C)
    x, info = central_point(data, _svec(np.eye(4)), t)
    np.testing.assert_allclose(_mat(x, 4), np.linalg.inv(t * C), rtol=1e-12, atol=1e-15)
    assert info["newton_decrement_sq"] < 1e-13


def test_central_point_with_an_equality_and_independent_of_the_start():
    """With tr X = 1: X = (t C + nu I)^-1, nu from tr = 1 (scalar root, brentq)."""
    m, t = 3, 5.0
    C = _spd(m, 4)
    A0 = _svec(np.eye(m))[None, :]  # <svec I, svec X> = tr X
    data = _identity_cone_data(C, A0, np.array([1.0]))
    w = np.linalg.eigvalsh(t * C)
    nu = so.brentq(lambda v: np.sum(1.0 / (w + v)) - 1.0, -w.min() + 1e-9, 1e6, xtol=1e-15)
    ref = np.linalg.inv(t * C + nu * np.eye(m))
    x1, _ = central_point(data, _svec(np.eye(m) / m), t)
    x2, _ = central_point(data, _svec(np.diag([0.7, 0.2, 0.1])), t)
    np.testing.assert_allclose(_mat(x1, m), ref, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-15)


def test_start_outside_the_cone_is_rejected():
    data = _identity_cone_data(_spd(3, 5))
    with pytest.raises(CentralPointError, match="strictly inside"):
        central_point(data, _svec(-np.eye(3)), 1.0)
    with pytest.raises(ValueError, match="t must be > 0"):
        central_point(data, _svec(np.eye(3)), 0.0)


def test_newton_direction_shifts_a_numerically_indefinite_hessian():
    """A positive semidefinite Hessian that round-off makes indefinite (rank 1 plus -1e-18
    on the diagonal): the plain Cholesky factor fails, a diagonal shift gives a descent
    direction; a plainly indefinite one is an error."""
    v = np.array([1.0, 2.0, -1.0])
    H = np.outer(v, v) - 1e-18 * np.eye(3) + np.diag([0.0, 0.0, 1e-30])
    g = np.array([1.0, 0.5, 0.25])
    dz, shift = _newton_direction(H, g + 0.0, 1)
    assert shift > 0 and float(g @ dz) < 0
    dz0, shift0 = _newton_direction(np.diag([2.0, 3.0, 4.0]), g, 1)
    assert shift0 == 0.0 and np.allclose(dz0, -g / [2.0, 3.0, 4.0], rtol=1e-14)
    with pytest.raises(CentralPointError, match="not positive definite"):
        _newton_direction(np.diag([1.0, -1.0, 1.0]), g, 7)
