"""Block-lifted state-space evaluation against the plain sample recursion.

References: the sample recursion written out here (float64), the same recursion in
extended precision (numpy.longdouble), and exact identities (modal basis, window sums).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
from rotorfdi_bench.detectors.lti import DiscreteFilter, LinearInitialState, foh_discretize
from rotorfdi_bench.utils.lifted import LiftedStateSpace, real_modal_basis


def _stable_system(rng, n=12, m=5, p=4, radius=0.97):
    F = rng.standard_normal((n, n))
    F *= radius / np.max(np.abs(np.linalg.eigvals(F)))
    return F, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))


def _recursion(F, B, C, D, x0, U, dtype=float):
    """x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j, one sample at a time."""
    F, B, C, D, U = (np.asarray(M, dtype=dtype) for M in (F, B, C, D, U))
    x = np.asarray(x0, dtype=dtype)
    Y = np.empty((U.shape[0], C.shape[0]), dtype=dtype)
    for j in range(U.shape[0]):
        Y[j] = C @ x + D @ U[j]
        x = F @ x + B @ U[j]
    return Y.astype(float), x.astype(float)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("N", [1, 7, 63, 64, 65, 1000, 4097])
@pytest.mark.parametrize("L", [2, 16, 31])
def test_lifted_equals_sample_recursion(N, L):
    rng = np.random.default_rng(N + 1000 * L)
    F, B, C, D = _stable_system(rng)
    x0 = rng.standard_normal(F.shape[0])
    U = rng.standard_normal((N, B.shape[1]))
    Y, x_end = LiftedStateSpace(F, B, C, D, block_length=L).simulate(x0, U)
    Y_ref, x_ref = _recursion(F, B, C, D, x0, U)
    assert Y.shape == Y_ref.shape
    assert _rel(Y, Y_ref) <= 1e-12
    assert _rel(x_end, x_ref) <= 1e-12


def test_lifted_is_as_accurate_as_the_recursion_vs_extended_precision():
    rng = np.random.default_rng(5)
    F, B, C, D = _stable_system(rng, n=16, m=10, p=8, radius=0.999)
    x0 = rng.standard_normal(16)
    U = rng.standard_normal((6000, 10))
    exact, _ = _recursion(F, B, C, D, x0, U, dtype=np.longdouble)
    plain, _ = _recursion(F, B, C, D, x0, U)
    lifted, _ = LiftedStateSpace(F, B, C, D).simulate(x0, U)
    assert _rel(lifted, exact) <= max(10 * _rel(plain, exact), 1e-13)


def test_long_signal_with_fast_poles_stays_finite_and_exact():
    """Powers of F underflow after a few levels (flushed to zero, no subnormals)."""
    rng = np.random.default_rng(6)
    F, B, C, D = _stable_system(rng, radius=0.2)
    U = rng.standard_normal((20_000, B.shape[1]))
    sys_ = LiftedStateSpace(F, B, C, D, block_length=8)
    Y, x_end = sys_.simulate(np.ones(F.shape[0]), U)
    Y_ref, x_ref = _recursion(F, B, C, D, np.ones(F.shape[0]), U)
    assert np.isfinite(Y).all()
    assert _rel(Y, Y_ref) <= 1e-12
    assert _rel(x_end, x_ref) <= 1e-12
    deepest = sys_._levels[-1]["P"]
    tiny = deepest[(deepest != 0) & (np.abs(deepest) < 1e-150)]
    assert tiny.size == 0


def test_lifted_rejects_bad_shapes():
    F = np.eye(3)
    with pytest.raises(ValueError, match="D must have shape"):
        LiftedStateSpace(F, np.ones((3, 2)), np.ones((1, 3)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="inconsistent shapes"):
        LiftedStateSpace(F, np.ones((2, 2)), np.ones((1, 3)), np.ones((1, 2)))
    with pytest.raises(ValueError, match="block_length"):
        LiftedStateSpace(F, np.ones((3, 2)), np.ones((1, 3)), np.ones((1, 2)), block_length=1)
    with pytest.raises(ValueError, match=r"U must have shape \(N, 2\)"):
        LiftedStateSpace(F, np.ones((3, 2)), np.ones((1, 3)), np.ones((1, 2))).simulate(
            np.zeros(3), np.ones((5, 3))
        )


def test_real_modal_basis_block_diagonalises():
    rng = np.random.default_rng(7)
    F, *_ = _stable_system(rng, n=9)
    T, Fm = real_modal_basis(F)
    assert np.allclose(np.linalg.solve(T, F @ T), Fm, atol=1e-12 * np.abs(F).max())
    # 2 x 2 blocks are normal: the powers of Fm never grow
    assert np.linalg.norm(Fm, 2) <= np.max(np.abs(np.linalg.eigvals(F))) * (1 + 1e-12)
    assert np.allclose(
        np.sort_complex(np.linalg.eigvals(Fm)), np.sort_complex(np.linalg.eigvals(F))
    )
    # a Jordan block is defective: no modal basis
    assert real_modal_basis(np.array([[0.5, 1.0], [0.0, 0.5]])) is None


# ---- the triangle-hold filter ------------------------------------------------------------------
def _triangle_hold_recursion(filt, v, x0):
    """x_j = Phi x_{j-1} + Ga v_{j-1} + Gb v_j, r_j = C x_j + D v_j (the defining form)."""
    x = np.asarray(x0, dtype=float)
    out = np.empty((v.shape[0], filt.n_outputs))
    out[0] = filt.C @ x + filt.D @ v[0]
    for j in range(1, v.shape[0]):
        x = filt.Phi @ x + filt.Ga @ v[j - 1] + filt.Gb @ v[j]
        out[j] = filt.C @ x + filt.D @ v[j]
    return out


def _continuous_system(rng, n=10, m=4, p=3, nonnormal=0.0):
    """Stable oscillatory A (poles -20..-5 +- i 100..2000 rad/s), optionally non-normal."""
    lam_re = -rng.uniform(5.0, 20.0, n // 2)
    lam_im = rng.uniform(100.0, 2000.0, n // 2)
    A = np.zeros((n, n))
    for k in range(n // 2):
        A[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = [[lam_re[k], lam_im[k]], [-lam_im[k], lam_re[k]]]
    S = np.eye(n) + nonnormal * np.triu(rng.standard_normal((n, n)), 1)
    A = S @ A @ np.linalg.inv(S)
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))


def test_filter_equals_triangle_hold_recursion_and_streams():
    rng = np.random.default_rng(8)
    A, B, C, D = _continuous_system(rng)
    M0 = rng.standard_normal((A.shape[0], B.shape[1]))
    filt = DiscreteFilter(A, B, C, D, 1e-4, LinearInitialState(M0))
    assert filt.method_ == "lifted"
    v = rng.standard_normal((5000, B.shape[1]))
    whole = filt.process(v)
    ref = _triangle_hold_recursion(filt, v, M0 @ v[0])
    assert _rel(whole, ref) <= 1e-12
    filt.reset()
    cuts = [0, 1, 2, 100, 101, 2000, 4999, 5000]
    parts = np.vstack([filt.process(v[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)])
    assert _rel(parts, whole) <= 1e-12
    assert filt.process(v[:0]).shape == (0, C.shape[0])


def test_non_normal_filter_uses_modal_coordinates():
    """Strong transient growth: lifted in modal coordinates, where Phi is normal; streaming
    equals whole-signal processing, and both are as exact as the float64 recursion."""
    rng = np.random.default_rng(9)
    A, B, C, D = _continuous_system(rng, nonnormal=3.0)  # growth 6e3, cond(T) 1e4
    filt = DiscreteFilter(A, B, C, D, 1e-4)
    assert filt.growth_ > filt.MAX_GROWTH
    assert filt.method_ == "lifted_modal"
    v = rng.standard_normal((3000, B.shape[1]))
    whole = filt.process(v)
    x0 = np.zeros(A.shape[0])
    plain = _triangle_hold_recursion(filt, v, x0)
    Phi, Ga, Gb = foh_discretize(A, B, 1e-4)
    ld = np.longdouble
    P, Ga_l, Gb_l, C_l, D_l, v_l = (np.asarray(M, dtype=ld) for M in (Phi, Ga, Gb, C, D, v))
    x = np.zeros(A.shape[0], dtype=ld)
    exact = np.empty((v.shape[0], C.shape[0]), dtype=ld)
    exact[0] = D_l @ v_l[0]
    for j in range(1, v.shape[0]):
        x = P @ x + Ga_l @ v_l[j - 1] + Gb_l @ v_l[j]
        exact[j] = C_l @ x + D_l @ v_l[j]
    exact = exact.astype(float)
    # documented accuracy of the modal path: the eigendecomposition perturbs Phi by about
    # cond(T) eps (relative); the plain recursion rounds at eps per step
    cond = np.linalg.cond(filt._T)
    assert _rel(plain, exact) <= 1e-12
    assert _rel(whole, exact) <= max(10 * _rel(plain, exact), 100 * cond * np.finfo(float).eps)
    assert _rel(whole, exact) <= 1e-10
    filt.reset()
    parts = np.vstack([filt.process(v[a:b]) for a, b in ((0, 333), (333, 334), (334, 3000))])
    assert _rel(parts, whole) <= 1e-12


# ---- windowed RMS evaluation ---------------------------------------------------------------------
@pytest.mark.parametrize("window_n", [1, 3, 50, 500])
def test_window_sums_equal_direct_sums_and_are_block_exact(window_n):
    rng = np.random.default_rng(window_n)
    fs = 10_000.0
    ev = ResidualEvaluator(window_s=window_n / fs, warmup_s=0.0)
    ev.fit([rng.standard_normal((2000, 3))], fs)
    assert ev.window_n_ == window_n
    r = rng.standard_normal((4321, 3)) * np.array([1.0, 5.0, 0.1])
    whole, _ = ev.process(r)
    q = np.mean((r / ev.scale_) ** 2, axis=1)
    direct = np.sqrt(
        sliding_window_view(np.concatenate([np.zeros(window_n - 1), q]), window_n).sum(axis=1)
        / window_n
    )
    assert np.max(np.abs(whole - direct) / direct) <= 1e-13
    ev.reset()
    cuts = sorted({0, 1, 2, window_n, window_n + 1, 1700, 4321})
    parts = np.concatenate(
        [ev.process(r[a:b])[0] for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    )
    # q is one BLAS matrix-vector product per block: equal to a few ulps, not bit for bit
    np.testing.assert_allclose(parts, whole, rtol=1e-14, atol=0.0)


def test_evaluator_mean_square_fast_paths_equal_the_definition():
    """q = mean_c (r_c / s_c(k))^2 of the speed table: constant speed (one scale row, the
    weighted product), varying speed (a scale per sample) and the global scale, against
    the formula written out with np.interp per channel; streaming equals one call."""
    rng = np.random.default_rng(5)
    fs = 10_000.0
    bins = np.array([100.0, 200.0, 300.0])
    ref = [(om, rng.standard_normal((3000, 4)) * (1.0 + om / 100.0)) for om in bins]
    ev = ResidualEvaluator(window_s=7 / fs, warmup_s=0.0, speed_settle_s=0.0)
    ev.fit([rng.standard_normal((2000, 4))], fs, [np.full(2000, 150.0)], ref, "speed")
    r = rng.standard_normal((1500, 4)) * np.array([1.0, 3.0, 0.2, 10.0])
    for om in (np.full(1500, 170.0), np.linspace(50.0, 350.0, 1500)):
        scale = np.column_stack(
            [np.interp(om, ev.speed_bins_rad_s_, ev.speed_scale_[:, c]) for c in range(4)]
        )
        q_def = np.mean((r / scale) ** 2, axis=1)
        q = ev._mean_square(r, om)
        assert np.max(np.abs(q - q_def) / q_def) <= 1e-14
        ev.reset()
        whole, _ = ev.process(r, om)
        direct = np.sqrt(
            sliding_window_view(np.concatenate([np.zeros(6), q_def]), 7).sum(axis=1) / 7
        )
        assert np.max(np.abs(whole - direct) / direct) <= 1e-13
        ev.reset()
        parts = np.concatenate([ev.process(r[a:b], om[a:b])[0] for a, b in
                                ((0, 1), (1, 5), (5, 700), (700, 1500))])
        np.testing.assert_allclose(parts, whole, rtol=1e-14, atol=0.0)
    ev_g = ResidualEvaluator(window_s=7 / fs, warmup_s=0.0).fit([r[:500] * 2.0], fs)
    q_def = np.mean((r / ev_g.scale_) ** 2, axis=1)
    assert np.max(np.abs(ev_g._mean_square(r, None) - q_def) / q_def) <= 1e-14


# ---- speed-scheduled filter ---------------------------------------------------------------------
def test_scheduled_filter_equals_scheduled_recursion_and_streams():
    from rotorfdi_bench.detectors.scheduled import ScheduledDiscreteFilter

    rng = np.random.default_rng(11)
    A, B, C, D = _continuous_system(rng)
    tables = [foh_discretize(A * (1.0 + 0.05 * i), B, 1e-4) for i in range(4)]
    Phi, Ga, Gb = (np.array([t[j] for t in tables]) for j in range(3))
    # long runs (lifted) and short runs (sample recursion), as at constant speed / run-up
    idx = np.concatenate([np.zeros(700), np.ones(5), [2, 3, 2], np.full(900, 3), [1]]).astype(int)
    v = rng.standard_normal((idx.size, B.shape[1]))
    x0 = rng.standard_normal(A.shape[0])
    ref = np.empty((idx.size, C.shape[0]))
    x = x0
    ref[0] = C @ x + D @ v[0]
    for j in range(1, idx.size):
        i = idx[j - 1]
        x = Phi[i] @ x + Ga[i] @ v[j - 1] + Gb[i] @ v[j]
        ref[j] = C @ x + D @ v[j]
    filt = ScheduledDiscreteFilter(Phi, Ga, Gb, C, D)
    whole = filt.process(v, idx, x0)
    assert _rel(whole, ref) <= 1e-12
    filt.reset()
    cuts = [0, 1, 2, 300, 702, 705, 706, 1200, idx.size]
    parts = np.vstack(
        [filt.process(v[a:b], idx[a:b], x0) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    )
    assert _rel(parts, whole) <= 1e-12
    with pytest.raises(ValueError, match="idx must lie in"):
        filt.process(v[:3], np.array([0, 1, 9]))
    # absent leading inputs (first_input): the same as zero columns, also when streaming
    # with blocks that have them and blocks that do not
    v0 = v.copy()
    v0[:, :2] = 0.0
    filt.reset()
    full = filt.process(v0, idx, x0)
    filt.reset()
    skipped = filt.process(v0[:, 2:], idx, x0, first_input=2)
    assert _rel(skipped, full) <= 1e-12
    filt.reset()
    mixed = np.vstack(
        [
            filt.process(v0[a:b, 2 * (i % 2) :], idx[a:b], x0, first_input=2 * (i % 2))
            for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True))
        ]
    )
    assert _rel(mixed, full) <= 1e-12
    with pytest.raises(ValueError, match="first_input must lie in"):
        filt.process(v[:3], idx[:3], first_input=v.shape[1] + 1)


def _time_major_state_recursion(sys_, x0, G, level):
    """The block-start recursion written time-major with separate products and additions
    (the reference of the position-major in-place evaluation)."""
    L, n = sys_.block_length, sys_.n_states
    lev = sys_._level(level)
    N = G.shape[0]
    if N <= 2 * L:
        X, x = np.empty((N, n)), x0
        for j in range(N):
            x = X[j] = x @ lev["FT"] + G[j]
        return X
    nb = -(-N // L)
    H = np.zeros((nb * L, n))
    H[:N] = G
    H3 = H.reshape(nb, L, n)
    for i in range(1, L):
        H3[:, i] = H3[:, i - 1] @ lev["FT"] + H3[:, i]
    ends = _time_major_state_recursion(sys_, x0, H3[:, L - 1].copy(), level + 1)
    starts = np.vstack([x0[None, :], ends[:-1]])
    X = starts @ lev["PT"] + H.reshape(nb, L * n)
    return X.reshape(nb * L, n)[:N]


@pytest.mark.parametrize("N", [3, 17, 40, 333, 2500, 4097])
def test_state_recursion_in_place_equals_time_major_products_bit_for_bit(N):
    """The in-place BLAS product-and-add (position-major) performs the same sums in the
    same order as separate time-major products and additions: the same bits, so that a
    design computed from lifted residuals (the MMP's estimated E) does not change."""
    rng = np.random.default_rng(N)
    F, B, C, D = _stable_system(rng)
    sys_ = LiftedStateSpace(F, B, C, D)
    x0 = rng.standard_normal(F.shape[0])
    G = rng.standard_normal((N, 3 * F.shape[0]))[:, : F.shape[0]]  # a strided view
    np.testing.assert_array_equal(
        sys_._state_recursion(x0, G, 1), _time_major_state_recursion(sys_, x0, G, 1)
    )


@pytest.mark.parametrize("N", [5, 16, 17, 33, 129, 1000])
def test_lifted_strided_inputs_and_absent_inputs_equal_the_recursion(N):
    """Inputs given as a strided view, and leading inputs left out (``first_input``),
    against the sample recursion with the zero columns written out."""
    rng = np.random.default_rng(N)
    F, B, C, D = _stable_system(rng)
    x0 = rng.standard_normal(F.shape[0])
    U = rng.standard_normal((N, 2 * B.shape[1]))[:, ::2]  # not contiguous
    U[:, :2] = 0.0
    sys_ = LiftedStateSpace(F, B, C, D, block_length=4, output_block=4)
    Y_ref, x_ref = _recursion(F, B, C, D, x0, U)
    for first, inputs in ((0, U), (2, U[:, 2:])):
        Y, x_end = sys_.simulate(x0, inputs, first_input=first)
        assert _rel(Y, Y_ref) <= 1e-12
        assert _rel(x_end, x_ref) <= 1e-12


def test_interp_columns_is_np_interp_bit_for_bit():
    from rotorfdi_bench.utils.interp import interp_columns

    rng = np.random.default_rng(12)
    xp = np.sort(rng.uniform(0.0, 1000.0, 40))
    table = rng.random((40, 5)) + 0.5
    x = np.concatenate([rng.uniform(-100.0, 1100.0, 5000), xp])
    ref = np.column_stack([np.interp(x, xp, table[:, c]) for c in range(5)])
    np.testing.assert_array_equal(interp_columns(x, xp, table), ref)


def _time_major_simulate(sys_, x0, U):
    """:meth:`LiftedStateSpace.simulate` written time-major with separate products and
    additions: T u_b of every block, the block starts by the time-major recursion, then
    O s_b added (the reference of the position-major, in-place evaluation)."""
    K, p = sys_.output_block, sys_.n_outputs
    blk = sys_._block_matrices(0)
    N = U.shape[0]
    nf = N // K
    Ub = U[: nf * K].reshape(nf, -1)
    Ym = Ub @ blk["TT"]
    G = Ub @ blk["WT"]
    S = np.vstack([x0[None, :], _time_major_state_recursion(sys_, x0, G, 1)])
    Ym = S[:-1] @ blk["OT"] + Ym
    return Ym.reshape(nf * K, p), S[-1]


@pytest.mark.parametrize("N", [64, 333, 2500, 10001])
@pytest.mark.parametrize(("K", "L"), [(4, 8), (1, 2), (5, 3), (2, 16)])
def test_simulate_equals_time_major_products_bit_for_bit(N, K, L):
    """The whole lifted evaluation (products into position-major work memory, rows moved
    between the layouts as single items, products added in place) gives the bits of the
    time-major reference: a change of layout must not change a residual, a threshold or
    an MMP design computed from them."""
    rng = np.random.default_rng(N + 7 * K + L)
    F, B, C, D = _stable_system(rng, n=16, m=8, p=8)
    sys_ = LiftedStateSpace(F, B, C, D, block_length=L, output_block=K)
    x0 = rng.standard_normal(16)
    U = rng.standard_normal((N, 8))
    Y, x_end = sys_.simulate(x0, U)
    nf = N // K
    Y_ref, s_ref = _time_major_simulate(sys_, x0, U)
    np.testing.assert_array_equal(Y[: nf * K], Y_ref)
    if nf * K == N:  # the carried state: a few ulps (the last block's own grouping)
        assert np.max(np.abs(x_end - s_ref)) <= 1e-14 * np.max(np.abs(s_ref))


@pytest.mark.parametrize("N", [1, 3, 15, 40])
def test_sample_recursion_equals_the_matmul_loop_bit_for_bit(N):
    """The sample recursion (np.dot per sample, written into ``out``) gives the bits of
    the loop of ``@`` products it replaced: short runs of the scheduled oracle, the rest
    after the last whole block and the reference all depend on it."""
    rng = np.random.default_rng(N)
    F, B, C, D = _stable_system(rng, n=16, m=10, p=8)
    sys_ = LiftedStateSpace(F, B, C, D)
    x0 = rng.standard_normal(16)
    U = rng.standard_normal((N, 10))
    for first in (0, 2):
        Ui = U[:, first:]
        Y_ref = Ui @ sys_._DT[first:]
        x = x0
        for j in range(N):
            Y_ref[j] += x @ sys_._CT
            x = x @ sys_._FT + Ui[j] @ sys_._BT[first:]
        out = np.full((N, 8), np.nan)
        Y, x_end = sys_.simulate(x0, Ui, samplewise=True, first_input=first, out=out)
        assert Y is out
        np.testing.assert_array_equal(Y, Y_ref)
        np.testing.assert_array_equal(x_end, x)


def test_growth_bounds_bracket_the_growth_and_give_the_same_realization():
    """lifted_realization(exact_growth=False) (the scheduled oracle's table entries)
    chooses the coordinates of the exact growth: normal, near-normal, strongly
    non-normal and defective transitions, growth near the threshold included."""
    rng = np.random.default_rng(17)
    cases = []
    for scale in (0.3, 0.9, 0.99):
        Q, _ = np.linalg.qr(rng.standard_normal((8, 8)))
        cases.append(scale * Q)  # normal: growth = scale
    for _ in range(20):
        F, *_ = _stable_system(rng, n=8, radius=float(rng.uniform(0.5, 0.99)))
        cases.append(F)
    J = 0.95 * np.eye(6) + np.diag(np.full(5, 1.0), 1)  # defective: no modal basis
    cases.append(J)
    # growth close to 2: a 2x2 non-normal block scaled so that max ||F^i|| ~ 2
    for target in (1.999999, 2.0000001):
        N = np.array([[0.5, 1.0], [0.0, 0.5]])
        g = LiftedStateSpace(N, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1))).growth()
        cases.append(np.array([[0.5, target / g], [0.0, 0.5]]))
    from rotorfdi_bench.utils.lifted import lifted_realization

    methods = set()
    for F in cases:
        n = F.shape[0]
        B, C, D = rng.standard_normal((n, 2)), rng.standard_normal((1, n)), np.zeros((1, 2))
        s = LiftedStateSpace(F, B, C, D)
        lo, hi = s.growth_bounds()
        g = s.growth()
        assert lo <= g * (1 + 1e-12) and g <= hi * (1 + 1e-12)
        a = lifted_realization(F, B, C, D)
        b = lifted_realization(F, B, C, D, exact_growth=False)
        assert a[3] == b[3]
        methods.add(a[3])
        np.testing.assert_array_equal(a[0].F, b[0].F)
        np.testing.assert_array_equal(a[0].B, b[0].B)
        for Ta, Tb in ((a[1], b[1]), (a[2], b[2])):
            assert (Ta is None) == (Tb is None)
            if Ta is not None:
                np.testing.assert_array_equal(Ta, Tb)
        if a[3] == "lifted_modal" or b[4] != a[4]:  # a bound: on the decided side
            assert (b[4] > 2.0) == (a[4] > 2.0)
    assert methods == {"lifted", "lifted_modal", "loop"}


