"""Speed devices of episode generation change no values (memoised FE elements)."""

from __future__ import annotations

import numpy as np

from rotorfdi_bench.physics import fe
from rotorfdi_bench.physics.rig import paper_rig_config


def test_memoised_timoshenko_element_returns_fresh_equal_copies():
    mat = paper_rig_config(8).sections[0].material
    a = fe.timoshenko_element(0.05, 0.02, 0.0, mat)
    a[0][0, 0] += 1.0  # a caller mutating its copy must not reach the memo
    b = fe.timoshenko_element(0.05, 0.02, 0.0, mat)
    c = fe._timoshenko_element_memo.__wrapped__(0.05, 0.02, 0.0, mat)  # uncached reference
    for got, ref in zip(b, c, strict=True):
        np.testing.assert_array_equal(got, ref)
    assert b[0] is not fe.timoshenko_element(0.05, 0.02, 0.0, mat)[0]
