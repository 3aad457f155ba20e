"""The table-based cosine and sine (:mod:`rotorfdi_bench.utils.trig`) against numpy's
float64 and extended-precision (numpy.longdouble) cos and sin."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.utils.trig import MAX_EXACT_ANGLE_RAD, cos_sin


@pytest.mark.parametrize("scale", [1.0, 7.0, 1e3, 1e5, MAX_EXACT_ANGLE_RAD])
def test_cos_sin_equals_extended_precision_to_one_ulp(scale):
    rng = np.random.default_rng(int(np.log2(scale)) + 1)
    x = rng.uniform(-scale, scale, 20000)
    # table points, half-way points and the reduction's edges
    x[:8] = np.array([0.0, np.pi / 1024, -np.pi / 1024, np.pi / 512, np.pi, -np.pi, 2 * np.pi,
                      -0.0]) * min(scale, 1.0)
    c, s = cos_sin(x)
    xl = x.astype(np.longdouble)
    # independent reference: the platform's extended-precision cos/sin (x87 on x86_64);
    # bound: one ulp of 1 (numpy's own float64 cos/sin are within half of it)
    assert float(np.max(np.abs(c - np.cos(xl)))) <= 2.3e-16
    assert float(np.max(np.abs(s - np.sin(xl)))) <= 2.3e-16
    assert np.max(np.abs(c - np.cos(x))) <= 2.3e-16
    assert np.max(np.abs(s - np.sin(x))) <= 2.3e-16


def test_cos_sin_is_blockwise_exact_and_falls_back_for_large_or_bad_angles():
    x = np.linspace(-50.0, 400.0, 1001)
    c, s = cos_sin(x)
    c2, s2 = cos_sin(x[337:])  # every sample from its own angle: no recurrence
    np.testing.assert_array_equal(c[337:], c2)
    np.testing.assert_array_equal(s[337:], s2)
    big = np.array([1.0, 4.0 * MAX_EXACT_ANGLE_RAD, np.nan])
    cb, sb = cos_sin(big)
    np.testing.assert_array_equal(cb, np.cos(big))
    np.testing.assert_array_equal(sb, np.sin(big))
    assert cos_sin(np.empty(0))[0].shape == (0,)
    with pytest.raises(ValueError, match="angle_rad must be 1-D"):
        cos_sin(np.zeros((2, 2)))