def test_growth_and_its_bounds_share_one_set_of_powers(monkeypatch):
    """growth() and growth_bounds() read the powers of transient_powers(): given them,
    the same numbers bit for bit as computing them anew; lifted_realization computes
    them once, also when the bounds do not decide (growth near the threshold)."""
    from rotorfdi_bench.utils import lifted

    rng = np.random.default_rng(5)
    F, B, C, D = _stable_system(rng, n=6, radius=0.9)
    s = LiftedStateSpace(F, B, C, D)
    powers = s.transient_powers(levels=3, block=4)
    assert [P.shape for P in powers] == [(4, 6, 6)] * 3
    np.testing.assert_array_equal(powers[0][0], F)  # F^1 .. F^4, then (F^4)^1 .. (F^4)^4
    np.testing.assert_array_equal(powers[0][3], powers[0][2] @ F)
    np.testing.assert_array_equal(powers[1][0], powers[0][3])
    np.testing.assert_array_equal(powers[2][1], powers[1][3] @ powers[1][3])
    assert s.growth(3, 4, powers=powers) == s.growth(3, 4)
    assert s.growth_bounds(3, 4, powers=powers) == s.growth_bounds(3, 4)
    calls = []
    real = lifted.LiftedStateSpace.transient_powers
    monkeypatch.setattr(lifted.LiftedStateSpace, "transient_powers",
                        lambda self, *a: calls.append(1) or real(self, *a))
    # defective (no modal basis): a lower bound decides, and the fallback needs the growth
    J = 0.95 * np.eye(6) + np.diag(np.full(5, 1.0), 1)
    args = (J, np.ones((6, 1)), np.ones((1, 6)), np.zeros((1, 1)))
    for exact in (True, False):
        calls.clear()
        out = lifted.lifted_realization(*args, exact_growth=exact)
        assert calls == [1] and out[3] == "loop"
        assert out[4] == LiftedStateSpace(*args).growth()


