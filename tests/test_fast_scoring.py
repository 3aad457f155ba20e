"""Fast scoring paths against their own allocating versions: the output buffers of
the lifted evaluations, the window sums with scratch memory, and the scratch memory kept
out of pickles.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
from rotorfdi_bench.utils.lifted import LiftedStateSpace
from rotorfdi_bench.utils.lifted_bank import LiftedFilterBank
from rotorfdi_bench.utils.scratch import divide_by_row
from rotorfdi_bench.utils.windows import dyadic_window_sums


@pytest.mark.parametrize("N", [5, 100, 1001])
def test_lifted_simulate_into_out_equals_a_fresh_result(N):
    rng = np.random.default_rng(N)
    F = rng.standard_normal((6, 6))
    F *= 0.9 / np.max(np.abs(np.linalg.eigvals(F)))
    sys_ = LiftedStateSpace(F, rng.standard_normal((6, 3)), rng.standard_normal((2, 6)),
                            rng.standard_normal((2, 3)))
    U, x0 = rng.standard_normal((N, 3)), rng.standard_normal(6)
    Y, x = sys_.simulate(x0, U)
    big = np.full((N + 3, 2), np.nan)
    Yo, xo = sys_.simulate(x0, U, out=big[1 : N + 1])
    assert np.shares_memory(Yo, big)
    np.testing.assert_array_equal(big[1 : N + 1], Y)
    np.testing.assert_array_equal(xo, x)
    assert np.isnan(big[0]).all() and np.isnan(big[N + 1 :]).all()
    with pytest.raises(ValueError, match="out must be a C-contiguous"):
        sys_.simulate(x0, U, out=np.empty((N, 3)))


def test_filter_bank_into_out_equals_a_fresh_result():
    rng = np.random.default_rng(3)
    bank = LiftedFilterBank(np.array([[0.9, 0.1], [-0.1, 0.9]]), [1.0, 0.0], [0.5, 0.2], 0.1)
    U, x0 = rng.standard_normal((4, 333)), rng.standard_normal((4, 2))
    Y, x = bank.process(U, x0)
    out = np.empty((4, 333))
    Yo, xo = bank.process(U, x0, out=out)
    assert Yo is out
    np.testing.assert_array_equal(out, Y)
    np.testing.assert_array_equal(xo, x)
    with pytest.raises(ValueError, match="out must be a C-contiguous"):
        bank.process(U, x0, out=np.empty((333, 4)).T)


def test_window_sums_with_scratch_equal_the_allocating_version():
    rng = np.random.default_rng(5)
    ext = rng.random(1300)
    for window_n in (1, 2, 3, 4, 5, 7, 8, 500, 512, 1000, 1023):
        k = ext.size - (window_n - 1)
        ref = dyadic_window_sums(ext, window_n, k)
        scratch = np.full(3 * ext.size + 7, np.nan)
        got = dyadic_window_sums(ext, window_n, k, scratch=scratch)
        np.testing.assert_array_equal(got, ref)
        assert not np.shares_memory(got, scratch)  # the result is always a new array


def _window_sums_copying_the_first_piece(ext, window_n, k):
    """The dyadic window sums as computed before (the first piece copied, then added to)."""
    sums, level, offset, j = None, ext, 0, 0
    while True:
        if (window_n >> j) & 1:
            piece = level[offset : offset + k]
            sums = piece.copy() if sums is None else np.add(sums, piece, out=sums)
            offset += 1 << j
        if (window_n >> (j + 1)) == 0:
            return sums
        span = 1 << j
        level = level[:-span] + level[span:]
        j += 1


@pytest.mark.parametrize("window_n", [2, 3, 4, 5, 6, 7, 8, 9, 31, 64, 100, 500, 511, 1000])
def test_window_sums_have_the_bits_of_the_copying_form(window_n):
    """The first piece is not copied any more: the same additions, the same bits, and the
    scratch buffers never overwrite the kept piece before it is used."""
    rng = np.random.default_rng(window_n)
    ext = rng.random(2100) ** 3
    for k in (1, 7, ext.size - (window_n - 1)):
        e = ext[-(k + window_n - 1):]
        ref = _window_sums_copying_the_first_piece(e, window_n, k)
        got = dyadic_window_sums(e, window_n, k, scratch=np.full(3 * e.size, np.nan))
        assert got.tobytes() == ref.tobytes()


def test_evaluator_scratch_is_not_pickled_and_results_are_new_arrays():
    rng = np.random.default_rng(7)
    ev = ResidualEvaluator(normalisation="global", window_s=0.01)
    ev.fit([rng.standard_normal((2000, 3)) for _ in range(2)], 1000.0)
    r = rng.standard_normal((1500, 3))
    s1, _ = ev.process(r)
    ev.reset()
    s2, _ = ev.process(r)
    assert not np.shares_memory(s1, s2)
    np.testing.assert_array_equal(s1, s2)
    assert ev.__dict__["_scratch"]._buf is not None
    clone = pickle.loads(pickle.dumps(ev))
    assert clone.__dict__["_scratch"]._buf is None  # scratch memory is not pickled
    clone.reset()
    np.testing.assert_array_equal(clone.process(r)[0], s1)


@pytest.mark.parametrize("N", [1, 63, 64, 65, 1000])
def test_divide_by_row_equals_the_broadcast_division_bit_for_bit(N):
    rng = np.random.default_rng(N)
    a = rng.standard_normal((N, 8))
    row = rng.random(8) + 0.1
    ref = a / row
    got = divide_by_row(a, row)
    assert got is a
    np.testing.assert_array_equal(a, ref)
    b = rng.standard_normal((N, 16))[:, ::2]  # not contiguous: the plain division
    ref_b = b / row
    np.testing.assert_array_equal(divide_by_row(b, row), ref_b)


@pytest.mark.parametrize("N", [7, 16, 33, 64, 65, 127, 1003, 4099])
def test_lifted_simulate_with_work_memory_equals_dlsim_and_the_allocating_version(N):
    """The block-start recursion in reused work memory (``work``): against
    scipy.signal.dlsim (an independent reference) and against the same call without work
    memory (the same bits); reusing the memory for a second, different call does not
    change the first call's results (outputs and final state are not views of it)."""
    from scipy.signal import dlsim

    from rotorfdi_bench.utils.scratch import ScratchBuffer

    rng = np.random.default_rng(N)
    n, m, p = 10, 4, 3
    F = rng.standard_normal((n, n))
    F *= 0.98 / np.max(np.abs(np.linalg.eigvals(F)))
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    sys_ = LiftedStateSpace(F, B, C, D)
    U, x0 = rng.standard_normal((N, m)), rng.standard_normal(n)
    work = ScratchBuffer()
    Y, x = sys_.simulate(x0, U, work=work)
    _, Y_ref, X_ref = dlsim((F, B, C, D, 1.0), U, x0=x0)
    x_ref = F @ X_ref[-1] + B @ U[-1]
    assert np.max(np.abs(Y - Y_ref)) <= 1e-12 * np.max(np.abs(Y_ref))
    assert np.max(np.abs(x - x_ref)) <= 1e-12 * np.max(np.abs(x_ref))
    Y_alloc, x_alloc = sys_.simulate(x0, U)
    np.testing.assert_array_equal(Y, Y_alloc)
    np.testing.assert_array_equal(x, x_alloc)
    Y_keep, x_keep = Y.copy(), x.copy()
    sys_.simulate(-x0, U[::-1].copy(), work=work)  # the work memory used again
    np.testing.assert_array_equal(Y, Y_keep)
    np.testing.assert_array_equal(x, x_keep)
    # with leading inputs absent (first_input), as the detectors call it
    Y2, x2 = sys_.simulate(x0, U[:, 1:], first_input=1, work=work)
    U0 = U.copy()
    U0[:, 0] = 0.0
    _, Y2_ref, X2_ref = dlsim((F, B, C, D, 1.0), U0, x0=x0)
    assert np.max(np.abs(Y2 - Y2_ref)) <= 1e-12 * np.max(np.abs(Y2_ref))


