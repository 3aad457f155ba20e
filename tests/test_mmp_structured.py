"""The structured barrier of the MMP LMIs (issue 14) against cvxpy's form of the same LMIs,
finite differences and the conic route (Clarabel start + Newton on cvxpy's data)."""

from __future__ import annotations

import numpy as np
import pytest
from test_mmp import BAND, _small_problem

from rotorfdi_bench.detectors.mmp import design_mmp
from rotorfdi_bench.detectors.mmp.lmis import CvxpyLMIs, ScaledModel, structured_lmis
from rotorfdi_bench.detectors.mmp.problem import _conic_design
from rotorfdi_bench.detectors.mmp.structured import (
    LMI,
    MatrixTerm,
    StructuredProblem,
    barrier_method,
)


def _sym(rng, k):
    G = rng.standard_normal((k, k))
    return G + G.T


@pytest.fixture(scope="module")
def model():
    return ScaledModel(_small_problem(BAND)[1])


def test_slacks_equal_cvxpy_lmis(model):
    """Every LMI matrix of the structured form equals cvxpy's expression, entry by entry,
    at a random (not feasible) point; the objectives differ by a constant only."""
    lm, sp_ = CvxpyLMIs(model), structured_lmis(model)
    rng = np.random.default_rng(0)
    n, p = model.n, model.p
    for scale in (1.0, 0.3):
        P11, Pref = scale * _sym(rng, n), scale * _sym(rng, 2 * n)
        X, V, g = rng.standard_normal((n, p)), rng.standard_normal((p, p)), 3.0 * scale
        lm.P11.value, lm.X.value, lm.V.value, lm.gamma.value = P11, X, V, g
        lm.P22.value, lm.P23.value, lm.P33.value = Pref[:n, :n], Pref[:n, n:], Pref[n:, n:]
        z = sp_.pack([P11, Pref, X, V], [g])
        slacks = sp_.slacks(z)
        cons = lm.constraints + lm.storage_bounds
        assert len(cons) == len(slacks) == len(sp_.lmis)
        for c, S in zip(cons, slacks, strict=True):
            np.testing.assert_allclose(c.expr.value, S, rtol=0, atol=1e-13 * np.abs(S).max())
        offset = (lm.gamma + model.selection_weight * lm.selection_term()).value
        offset -= sp_.objective(z)
        if scale == 1.0:
            first = offset
    assert offset == pytest.approx(first, rel=1e-12)


def _problem_of(shapes, term_vars, n_scalars: int, cap_var: int, seed: int,
                ) -> tuple[StructuredProblem, np.ndarray]:
    """A random structured problem near a random interior point z: one LMI of order 8 with
    a random term He(L X R) per entry of ``term_vars`` and the scalars (the first with a
    random symmetric D, the second with I), and X_cap_var > -I."""
    rng = np.random.default_rng(seed)
    m = 8
    terms = [MatrixTerm(v, rng.standard_normal((m, shapes[v][0])),
                        rng.standard_normal((shapes[v][1], m))) for v in term_vars]
    scalars = [(0, _sym(rng, m)), (1, np.eye(m))][:n_scalars]
    r = shapes[cap_var][0]
    lmis = [LMI(60.0 * np.eye(m), terms, scalars),
            LMI(np.eye(r), [MatrixTerm(cap_var, np.eye(r), 0.5 * np.eye(r))])]
    n = sum(r * (r + 1) // 2 if sym else r * k for r, k, sym in shapes) + n_scalars
    prob = StructuredProblem(shapes, n_scalars, lmis, np.zeros(n), np.zeros((n, n)))
    z = 0.05 * rng.standard_normal(prob.n)
    assert prob.is_interior(z)
    return prob, z


def _random_problem(seed: int = 1) -> tuple[StructuredProblem, np.ndarray]:
    """Symmetric and full variables, two terms on one variable, scalar terms."""
    return _problem_of([(3, 3, True), (3, 2, False), (2, 2, False)], [0, 1, 0, 2], 2, 0, seed)


def _two_symmetric_problem(seed: int = 2) -> tuple[StructuredProblem, np.ndarray]:
    """Two symmetric variables coupled in one LMI, a full one, and a scalar: every kind of
    Hessian block (symmetric x symmetric off the diagonal included)."""
    return _problem_of([(3, 3, True), (2, 4, False), (4, 4, True)], [0, 2, 1, 2], 1, 2, seed)


def test_barrier_gradient_and_hessian_match_finite_differences():
    prob, z = _random_problem()
    g, H = prob.barrier_derivatives(z)
    h = 1e-6
    E = np.eye(prob.n)
    fd_g = np.array([(prob.barrier_value(z + h * e) - prob.barrier_value(z - h * e)) / (2 * h)
                     for e in E])
    np.testing.assert_allclose(g, fd_g, rtol=1e-6, atol=1e-8 * np.abs(g).max())
    fd_H = np.column_stack([(prob.barrier_derivatives(z + h * e)[0]
                             - prob.barrier_derivatives(z - h * e)[0]) / (2 * h) for e in E])
    np.testing.assert_allclose(H, fd_H, rtol=1e-5, atol=1e-7 * np.abs(H).max())
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())


