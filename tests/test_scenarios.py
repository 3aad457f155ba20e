"""Scenarios: round trip, validation, reproducibility, components, faults in episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rotorfdi_bench.episodes import assembly as A
from rotorfdi_bench.episodes import sampling as R
from rotorfdi_bench.episodes import scenario as S
from rotorfdi_bench.episodes.builtin import builtin_suite_names
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.sim.faults import FAULT_TYPES

QUICK = S.get_scenario("quick")


@pytest.mark.parametrize("name", builtin_suite_names())
def test_builtin_round_trip(name):
    sc = S.get_scenario(name)
    d = sc.to_dict()
    assert all(v is not None for v in d.values())  # TOML has no null
    assert S.Scenario.from_dict(d) == sc
    assert S.Scenario.from_dict({"base": name}) == sc


def test_measurement_chain_built_once_and_not_part_of_the_scenario():
    """Scenario.measurement_chain is memoised on the (frozen) scenario: one object per
    scenario, equal to the chain of its fields; equality, to_dict, copies and pickles are
    those of the fields whether or not it was read."""
    import copy
    import pickle

    from rotorfdi_bench.sim.measurement import MeasurementChain

    sc = S.Scenario.from_dict({"base": "testrig-4sensor"})
    pickled, as_dict = pickle.dumps(sc), sc.to_dict()
    chain = sc.measurement_chain
    assert chain is sc.measurement_chain
    assert chain == MeasurementChain(sc.noise_std_m, sc.lowpass_hz, sc.lowpass_order,
                                     sc.tach_speed_noise_std_rad_s, sc.tach_angle_noise_std_rad)
    assert pickle.dumps(sc) == pickled and sc.to_dict() == as_dict
    for other in (pickle.loads(pickled), copy.copy(sc), copy.deepcopy(sc)):
        assert other == sc and "measurement_chain" not in vars(other)
        assert other.measurement_chain == chain
    louder = sc.replace(noise_std_m=2 * sc.noise_std_m)
    assert louder != sc and louder.measurement_chain.noise_std_m == 2 * chain.noise_std_m
    specs = A.build_episode_specs(sc, [(R.episode_seed_sequence(s), s, None) for s in (1, 2)])
    assert specs[0].scenario.measurement_chain is specs[1].scenario.measurement_chain


def test_from_dict_base_and_unknown_keys():
    sc = S.Scenario.from_dict({"base": "quick", "n_sensors": 8, "fault_types": "sensor_bias"})
    assert sc.n_sensors == 8 and sc.fault_types == ("sensor_bias",) and sc.duration_s == 0.6
    with pytest.raises(ValueError, match="unknown scenario parameter"):
        S.Scenario.from_dict({"n_sensor": 4})
    with pytest.raises(ValueError, match="base"):
        S.Scenario.from_dict({"base": "nope"})
    with pytest.raises(ValueError, match="scenario must be one of"):
        S.get_scenario("nope")


@pytest.mark.parametrize(
    "changes, word",
    [
        ({"onset_min_s": 0.1, "onset_max_s": 0.6}, "onset_max_s"),
        ({"fault_magnitudes": {"sensor_bias": -1.0}}, "fault_magnitudes"),
        ({"magnitude_scale_min": -0.5}, "magnitude_scale_min"),
        ({"fault_types": ["broken"]}, "fault_types"),
        ({"speed_profile": "zigzag"}, "speed_profile"),
        ({"sample_rate_hz": 5000.0}, "sample_rate_hz"),
        ({"lowpass_hz": 6000.0}, "lowpass_hz"),
        ({"n_sensors": 6}, "n_sensors"),
        ({"truth_model": "modal"}, "truth_model"),
        ({"speed_min_rad_s": 500.0, "speed_max_rad_s": 400.0}, "speed_max_rad_s"),
        ({"fault_free_probability": 1.5}, "fault_free_probability"),
        ({"fault_weights": [1.0, 2.0]}, "fault_weights"),
        ({"variation_damping": -0.1}, "variation_damping"),
    ],
)
def test_bad_scenarios(changes, word):
    with pytest.raises(ValueError, match=word):
        QUICK.replace(**changes)


def test_sample_rate_check_follows_truth_model():
    # 16 modal DOF reach ~4.6 kHz: 9 kHz sampling is below Nyquist, 4 modal DOF are fine
    with pytest.raises(ValueError, match="sample_rate_hz"):
        QUICK.replace(sample_rate_hz=9000.0)
    QUICK.replace(sample_rate_hz=9000.0, truth_model="modal4")


def test_episode_reproducible_and_batched_identical():
    a = A.make_episode(QUICK, 7)
    b = A.make_episode("quick", 7)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.truth.fault_type == b.truth.fault_type and a.meta == b.meta
    c = A.make_episode(QUICK, 8)
    assert not np.array_equal(a.y, c.y)
    seeds = [3, 4, 5, 6, 7]
    batch = A.make_episodes(QUICK, seeds)
    for s, rec in zip(seeds, batch, strict=True):
        one = A.make_episode(QUICK, s)
        np.testing.assert_array_equal(rec.y, one.y)
        np.testing.assert_array_equal(rec.angle_rad, one.angle_rad)
        np.testing.assert_array_equal(rec.truth.fault_active, one.truth.fault_active)


def test_components_have_their_own_generators():
    base = A.make_episode(QUICK, 11)
    quiet = A.make_episode(QUICK.replace(noise_std_m=0.0), 11)
    # same speed, fault draw and rig variation: only the noise differs
    np.testing.assert_array_equal(base.speed_rad_s, quiet.speed_rad_s)
    assert base.truth.fault_type == quiet.truth.fault_type
    np.testing.assert_array_equal(base.truth.onset_s, quiet.truth.onset_s)  # NaN-aware
    assert np.std(base.y - quiet.y) == pytest.approx(1e-7, rel=0.05)
    other_fault_mix = A.make_episode(QUICK.replace(fault_free_probability=0.0), 11)
    np.testing.assert_array_equal(base.speed_rad_s, other_fault_mix.speed_rad_s)


def test_ground_truth_labels():
    rec = A.make_episode(QUICK, 1, overrides={"fault_type": "disc_unbalance", "onset_s": 0.23456})
    tr = rec.truth
    assert tr.fault_type == "disc_unbalance" and tr.is_faulty
    k = int(round(tr.onset_s * rec.sample_rate_hz))
    assert tr.onset_s == pytest.approx(0.2346)  # quantised to the sample grid
    assert not tr.fault_active[:k].any() and tr.fault_active[k:].all()
    assert tr.magnitude == 1.0 and tr.params["disc"] == "left"
    assert tr.params["angle_rad"] == pytest.approx(math.pi / 2)
    healthy = A.make_episode(QUICK, 1, overrides={"fault_type": "none"})
    assert healthy.truth.fault_type == "none" and math.isnan(healthy.truth.onset_s)
    assert not healthy.truth.fault_active.any()
    assert "fault" not in str(rec.without_truth().meta)  # meta carries no label
    with pytest.raises(ValueError, match="onset_s"):
        A.make_episode(QUICK, 1, overrides={"fault_type": "sensor_bias", "onset_s": 0.6})
    with pytest.raises(ValueError, match="magnitude"):
        A.make_episode(QUICK, 1, overrides={"fault_type": "sensor_bias", "magnitude": -1.0})
    with pytest.raises(ValueError, match="fault_type"):
        A.make_episode(QUICK, 1, overrides={"fault_type": "gremlins"})


def test_paper_fault_in_truth_system():
    sc = S.get_scenario("paper-8sensor").replace(variation_bearing_stiffness=0.0)
    spec = A.build_episode_spec(
        sc, R.episode_seed_sequence(5), 5, {"fault_type": "disc_unbalance", "onset_s": 0.5}
    )
    initial = spec.unbalances
    left = spec.truth_model.rotor.disc("left").position_m
    U0 = sum(u.complex_kg_m for u in initial if abs(u.position_m - left) < 1e-9)
    assert 0.7 * 15e-6 <= abs(U0) <= 1.3 * 15e-6  # documented default layout, g mm -> kg m
    others = [u for u in initial if abs(u.position_m - left) >= 1e-9]
    Uf = U0 * (1 + 1j)  # +41 %, rotated 45 deg
    faulty = others + [Unbalance(left, abs(Uf), float(np.angle(Uf)))]
    E = spec.system.E_unbalance + spec.system.E_fault
    np.testing.assert_allclose(
        E, spec.truth_model.unbalance_input(faulty), rtol=1e-10, atol=1e-12 * np.abs(E).max()
    )
    assert abs(Uf) / abs(U0) - 1 == pytest.approx(math.sqrt(2) - 1)


def _synchronous_amplitude(rec):
    """Least-squares amplitude of the 1x component of every sensor (phase-invariant)."""
    X = np.column_stack([np.cos(rec.angle_rad), np.sin(rec.angle_rad)])
    coef, *_ = np.linalg.lstsq(X, rec.y, rcond=None)
    return np.hypot(coef[0], coef[1])


def test_rig_identity_and_variation():
    sc = QUICK.replace(
        noise_std_m=0.0,
        variation_bearing_stiffness=0.0,
        variation_disc_mass=0.0,
        variation_damping=0.0,
        speed_min_rad_s=300.0,
        speed_max_rad_s=300.0,
    )
    a = A.make_episode(sc, 1, overrides={"fault_type": "none"})
    b = A.make_episode(sc, 2, overrides={"fault_type": "none"})
    # same rig, same speed: same steady amplitude (only the initial angle differs)
    amp = _synchronous_amplitude(a)
    np.testing.assert_allclose(amp, _synchronous_amplitude(b), rtol=1e-9)
    other_rig = A.make_episode(sc.replace(rig_seed=1), 1, overrides={"fault_type": "none"})
    assert not np.allclose(amp, _synchronous_amplitude(other_rig), rtol=1e-2)
    varied = A.make_episode(
        sc.replace(variation_bearing_stiffness=0.05), 1, overrides={"fault_type": "none"}
    )
    assert not np.allclose(amp, _synchronous_amplitude(varied), rtol=1e-3)


@pytest.mark.parametrize("profile", ["runup", "coastdown", "steps", "fluctuating"])
def test_speed_profiles(profile):
    sc = QUICK.replace(
        speed_profile=profile,
        duration_s=0.3,
        onset_min_s=0.1,
        onset_max_s=0.2,
        speed_min_rad_s=250.0,
        speed_max_rad_s=350.0,
        fluctuation_std_rad_s=3.0,
        fluctuation_bandwidth_hz=5.0,
        speed_step_transition_s=0.02,
    )
    rec = A.make_episode(sc, 3, overrides={"fault_type": "none"})
    sp = rec.speed_rad_s
    dphi = np.diff(rec.angle_rad) * rec.sample_rate_hz
    np.testing.assert_allclose(dphi, 0.5 * (sp[1:] + sp[:-1]), rtol=1e-4)  # angle integrates speed
    if profile == "runup":
        assert sp[0] == 250.0 and sp[-1] == pytest.approx(350.0, abs=0.5)
    elif profile == "coastdown":
        assert sp[0] == 350.0 and sp[-1] == pytest.approx(250.0, abs=0.5)
    elif profile == "steps":
        assert len(np.unique(np.round(sp, 6))) > 3 and 250 <= sp.min() and sp.max() <= 350
    else:
        assert 0.5 < np.std(sp) < 10.0
    assert rec.meta["speed_profile"] == profile


def test_bearing_and_sensor_faults_in_episodes():
    sc = QUICK.replace(noise_std_m=0.0)
    healthy = A.make_episode(sc, 9, overrides={"fault_type": "none"})
    bearing = A.make_episode(sc, 9, overrides={"fault_type": "bearing_stiffness", "onset_s": 0.2})
    k = 2000
    np.testing.assert_allclose(bearing.y[:k], healthy.y[:k], rtol=1e-9, atol=1e-15)
    assert (
        np.abs(bearing.y[k + 500 :] - healthy.y[k + 500 :]).max() > 0.01 * np.abs(healthy.y).max()
    )
    bias = A.make_episode(
        sc,
        9,
        overrides={"fault_type": "sensor_bias", "onset_s": 0.2, "fault_params": {"sensor": 2}},
    )
    d = bias.y - healthy.y
    np.testing.assert_allclose(d[:k], 0.0, atol=1e-18)
    np.testing.assert_allclose(d[k:, 2], 2e-6)
    assert bias.truth.params["sensor"] == 2


def test_incipient_unbalance_fault():
    sc = QUICK.replace(noise_std_m=0.0)
    healthy = A.make_episode(sc, 4, overrides={"fault_type": "none"})
    ramp = A.make_episode(
        sc,
        4,
        overrides={
            "fault_type": "shaft_unbalance",
            "onset_s": 0.1,
            "ramp_s": 0.3,
            "magnitude": 30.0,
        },
    )
    d = np.abs(ramp.y - healthy.y).max(axis=1)
    assert d[:1000].max() < 1e-15
    assert d[1100:1300].max() < d[3800:4000].max()  # grows during the ramp
    assert ramp.truth.params["ramp_s"] == pytest.approx(0.3)


@pytest.mark.parametrize("fault_type", list(FAULT_TYPES))
@pytest.mark.parametrize("profile", ["constant", "fluctuating"])
def test_every_fault_type_abrupt_and_incipient(fault_type, profile):
    sc = QUICK.replace(
        duration_s=0.2, onset_min_s=0.05, onset_max_s=0.1, speed_profile=profile, noise_std_m=0.0
    )
    healthy = A.make_episode(sc, 2, overrides={"fault_type": "none"})
    for ramp in (0.0, 0.05):
        rec = A.make_episode(
            sc, 2, overrides={"fault_type": fault_type, "onset_s": 0.08, "ramp_s": ramp}
        )
        k = 800
        np.testing.assert_allclose(rec.y[:k], healthy.y[:k], rtol=1e-9, atol=1e-14)
        assert np.abs(rec.y[k + 200 :] - healthy.y[k + 200 :]).max() > 1e-9
        assert rec.truth.fault_type == fault_type and rec.truth.fault_active[k:].all()