def test_oracle_inputs_in_work_memory_give_new_residuals_equal_to_dlsim():
    """The oracle writes its generator inputs v = [y, w] into reused memory: two scores
    return separate residual arrays with the same values, and the residual equals dlsim
    of the recording's tabulated discrete system (the speed is constant)."""
    from scipy.signal import dlsim

    from rotorfdi_bench.detectors import get_detector
    from rotorfdi_bench.episodes.designkit import DesignKit

    kit = DesignKit("quick")
    det = get_detector("oracle").set_params(evaluator__n_calibration=2).fit(kit)
    lo, hi = kit.speed_range_rad_s
    rec = kit.fault_free_recording(0.5 * (lo + hi), duration_s=0.2, seed=3).without_truth()
    a = det.score(rec)
    b = det.score(rec)
    assert not np.shares_memory(a.residuals, b.residuals)
    np.testing.assert_array_equal(a.residuals, b.residuals)
    # the unscaled residual against dlsim of the standard form of the triangle hold
    det._generator_reset()
    raw = det._raw_residual(rec.frame(0, rec.n_samples))
    f = det.filter_
    om = rec.speed_rad_s
    i = int(np.clip(np.rint(om[0] / det.speed_step_rad_s), 0, len(f.Phi) - 1))
    assert np.all(om == om[0])
    Phi, Ga, Gb = f.Phi[i], f.Ga[i], f.Gb[i]
    w = (om**2)[:, None] * np.column_stack([np.cos(rec.angle_rad), np.sin(rec.angle_rad)])
    v = np.hstack([np.zeros((rec.n_samples, det.n_inputs_)), rec.y, w])
    det._generator_reset()
    det._raw_residual(rec.frame(0, 1))  # the first sample gives the modelled start state
    x_first = f._x
    system = (Phi, Phi @ Gb + Ga, f.C, f.D + f.C @ Gb, 1.0 / rec.sample_rate_hz)
    _, ref, _ = dlsim(system, v, x0=x_first - Gb @ v[0])
    # 2e-12 measured (w from numpy's cos/sin here, from the exact table in the oracle)
    assert np.max(np.abs(raw - ref)) <= 1e-11 * np.max(np.abs(ref))


