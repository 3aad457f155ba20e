"""Fast scoring paths against their own allocating versions: the output buffers of
the lifted evaluations, the window sums with scratch memory, and the scratch memory kept
out of pickles.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
from rotorfdi_bench.utils.lifted import LiftedFilterBank, LiftedStateSpace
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
    for window_n in (1, 2, 3, 500, 1000):
        k = ext.size - (window_n - 1)
        ref = dyadic_window_sums(ext, window_n, k)
        scratch = np.full(2 * ext.size + 7, np.nan)
        got = dyadic_window_sums(ext, window_n, k, scratch=scratch)
        np.testing.assert_array_equal(got, ref)
        assert not np.shares_memory(got, scratch)  # the result is always a new array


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