def test_simulate_unchecked_is_simulate_and_owns_the_samplewise_rule():
    """simulate_unchecked (the scheduled filter's entry point) gives simulate's bits; below
    4 K samples, or with samplewise, those of the sample recursion, above them not."""
    rng = np.random.default_rng(9)
    F, B, C, D = _stable_system(rng, n=6, m=3, p=2)
    s = LiftedStateSpace(F, B, C, D, output_block=4)
    x0 = rng.standard_normal(6)
    for N in (0, 3, 15, 16, 17, 403):
        for first in (0, 1):
            U = rng.standard_normal((N, 3 - first))
            ref = s.simulate(x0, U, first_input=first)
            loop = s.simulate(x0, U, samplewise=True, first_input=first)
            out = np.full((N, 2), np.nan)
            got = s.simulate_unchecked(x0, U, False, first, out)
            assert got[0] is out
            for a, b in zip(got, ref, strict=True):
                assert a.tobytes() == b.tobytes()
            for a, b in zip(s.simulate_unchecked(x0, U, True, first), loop, strict=True):
                assert a.tobytes() == b.tobytes()
            if N < 16:
                assert ref[0].tobytes() == loop[0].tobytes()
    assert ref[0].tobytes() != loop[0].tobytes()  # 403 samples: lifted (other rounding)
    np.testing.assert_allclose(ref[0], loop[0], rtol=1e-12, atol=1e-12)
