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


def test_memoised_mesh_and_shaft_matrices_give_the_same_model_bit_for_bit():
    from rotorfdi_bench.physics import rotor as R

    cfg = paper_rig_config(8)
    R._mesh_cached.cache_clear()
    R._shaft_matrices.cache_clear()
    cold = cfg.build()  # fills the memos
    varied = cfg.replace(discs=tuple(d.scaled(1.1) for d in cfg.discs))
    warm = varied.build()  # reuses the mesh and the shaft matrices of the family
    assert R._shaft_matrices.cache_info().hits >= 1
    R._mesh_cached.cache_clear()
    R._shaft_matrices.cache_clear()
    ref = varied.build()  # cold again: the reference
    for name in ("nodes_m", "M", "K", "G", "D", "Bq", "Cq"):
        assert np.array_equal(getattr(warm, name), getattr(ref, name)), name
    assert np.array_equal(cold.nodes_m, warm.nodes_m)
    warm.M[0, 0] += 1.0  # the model's own copy: the memo is untouched
    assert np.array_equal(varied.build().M, ref.M)


def test_modal_damping_by_column_scaling_equals_the_diagonal_product_bit_for_bit():
    from rotorfdi_bench.episodes.sampling import draw_rig_variation, varied_rig_config
    from rotorfdi_bench.episodes.scenario import get_scenario

    sc = get_scenario("paper-8sensor")
    for s in range(5):
        rotor = varied_rig_config(sc, draw_rig_variation(np.random.default_rng(s))).build()
        omega, phi = rotor.undamped_modes()
        MP = rotor.M @ phi
        ref = MP @ np.diag(2.0 * rotor.config.modal_damping_ratio * omega) @ MP.T
        assert rotor._modal_damping().tobytes() == ref.tobytes()
