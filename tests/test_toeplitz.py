"""The lifted recursion's block Toeplitz product without its zero blocks
(:mod:`rotorfdi_bench.utils.toeplitz`): the bytes of the whole product, or the whole
product itself where a probe says the BLAS would round differently."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.utils import toeplitz
from rotorfdi_bench.utils.lifted import LiftedStateSpace
from rotorfdi_bench.utils.toeplitz import grouping_rows, toeplitz_groups, toeplitz_product


def _lower_toeplitz(rng, K, m, p):
    TT = rng.standard_normal((K * m, K * p))
    for j in range(K):
        TT[j * m : (j + 1) * m, : j * p] = 0.0
    return TT


@pytest.mark.parametrize(("K", "m", "p"), [(4, 8, 8), (4, 10, 8), (4, 2, 8), (2, 8, 8),
                                           (5, 3, 2), (3, 10, 8)])
def test_grouped_product_has_the_bytes_of_the_whole_product(K, m, p):
    """Row counts the probe did not see (41-100, odd large ones), zero rows and strided
    inputs included: the grouped product (where the probe allows it) is the whole one."""
    rng = np.random.default_rng(K * 100 + m * 10 + p)
    TT = _lower_toeplitz(rng, K, m, p)
    groups = toeplitz_groups(TT, K, m, p)
    assert groups is not None
    for nf in [*range(1, 101, 3), 999, 3001, 7777]:
        wide = rng.standard_normal((nf, K * m + 3))
        wide[::5] = 0.0
        Ub = wide[:, : K * m]  # a strided view, as the oracle's inputs may be
        out = np.full((nf, K * p), np.nan)
        toeplitz_product(Ub, TT, groups, K, out)
        assert out.tobytes() == (Ub @ TT).tobytes(), nf


def test_the_grouping_is_used_for_the_detectors_shapes_and_leaves_out_zero_rows():
    """On this BLAS with one thread (the runner's setting, tests/conftest.py) the shapes of
    the built-in detectors (8 sensors, with and without a control input) are grouped:
    the first half of the outputs from at most the rows it needs rounded up to 8."""
    for m in (8, 10):
        rows = grouping_rows(4, m, 8)
        assert rows is not None, m
        assert 2 * m <= rows[0] <= -(-2 * m // 8) * 8 + 8 and rows[0] < 4 * m
        assert rows[1] == 4 * m


def test_no_grouping_without_the_zero_blocks_or_for_one_output_per_block():
    rng = np.random.default_rng(0)
    TT = _lower_toeplitz(rng, 4, 8, 8)
    TT[31, 0] = 1e-300  # a term the first half of the outputs would leave out
    assert toeplitz_groups(TT, 4, 8, 8) is None
    assert toeplitz_groups(rng.standard_normal((8, 8)), 1, 8, 8) is None
    Ub = rng.standard_normal((50, 32))
    out = np.empty((50, 32))
    toeplitz_product(Ub, TT, None, 4, out)
    assert out.tobytes() == (Ub @ TT).tobytes()


def test_a_failing_probe_gives_the_whole_product(monkeypatch):
    """Where the BLAS would round a shortened product differently (simulated), the whole
    product is computed; the decision is per shape and BLAS thread counts."""
    monkeypatch.setattr(toeplitz, "_PLANS", {})
    monkeypatch.setattr(toeplitz, "_exact", lambda *a: False)
    assert grouping_rows(4, 8, 8) is None
    calls = []
    real = np.matmul
    monkeypatch.setattr(toeplitz.np, "matmul", lambda *a, **k: calls.append(a) or real(*a, **k))
    rng = np.random.default_rng(1)
    TT = _lower_toeplitz(rng, 4, 8, 8)
    Ub = rng.standard_normal((40, 32))
    out = np.empty((40, 32))
    toeplitz_product(Ub, TT, toeplitz_groups(TT, 4, 8, 8), 4, out)
    assert len(calls) == 1 and calls[0][1] is TT
    assert out.tobytes() == (Ub @ TT).tobytes()


def test_the_probe_is_repeated_for_other_blas_thread_counts(monkeypatch):
    monkeypatch.setattr(toeplitz, "_PLANS", {})
    monkeypatch.setattr(toeplitz, "blas_thread_counts", lambda: (1,))
    one = grouping_rows(4, 8, 8)
    monkeypatch.setattr(toeplitz, "blas_thread_counts", lambda: (7,))
    monkeypatch.setattr(toeplitz, "_exact", lambda *a: False)
    assert grouping_rows(4, 8, 8) is None
    assert set(toeplitz._PLANS) == {(4, 8, 8, (1,)), (4, 8, 8, (7,))}
    assert toeplitz._PLANS[(4, 8, 8, (1,))] == one


def test_blas_thread_counts_are_read_from_the_loaded_blas():
    counts = toeplitz.blas_thread_counts()
    assert isinstance(counts, tuple) and all(c is None or c >= 1 for c in counts)


@pytest.mark.parametrize("N", [64, 1001, 10000])
def test_simulate_with_and_without_the_grouping_gives_the_same_bytes(monkeypatch, N):
    rng = np.random.default_rng(N)
    F = rng.standard_normal((16, 16))
    F *= 0.95 / np.max(np.abs(np.linalg.eigvals(F)))
    sys_ = LiftedStateSpace(F, rng.standard_normal((16, 10)), rng.standard_normal((8, 16)),
                            rng.standard_normal((8, 10)))
    x0, U = rng.standard_normal(16), rng.standard_normal((N, 8))
    Y, x = sys_.simulate(x0, U, first_input=2)
    assert sys_._block_matrices(2)["TTg"] is not None
    monkeypatch.setattr(toeplitz, "grouping_rows", lambda *a: None)
    Y0, x_0 = sys_.simulate(x0, U, first_input=2)
    assert Y.tobytes() == Y0.tobytes() and x.tobytes() == x_0.tobytes()