@pytest.mark.parametrize("make", [_random_problem, _two_symmetric_problem])
def test_barrier_hessian_equals_the_dense_trace_formula(make):
    """The blockwise Kronecker assembly against the textbook formula in z directly:
    H_kl = sum_c tr(S_c^-1 A_k S_c^-1 A_l), A_k = S_c(z + e_k) - S_c(z) (S_c is affine),
    and the gradient g_k = -sum_c tr(S_c^-1 A_k); ``out`` gets the same Hessian."""
    prob, z = make()
    S0 = prob.slacks(z)
    Si = [np.linalg.inv(S) for S in S0]
    A = [[Sk - S for Sk, S in zip(prob.slacks(z + e), S0, strict=True)]
         for e in np.eye(prob.n)]
    H_ref = np.array([[sum(np.trace(Sc @ Ak[c] @ Sc @ Al[c]) for c, Sc in enumerate(Si))
                       for Al in A] for Ak in A])
    g_ref = np.array([-sum(np.trace(Sc @ Ak[c]) for c, Sc in enumerate(Si)) for Ak in A])
    g, H = prob.barrier_derivatives(z)
    scale = np.abs(H_ref).max()
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-11 * np.abs(g_ref).max())
    out = np.full((prob.n, prob.n), np.nan)
    g2, H2 = prob.barrier_derivatives(z, out=out)
    assert H2 is out
    np.testing.assert_array_equal(H2, H)
    np.testing.assert_array_equal(g2, g)
    with pytest.raises(ValueError, match="out must be a float64 array of shape"):
        prob.barrier_derivatives(z, out=np.empty((prob.n, prob.n + 1)))


def test_pack_unpack_round_trip():
    prob, z = _random_problem()
    mats, scal = prob.unpack(z)
    assert np.array_equal(mats[0], mats[0].T)
    np.testing.assert_array_equal(prob.pack(mats, scal), z)


def test_structured_central_point_equals_the_conic_route(model):
    """Two methods, one point: the structured barrier method (phase I from an infeasible
    start, then the barrier stages) and Newton's method on cvxpy's conic data from a
    Clarabel start reach the same central point."""
    design = design_mmp(model.prob)
    info = design.info["central_point"]
    assert design.solver_status == "central_point" and info["method"] == "structured barrier"
    assert info["phase_one_steps"] > 0 and info["newton_decrement_sq"] < 1e-13
    status, (P11, X, V, gamma), _, conic = _conic_design(model, 1e-7, 1e-8, 200, False)
    assert status == "central_point" and "iterations" in conic
    assert design.gamma == pytest.approx(gamma, rel=1e-9)
    L_conic = model.w0 * (np.linalg.solve(P11, X) / model.s[:, None]) / model.s_y
    np.testing.assert_allclose(design.L, L_conic, rtol=0, atol=1e-7 * np.abs(L_conic).max())
    np.testing.assert_allclose(design.V, V / model.s_y, rtol=0,
                               atol=1e-7 * np.abs(design.V).max())


def test_phase_one_of_an_infeasible_problem_fails_cleanly():
    """x > 1 and x < 0: phase I cannot reach the interior and says so."""
    from rotorfdi_bench.detectors.mmp.central import CentralPointError

    lmis = [LMI(-np.eye(1), [], [(0, np.eye(1))]), LMI(np.zeros((1, 1)), [], [(0, -np.eye(1))])]
    prob = StructuredProblem([], 1, lmis, np.ones(1), np.zeros((1, 1)))
    cap = [LMI(10.0 * np.eye(1), [], [(0, -np.eye(1))])]
    with pytest.raises(CentralPointError, match="phase I"):
        barrier_method(prob, np.array([0.5]), 1.0, bounds=cap)