def test_copy_rows_copies_the_same_bytes_for_any_row_layout():
    from rotorfdi_bench.utils.scratch import copy_rows

    rng = np.random.default_rng(11)
    src = rng.standard_normal((50, 8))
    src[3, 2] = np.nan
    src[4, 1] = -0.0
    dst = np.full((50, 10), 7.0)
    copy_rows(dst[:, 1:9], src)  # strided rows of 8 contiguous doubles
    assert dst[:, 1:9].tobytes() == src.tobytes()
    assert (dst[:, 0] == 7.0).all() and (dst[:, 9] == 7.0).all()
    H = rng.standard_normal((4, 6, 16))
    X = np.empty((6, 4, 16))
    copy_rows(X, H.transpose(1, 0, 2))  # a transposition of rows
    assert np.array_equal(X, H.transpose(1, 0, 2))
    cols = np.empty((5, 3))
    copy_rows(cols.T, rng.standard_normal((3, 5)))  # last axis not contiguous: the fallback
    odd = rng.standard_normal((9, 4))[:, ::2]
    out = np.empty((9, 2))
    copy_rows(out, odd)
    np.testing.assert_array_equal(out, odd)


def test_is_constant():
    from rotorfdi_bench.utils.interp import is_constant

    assert is_constant(np.full(5, 3.0)) and is_constant(np.array([1.0]))
    assert not is_constant(np.empty(0))
    assert not is_constant(np.array([1.0, 2.0, 1.0]))
    assert not is_constant(np.array([np.nan, np.nan]))
    assert not is_constant(np.array([1.0, np.nan, 1.0]))


