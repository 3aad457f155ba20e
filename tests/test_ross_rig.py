"""ROSS rotor files as benchmark rigs: the reader (no ROSS needed), scenario fields, episodes."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from optional_extras import importorskip_extra

from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.scenario import Scenario
from rotorfdi_bench.harness.suites import load_suite
from rotorfdi_bench.physics.ross_file import read_ross_file, resolve_ross_file, ross_rig_config
from rotorfdi_bench.physics.statespace import full_state_space

ROSS_PLANES = (0.625, 0.875, 0.25, 1.25)


def _scenario(**kw):
    base = dict(name="ross-test", n_sensors=8, rig_file="ross_rotor_example",
                rig_sensor_planes_m=ROSS_PLANES, speed_min_rad_s=305.19, speed_max_rad_s=305.19,
                duration_s=0.3, onset_min_s=0.1, onset_max_s=0.2)
    base.update(kw)
    return Scenario(**base)


def test_bundled_rotor_matches_ross_published_frequencies():
    """ROSS's documentation of rotor_example(): run_modal(speed=0).wn[:2] = 91.79655318,
    96.28899977 rad/s and np.round(wd[:4]) = 92, 96, 275, 297 (undamped: wd = wn)."""
    model = read_ross_file(resolve_ross_file("ross_rotor_example")).build()
    ev = np.linalg.eigvals(full_state_space(model).A(0.0))
    wn = np.sort(np.abs(ev[ev.imag > 0]))
    np.testing.assert_allclose(wn[:2], [91.79655318, 96.28899977], rtol=1e-9)
    np.testing.assert_array_equal(np.round(wn[:4]), [92.0, 96.0, 275.0, 297.0])


def test_reader_equals_ross_loader():
    ross = importorskip_extra("ross", "ross")
    from rotorfdi_bench.physics.ross_interop import config_from_ross

    compressor = f"{ross.__path__[0]}/tests/data/compressor_example.toml"
    for path in (resolve_ross_file("ross_rotor_example"), compressor):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rotor = ross.Rotor.load(path)
        for speed in (0.0, 500.0, 1000.0):
            ours = read_ross_file(path, speed)
            theirs = config_from_ross(rotor, speed)
            assert ours == dataclasses.replace(theirs, name=ours.name), (path, speed)


def test_rig_from_ross_file_has_sensors_actuator_and_named_discs():
    cfg = ross_rig_config("ross_rotor_example", ROSS_PLANES, 0.0, 1e5, 0.0, 0.01)
    assert [s.name for s in cfg.sensors] == [f"s{i}" for i in range(1, 9)]
    assert [d.name for d in cfg.discs] == ["left", "right"]
    assert cfg.discs[0].position_m == 0.5 and cfg.discs[1].position_m == 1.0
    model = cfg.build()
    assert model.actuator_names == ["active_bearing_x", "active_bearing_y"]
    assert model.Cq.shape == (8, model.n_dof)


def test_scenario_rig_file_checks():
    with pytest.raises(ValueError, match="rig_sensor_planes_m"):
        _scenario(rig_sensor_planes_m=(0.5,))
    with pytest.raises(ValueError, match="rig_file"):
        _scenario(rig_file="no/such/rotor.toml")
    with pytest.raises(ValueError, match="must lie on the shaft"):
        _scenario(rig_sensor_planes_m=(0.6, 0.9, 0.2, 1.7))


def test_ross_rig_episodes_and_kit():
    sc = _scenario()
    kit = DesignKit(sc)
    nominal = kit.nominal_model()
    assert nominal.n_states == 16 and nominal.n_outputs == 8
    healthy = make_episode(sc, 7, overrides={"fault_type": "none"})
    faulty = make_episode(sc, 7, overrides={"fault_type": "disc_unbalance", "onset_s": 0.1})
    assert healthy.y.shape == (3000, 8) and healthy.truth.fault_type == "none"
    peak = np.abs(healthy.y).max()
    assert 1e-6 < peak < 1e-3  # micrometres at the critical speed, 15 g mm per 33 kg disc
    after = faulty.truth.fault_active
    assert np.abs(faulty.y[after] - healthy.y[after]).max() > 0.1 * peak


def test_ross_rig_fast_truth_equals_exact_truth():
    """The varied ROSS rig is affine in the variation draws, so the fast truth model of
    episodes.perturbed reproduces the exact one (same tolerance as for the paper rig)."""
    sc = _scenario()
    for seed in (3, 4):
        exact = make_episode(sc, seed, fast_truth=False)
        fast = make_episode(sc, seed, fast_truth=True)
        assert np.abs(exact.y - fast.y).max() <= 1e-8 * np.abs(exact.y).max()


def test_ross_example_suite_scenario():
    suite = load_suite("ross-example")
    sc = suite.scenario if isinstance(suite.scenario, Scenario) else Scenario.from_dict(
        suite.scenario)
    assert sc.rig_file == "ross_rotor_example" and sc.n_sensors == 8
