"""Fast truth models of the varied rig (episodes/perturbed.py) against the exact ones."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.episodes.assembly import build_episode_spec, make_episodes, truth_state_space
from rotorfdi_bench.episodes.perturbed import (
    VariedRotorModel,
    fast_truth_state_space,
    fast_truth_supported,
)
from rotorfdi_bench.episodes.sampling import (
    draw_rig_variation,
    episode_seed_sequence,
    varied_rig_config,
)
from rotorfdi_bench.episodes.scenario import Scenario, get_scenario

#: variation draws: random ones and the clipping corners (+-3 sigma)
DRAWS = [draw_rig_variation(np.random.default_rng(s)) for s in range(4)] + [
    np.array([3.0, -3.0, 3.0, -3.0, 3.0]),
    np.array([-3.0, 3.0, -3.0, 3.0, -3.0]),
]


def _rel(a, b) -> float:
    """Largest difference relative to the largest entry of b (absolute if b is zero)."""
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("name", ["paper-8sensor", "quick"])
def test_fast_model_matches_the_exact_model(name):
    sc = get_scenario(name)
    assert fast_truth_supported(sc)
    for e in DRAWS:
        cfg = varied_rig_config(sc, e)
        exact = truth_state_space(cfg, sc.truth_model)
        fast = fast_truth_state_space(sc, e)
        # 4e-9 is the exact eigh's own error on the lowest mode of these matrices
        for attr in ("A0", "Ag", "B", "C", "force_map", "position_basis"):
            assert _rel(getattr(fast, attr), getattr(exact, attr)) < 1e-8, attr
        assert fast.rotor.config == cfg  # built lazily, the same config
        assert fast.sensor_names == exact.sensor_names
        with pytest.raises(ValueError, match="read-only"):
            fast.A0[0, 0] = 1.0


def test_fast_modes_are_eigenpairs_of_the_varied_rig():
    """Independent of the exact solver: K phi = omega^2 M phi, Phi^T M Phi = I."""
    sc = get_scenario("paper-8sensor")
    e = DRAWS[4]
    cfg = varied_rig_config(sc, e)
    rotor = cfg.build()

    def residual(phi):  # per-mode ||K phi - w2 M phi|| / ||K phi||
        w2 = np.diag(phi.T @ rotor.K @ phi)
        R = rotor.K @ phi - rotor.M @ phi * w2
        return np.max(np.linalg.norm(R, axis=0) / np.linalg.norm(rotor.K @ phi, axis=0)), w2

    fast = fast_truth_state_space(sc, e)
    phi = fast.position_basis
    k = phi.shape[1]
    res_fast, w2 = residual(phi)
    res_exact, _ = residual(truth_state_space(cfg, sc.truth_model).position_basis)
    # measured 1.8e-9 (fast) and 8.4e-9 (LAPACK's generalised eigh on the full planes)
    assert res_fast <= 1e-8 and res_fast <= 2.0 * res_exact
    np.testing.assert_allclose(phi.T @ rotor.M @ phi, np.eye(k), atol=1e-12)
    assert np.all(np.diff(w2) >= -1e-9 * w2[1:])  # ascending
    # modal damping of the retained modes: diag(2 zeta omega) + bearing part
    zeta = rotor.config.modal_damping_ratio
    D_r = -fast.A0[k:, k:]
    np.testing.assert_allclose(D_r, phi.T @ rotor.D @ phi, rtol=0, atol=1e-9 * np.abs(D_r).max())
    assert np.allclose(np.diag(D_r - phi.T @ rotor.D_bearing @ phi), 2 * zeta * np.sqrt(w2))


def test_varied_rotor_model_is_the_varied_rig():
    sc = get_scenario("paper-8sensor")
    e = DRAWS[0]
    exact = varied_rig_config(sc, e).build()
    varied = fast_truth_state_space(sc, e).rotor
    assert isinstance(varied, VariedRotorModel)
    assert callable(varied._matrices)  # M, K, G, Bq: not formed until asked for
    missing = {name for name in vars(exact) if not hasattr(varied, name)}
    assert not missing, f"RotorModel gained attributes the varied model lacks: {missing}"
    for attr in ("M", "K", "G", "Bq", "Cq", "D_bearing", "nodes_m"):
        assert _rel(getattr(varied, attr), getattr(exact, attr)) <= 1e-14, attr
    assert not varied.M.flags.writeable  # formed now, read-only as the model
    assert _rel(varied.D, exact.D) < 1e-8  # full modal damping, computed on demand
    np.testing.assert_allclose(varied.natural_frequencies_hz(8), exact.natural_frequencies_hz(8),
                               rtol=1e-9)
    assert varied.actuator_names == exact.actuator_names
    lazy = fast_truth_state_space(sc, e).rotor  # config not built yet: disc() scales the nominal
    assert [lazy.disc(d.name) for d in exact.config.discs] == list(exact.config.discs)
    assert lazy.disc(1) == exact.disc(1)


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("paper-8sensor", None),
        ("quick", {"fault_type": "disc_unbalance", "onset_s": 0.2}),
        ("quick", {"fault_type": "bearing_stiffness", "onset_s": 0.2}),
        ("quick", {"fault_type": "sensor_bias", "onset_s": 0.2}),
        ("runup", None),
    ],
)
def test_fast_episodes_equal_exact_ones_to_1e_8(name, overrides):
    seeds = [3, 4, 5]
    exact = make_episodes(name, seeds, overrides=overrides)
    fast = make_episodes(name, seeds, overrides=overrides, fast_truth=True)
    for a, b in zip(exact, fast, strict=True):
        assert a.truth.fault_type == b.truth.fault_type
        assert a.truth.params == b.truth.params
        np.testing.assert_array_equal(a.truth.onset_s, b.truth.onset_s)
        np.testing.assert_array_equal(a.speed_rad_s, b.speed_rad_s)
        np.testing.assert_array_equal(a.angle_rad, b.angle_rad)
        # measured: 1e-9 .. 8.5e-9 of the peak (the exact eigh's own error level)
        assert _rel(b.y, a.y) < 2e-8
        assert np.abs(b.y - a.y).max() < 1e-3 * a.meta["noise_std_m"]
        assert a.meta == b.meta


def test_no_fast_form_falls_back_to_the_exact_model():
    sc = Scenario.from_dict({**get_scenario("quick").to_dict(), "truth_model": "full",
                             "duration_s": 0.001, "sample_rate_hz": 1e6,
                             "fault_free_probability": 1.0})
    assert not fast_truth_supported(sc)
    with pytest.raises(ValueError, match="no fast truth model"):
        fast_truth_state_space(sc, np.zeros(5))
    a = build_episode_spec(sc, episode_seed_sequence(7), 7)
    b = build_episode_spec(sc, episode_seed_sequence(7), 7, fast_truth=True)
    assert b.truth_model is a.truth_model  # the cached exact model


def test_episodes_are_simulated_with_single_threaded_blas(monkeypatch):
    """Small matrices: a multi-threaded BLAS only adds synchronisation (12x slower on a
    loaded machine); the limit holds inside make_episode(s) and is lifted afterwards.

    Run with 2 BLAS threads outside (the test session's default is 1, conftest.py), so
    that a simulation outside the limit would see 2."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from rotorfdi_bench.episodes import assembly

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    seen = []
    real = assembly.simulate_batch

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(assembly, "simulate_batch", spy)
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        assert before and max(before) == 2, before  # else the check could not fail
        rec = assembly.make_episode("quick", 3)
        assembly.make_episodes("quick", [4, 5], fast_truth=True)
        assert blas_threads() == before
    assert seen and all(t == [1] * len(t) for t in seen)
    monkeypatch.undo()
    np.testing.assert_array_equal(rec.y, assembly.make_episode("quick", 3).y)


@pytest.mark.parametrize("name", ["paper-8sensor", "quick"])
def test_plane_solve_by_low_rank_update_equals_dense_inverse(name):
    """The bearings vary K on one DOF each: Woodbury on K_p(0)^-1 gives K_p(w)^-1 M_p(w)."""
    from rotorfdi_bench.episodes.rig_family import family_key, rig_family

    fam = rig_family(family_key(get_scenario(name)))
    assert fam.Z is not None and fam.Z.shape[-1] == 2  # rank 2 per plane: two bearings
    for e in DRAWS:
        mats = fam.plane_matrices(e[:4])
        X = fam.stiffness_solve_mass(mats)
        K, M = mats["Kp"], mats["Mp"]
        # backward error at the rounding level; cond(K_p) ~ 3e7, and the dense inverse
        # agrees to ~2e-12 (its own error bound is cond * eps ~ 7e-9)
        res = np.abs(K @ X - M).max() / (np.abs(K).max() * np.abs(X).max())
        assert res < 1e-13
        assert _rel(X, np.linalg.inv(K) @ M) < 1e-10