def test_scheduled_filter_with_one_index_equals_the_index_array_bit_for_bit():
    from rotorfdi_bench.detectors.lti import foh_discretize
    from rotorfdi_bench.detectors.scheduled import ScheduledDiscreteFilter

    rng = np.random.default_rng(2)
    n, m, p = 6, 4, 3
    mats = []
    for om in (0.0, 50.0, 100.0):
        A = rng.standard_normal((n, n)) - 3.0 * np.eye(n) + om * 0.01 * np.eye(n)
        mats.append(foh_discretize(A, rng.standard_normal((n, m)), 1e-3))
    Phi, Ga, Gb = (np.array(M) for M in zip(*mats, strict=True))
    C, D = rng.standard_normal((p, n)), rng.standard_normal((p, m))
    v = rng.standard_normal((700, m))
    x0 = rng.standard_normal(n)
    for first in (0, 1):
        a = ScheduledDiscreteFilter(Phi, Ga, Gb, C, D)
        b = ScheduledDiscreteFilter(Phi, Ga, Gb, C, D)
        for lo, hi in ((0, 333), (333, 334), (334, 700)):  # streamed, as a detector does
            ra = a.process(v[lo:hi, first:], np.full(hi - lo, 1), x0, first_input=first)
            rb = b.process(v[lo:hi, first:], 1, x0, first_input=first)
            np.testing.assert_array_equal(ra, rb)
    with pytest.raises(ValueError, match="idx must lie in"):
        ScheduledDiscreteFilter(Phi, Ga, Gb, C, D).process(v[:5], 3)


def test_oracle_periodic_start_state_kept_for_the_speed_equals_a_fresh_solve():
    from rotorfdi_bench.detectors import get_detector
    from rotorfdi_bench.episodes.designkit import DesignKit

    det = get_detector("oracle").set_params(evaluator__n_calibration=2).fit(DesignKit("quick"))

    def fresh(om, phi):
        n = det.n_states_
        X = np.linalg.solve(1j * om * np.eye(n) - (det.A0_ + om * det.Ag_),
                            det.E_u_ @ np.array([1.0, -1.0j])) * om**2
        return (X * np.exp(1j * phi)).real

    for om, phi in ((300.0, 0.1), (300.0, 2.0), (410.5, 0.3), (300.0, -1.0)):
        np.testing.assert_array_equal(det._periodic_state(om, phi), fresh(om, phi))


def test_filter_bank_is_still_found_under_its_old_module():
    """Pickles of fitted detectors (the runner's resumable run directories) name
    rotorfdi_bench.utils.lifted.LiftedFilterBank."""
    from rotorfdi_bench.utils import lifted
    from rotorfdi_bench.utils.lifted_bank import LiftedFilterBank as bank

    assert lifted.LiftedFilterBank is bank
    with pytest.raises(AttributeError):
        lifted.NoSuchThing  # noqa: B018


def test_scheduled_filter_short_runs_equal_the_simulate_calls_bit_for_bit():
    """Runs shorter than the lifting (a run-up) go to the sample recursion directly: the
    bits of the per-run simulate() calls written out here."""
    from rotorfdi_bench.detectors.lti import foh_discretize
    from rotorfdi_bench.detectors.scheduled import ScheduledDiscreteFilter

    rng = np.random.default_rng(4)
    n, m, p = 6, 4, 3
    mats = [foh_discretize(rng.standard_normal((n, n)) - 4.0 * np.eye(n),
                           rng.standard_normal((n, m)), 1e-3) for _ in range(4)]
    Phi, Ga, Gb = (np.array(M) for M in zip(*mats, strict=True))
    C, D = rng.standard_normal((p, n)), rng.standard_normal((p, m))
    k = 300
    idx = np.repeat(rng.integers(0, 4, 40), rng.integers(1, 30, 40))[:k]
    v, x0 = rng.standard_normal((k, m)), rng.standard_normal(n)
    filt = ScheduledDiscreteFilter(Phi, Ga, Gb, C, D)
    got = filt.process(v, idx, x0)
    ref = np.empty((k, p))
    x = x0
    bounds = np.concatenate([[0], np.flatnonzero(idx[1 : k - 1] != idx[: k - 2]) + 1, [k - 1]])
    for p0, p1 in zip(bounds[:-1], bounds[1:], strict=True):
        if p1 == p0:
            continue
        system, T, T_inv, loop = filt._entry(int(idx[p0]))
        z = x - Gb[idx[p0]] @ v[p0]
        z = z if T_inv is None else T_inv @ z
        _, z = system.simulate(z, v[p0:p1], samplewise=loop, out=ref[p0:p1])
        z = z if T is None else T @ z
        x = z + Gb[idx[p0]] @ v[p1]
    ref[k - 1] = C @ x + D @ v[k - 1]
    np.testing.assert_array_equal(got, ref)
    assert (np.diff(bounds) < 16).any() and (np.diff(bounds) >= 16).any()  # both paths


