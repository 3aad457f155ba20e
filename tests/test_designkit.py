"""DesignKit: the designer's knowledge without the truth."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.episodes import assembly as A
from rotorfdi_bench.episodes import sampling as R
from rotorfdi_bench.episodes import scenario as S
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.statespace import modal_state_space


@pytest.fixture(scope="module")
def kit():
    return DesignKit("quick")


def _assert_equal_to_rounding(actual, desired):
    """Entry by entry to 1e-7 relative, and to 1e-15 of the matrix's largest entry.

    The off-diagonal entries of the modal stiffness block of A0 (phi^T K phi, exactly
    diagonal in exact arithmetic) are rounding noise, about 1e-15 against diagonal entries
    up to 1.6e6; their last bits depend on the BLAS thread count in effect when the model
    was built (measured: 2.2e-15 apart between 1 and 2 OpenBLAS threads, relative 0.6-1.2
    of themselves). The design kits' shared nominal model is built once per process, by
    whichever test asks first, possibly inside a single-threaded fit, so a purely relative
    comparison of those entries made this test depend on the test order (pytest-xdist).
    """
    desired = np.asarray(desired)
    scale = np.abs(desired).max()
    np.testing.assert_allclose(actual, desired, rtol=1e-7, atol=1e-15 * scale)


def test_models(kit):
    nominal = kit.nominal_model()
    ref = modal_state_space(paper_rig(4), 8)
    assert nominal.n_states == 16
    _assert_equal_to_rounding(nominal.A0, ref.A0)
    np.testing.assert_allclose(nominal.Ag, ref.Ag)
    np.testing.assert_allclose(kit.fault_input("left"), ref.disc_fault_input("left"))
    A, B, C = kit.identified_model(300.0)
    _assert_equal_to_rounding(A, ref.A0 + 300.0 * ref.Ag)
    np.testing.assert_allclose(B, ref.B)
    np.testing.assert_allclose(C, ref.C)
    A0, _, _ = kit.zero_speed_model()
    _assert_equal_to_rounding(A0, ref.A0)
    with pytest.raises(ValueError, match="omega_rad_s"):
        kit.identified_model(-1.0)


def test_attributes(kit):
    sc = S.get_scenario("quick")
    assert kit.n_sensors == 4 and kit.sensor_names == ("s1", "s2", "s3", "s4")
    assert kit.sample_rate_hz == 10_000.0
    assert kit.speed_range_rad_s == (sc.speed_min_rad_s, sc.speed_max_rad_s)
    assert kit.speed_max_rad_s == sc.speed_max_rad_s
    assert kit.noise_std_m == sc.noise_std_m and kit.lowpass_hz == 0.0


def test_fault_free_recording(kit):
    rec = kit.fault_free_recording(295.0, duration_s=0.2, seed=3)
    assert rec.n_samples == 2000 and rec.n_sensors == 4
    np.testing.assert_array_equal(rec.speed_rad_s, 295.0)
    assert rec.truth.fault_type == "none" and not rec.truth.fault_active.any()
    again = kit.fault_free_recording(295.0, duration_s=0.2, seed=3)
    np.testing.assert_array_equal(rec.y, again.y)
    other = kit.fault_free_recording(295.0, duration_s=0.2, seed=4)
    assert not np.array_equal(rec.y, other.y)
    with pytest.raises(ValueError, match="duration_s"):
        kit.fault_free_recording(295.0, duration_s=0.0)


def test_calibration_episodes_disjoint_from_test_seeds(kit):
    cal = kit.calibration_episodes(3, seed=0)
    assert len(cal) == 3 and all(r.truth.fault_type == "none" for r in cal)
    assert all(r.n_samples == S.get_scenario("quick").n_samples for r in cal)
    again = kit.calibration_episodes(3, seed=0)
    for a, b in zip(cal, again, strict=True):
        np.testing.assert_array_equal(a.y, b.y)
    # the calibration streams are not any test episode's streams
    tests = A.make_episodes("quick", range(0, 5), overrides={"fault_type": "none"})
    for c in cal:
        for t in tests:  # (quick runs at one fixed speed: the noise and rig draws differ)
            assert not np.array_equal(c.y, t.y)
            assert not np.array_equal(c.y[:, 0] - c.y[0, 0], t.y[:, 0] - t.y[0, 0])
    root = R.episode_seed_sequence(0, R.BRANCH_CALIBRATION, 0)
    assert root.spawn_key != R.episode_seed_sequence(0).spawn_key
    assert kit.calibration_episodes(0) == []
    with pytest.raises(ValueError, match="n must be"):
        kit.calibration_episodes(-1)


def test_same_rig_as_test_episodes():
    sc = S.get_scenario("quick").replace(
        noise_std_m=0.0,
        variation_bearing_stiffness=0.0,
        variation_disc_mass=0.0,
        variation_damping=0.0,
    )
    kit = DesignKit(sc)
    rec = kit.fault_free_recording(300.0, duration_s=0.3)
    test = A.make_episode(
        sc.replace(speed_min_rad_s=300.0, speed_max_rad_s=300.0),
        123,
        overrides={"fault_type": "none"},
    )
    X = np.column_stack([np.cos(rec.angle_rad), np.sin(rec.angle_rad)])
    Xt = np.column_stack([np.cos(test.angle_rad), np.sin(test.angle_rad)])
    c1 = np.linalg.lstsq(X, rec.y, rcond=None)[0]
    c2 = np.linalg.lstsq(Xt, test.y, rcond=None)[0]
    # same unbalance layout -> same synchronous response coefficients (relative to the angle)
    np.testing.assert_allclose(c1, c2, rtol=1e-6, atol=1e-12)


def test_kit_hands_out_copies(kit):
    a = kit.calibration_episodes(2, seed=5)
    for arr in (a[0].y, a[0].speed_rad_s, a[0].angle_rad, a[0].u, a[0].truth.fault_active):
        with pytest.raises(ValueError, match="read-only"):
            arr[...] = 0.0  # shared with every later caller: writing fails, never corrupts
    a[0].meta["seed"] = "changed"
    a[0].truth.params["x"] = 1
    a[0].y = np.zeros_like(a[0].y)
    b = kit.calibration_episodes(2, seed=5)
    assert np.abs(b[0].y).max() > 0 and b[0].meta["seed"] != "changed"
    assert "x" not in b[0].truth.params and b[0] is not a[0]
    rec = kit.fault_free_recording(300.0)
    rec.meta["design_omega_rad_s"] = -1.0
    assert kit.fault_free_recording(300.0).meta["design_omega_rad_s"] == 300.0
    # prefix property: episode i depends on (seed, i) only
    np.testing.assert_array_equal(kit.calibration_episodes(1, seed=5)[0].y, b[0].y)


def test_shared_model_arrays_are_read_only():
    """Kits of one rig share the nominal model: writing into it must fail, not corrupt others."""
    a, b = DesignKit("quick"), DesignKit("quick")
    m = a.nominal_model()
    assert m is b.nominal_model()  # one cached model
    before = m.A0.copy()
    arrays = {"A0": m.A0, "Ag": m.Ag, "B": m.B, "C": m.C, "force_map": m.force_map,
              "position_basis": m.position_basis, "rotor.M": m.rotor.M, "rotor.K": m.rotor.K,
              "rotor.Cq": m.rotor.Cq, "modes": m.rotor.undamped_modes()[1]}
    for name, arr in arrays.items():
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            arr[(0,) * arr.ndim] = 1.0
    np.testing.assert_array_equal(b.nominal_model().A0, before)
    # what the kit hands out for modification is a fresh, writeable array
    A, B, C = a.identified_model(100.0)
    F = a.fault_input("left")
    for arr in (A, B, C, F):
        assert arr.flags.writeable
    A[0, 0] = B[0, 0] = C[0, 0] = F[0, 0] = 123.0
    np.testing.assert_array_equal(b.nominal_model().A0, before)
    assert b.identified_model(100.0)[1][0, 0] != 123.0


def test_cached_truth_models_are_read_only():
    from rotorfdi_bench.episodes.assembly import truth_state_space

    sc = S.get_scenario("quick")
    model = truth_state_space(sc.nominal_config(), sc.truth_model)
    assert model is truth_state_space(sc.nominal_config(), sc.truth_model)
    with pytest.raises(ValueError, match="read-only"):
        model.A0[0, 0] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        model.rotor.K[0, 0] = 0.0