def test_constant_speed_row_is_one_interpolation_kept_for_the_next_block():
    """interp_row_cached (the evaluator's, the oracle's and the signal detector's row at
    a constant speed): the bits of interp_columns at that point, the same object while
    point, grid and table stay, a new row when one of them changes."""
    from types import SimpleNamespace

    from rotorfdi_bench.utils.interp import interp_columns, interp_row_cached

    rng = np.random.default_rng(2)
    xp, table = np.array([0.0, 100.0, 250.0, 900.0]), rng.standard_normal((4, 6))
    owner = SimpleNamespace()
    row = interp_row_cached(owner, "_row", np.float64(321.5), xp, table)
    assert row.tobytes() == interp_columns([321.5], xp, table)[0].tobytes()
    assert interp_row_cached(owner, "_row", 321.5, xp, table) is row
    for x, grid, tab in ((321.0, xp, table), (321.5, xp.copy(), table),
                         (321.5, xp, table.copy())):
        new = interp_row_cached(owner, "_row", x, grid, tab)
        assert new is not row and new.tobytes() == interp_columns([x], grid, tab)[0].tobytes()


def test_kept_value_is_reused_for_the_same_key_only():
    """utils.scratch.kept (the detectors' per-speed and per-fit caches): the same object
    for the same objects and an equal float; computed anew for another object, another
    float, a NaN or a key of another length."""
    from types import SimpleNamespace

    from rotorfdi_bench.utils.scratch import kept

    owner, a, b = SimpleNamespace(), np.ones(3), np.ones(3)
    calls = []

    def compute():
        calls.append(1)
        return np.zeros(2)

    v = kept(owner, "_v", (a, 2.5), compute)
    assert kept(owner, "_v", (a, 2.5), compute) is v and len(calls) == 1
    for key in ((b, 2.5), (a, 2.0), (a,), (a, float("nan")), (a, float("nan"))):
        assert kept(owner, "_v", key, compute) is not v
    assert len(calls) == 6  # one per key above: a NaN matches not even itself


def test_signal_tables_stack_the_reference_once_and_equal_a_fresh_interpolation():
    from rotorfdi_bench.detectors.signal import SignalDetector
    from rotorfdi_bench.utils.interp import interp_columns

    rng = np.random.default_rng(3)
    det = SignalDetector()
    det.reference_speeds_rad_s_ = np.array([100.0, 300.0, 600.0])
    det.reference_phasors_ = rng.standard_normal((3, 4)) + 1j * rng.standard_normal((3, 4))
    det.reference_spread_ = rng.uniform(1.0, 2.0, (3, 4))
    det._generator_reset()

    def fresh(om):
        ref = det.reference_phasors_
        return interp_columns(om, det.reference_speeds_rad_s_,
                              np.hstack([ref.real, ref.imag, det.reference_spread_]))

    varying, constant = np.linspace(150.0, 500.0, 7), np.full(9, 222.0)
    assert det._tables(varying).tobytes() == fresh(varying).tobytes()
    stacked = det._table[1]
    got = det._tables(constant)
    assert got.strides[0] == 0 and np.array_equal(got, fresh(constant))
    assert det._tables(constant[:3]).base is got.base and det._table[1] is stacked
    det.reference_phasors_ = det.reference_phasors_ * 2.0  # a refit: new arrays
    assert np.array_equal(det._tables(constant), fresh(constant))
    assert det._table[1] is not stacked
