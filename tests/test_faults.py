"""Fault library and measurement chain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rotorfdi_bench.physics.rig import paper_rig, paper_rig_config
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import full_state_space, modal_state_space
from rotorfdi_bench.sim import faults as F
from rotorfdi_bench.sim.measurement import MeasurementChain

LEFT = 0.0665


@pytest.fixture(scope="module")
def model():
    return modal_state_space(paper_rig(4), 16)


def test_paper_disc_fault_raises_disc_unbalance_by_41_percent():
    initial = [Unbalance(LEFT, 10e-6, 0.4), Unbalance(LEFT, 5e-6, 1.9), Unbalance(0.2, 3e-6, 0.0)]
    U0 = sum(u.complex_kg_m for u in initial[:2])
    fault = F.disc_fault_unbalance(initial, LEFT, 1.0, math.pi / 2)
    assert fault.magnitude_kg_m == pytest.approx(abs(U0))  # same size
    assert np.real(np.conj(U0) * fault.complex_kg_m) == pytest.approx(0.0, abs=1e-18)  # orthogonal
    growth = abs(U0 + fault.complex_kg_m) / abs(U0) - 1.0
    assert growth == pytest.approx(math.sqrt(2.0) - 1.0, rel=1e-12)  # +41 %
    half = F.disc_fault_unbalance(initial, LEFT, 0.5, 0.0)
    assert abs(U0 + half.complex_kg_m) / abs(U0) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="no initial unbalance"):
        F.disc_fault_unbalance(initial, 0.283, 1.0, 0.0)


def test_fault_inputs_are_added_unbalance_forces(model):
    initial = [Unbalance(LEFT, 14.3e-6, 0.7), Unbalance(0.283, 9e-6, 2.0)]
    fault = F.Fault("disc_unbalance", 0.1, 1.0, 0.0, {"disc": "left", "angle_rad": math.pi / 2})
    E_D = model.unbalance_input(initial)
    E_F = F.fault_unbalance_input(model, fault, initial)
    U = initial[0].complex_kg_m * (1 + 1j)
    faulty_layout = [Unbalance(LEFT, abs(U), float(np.angle(U))), initial[1]]
    np.testing.assert_allclose(
        E_D + E_F, model.unbalance_input(faulty_layout), rtol=1e-12, atol=1e-20
    )
    shaft = F.Fault("shaft_unbalance", 0.1, 14.3, 0.0, {"position_m": LEFT, "angle_rad": 0.3})
    np.testing.assert_allclose(
        F.fault_unbalance_input(model, shaft, initial),
        model.unbalance_input([Unbalance(LEFT, 14.3e-6, 0.3)]),
        atol=1e-20,
    )


@pytest.mark.parametrize("bearing", ["active", "passive"])
def test_bearing_stiffness_change_matches_rebuilt_rig(bearing):
    # full FE model: the position block of Delta A must equal -M^-1 (K_faulty - K_healthy)
    healthy_cfg = paper_rig_config(4)
    g = healthy_cfg
    healthy = full_state_space(g.build())
    dA = F.bearing_stiffness_change(healthy, bearing, 0.25)
    from rotorfdi_bench.physics.rig import PAPER_RIG_GEOMETRY

    if bearing == "active":
        geom = PAPER_RIG_GEOMETRY.replace(
            active_bearing_stiffness_n_m=0.75 * PAPER_RIG_GEOMETRY.active_bearing_stiffness_n_m
        )
    else:
        geom = PAPER_RIG_GEOMETRY.replace(
            passive_bearing_stiffness_n_m=0.75 * PAPER_RIG_GEOMETRY.passive_bearing_stiffness_n_m
        )
    faulty = full_state_space(paper_rig_config(4, geometry=geom).build())
    half = healthy.n_states // 2
    expected = faulty.A0[half:, :half] - healthy.A0[half:, :half]
    np.testing.assert_allclose(
        dA[half:, :half], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
    )
    assert not np.any(dA[:half]) and not np.any(dA[half:, half:])
    with pytest.raises(ValueError, match="bearing"):
        F.bearing_stiffness_change(healthy, "middle", 0.1)
    with pytest.raises(ValueError, match="loss"):
        F.bearing_stiffness_change(healthy, bearing, 1.0)


def _sensor(ftype, magnitude, ramp_s=0.0):
    fs = 1000.0
    y = np.tile(np.sin(np.arange(1000) / 20.0)[:, None], (1, 3)) * 1e-5
    fault = F.Fault(ftype, 0.4, magnitude, ramp_s, {"sensor": 1})
    out = F.apply_sensor_fault(y, fault, fs, np.random.default_rng(0))
    return y, out


def test_sensor_faults():
    y, out = _sensor("sensor_bias", 2e-6)
    np.testing.assert_array_equal(out[:400], y[:400])
    np.testing.assert_allclose(out[400:, 1] - y[400:, 1], 2e-6)
    np.testing.assert_array_equal(out[:, [0, 2]], y[:, [0, 2]])
    y, out = _sensor("sensor_drift", 1e-5)
    np.testing.assert_allclose(
        out[:, 1] - y[:, 1], 1e-5 * np.maximum(np.arange(1000) / 1000 - 0.4, 0)
    )
    y, out = _sensor("sensor_gain", 0.1)
    np.testing.assert_allclose(out[400:, 1], 1.1 * y[400:, 1])
    y, out = _sensor("sensor_frozen", 1.0)
    assert np.all(out[400:, 1] == y[400, 1])
    y, out = _sensor("sensor_noise", 1e-6)
    assert np.std(out[400:, 1] - y[400:, 1]) == pytest.approx(1e-6, rel=0.15)
    # incipient: half the bias halfway through a 0.2 s ramp
    y, out = _sensor("sensor_bias", 2e-6, ramp_s=0.2)
    assert out[500, 1] - y[500, 1] == pytest.approx(1e-6)
    assert out[700, 1] - y[700, 1] == pytest.approx(2e-6)


def test_fault_validation():
    with pytest.raises(ValueError, match="magnitude"):
        F.Fault("sensor_bias", 0.1, -1.0)
    with pytest.raises(ValueError, match="fault_type"):
        F.Fault("broken_shaft", 0.1, 1.0)
    with pytest.raises(ValueError, match="onset_s"):
        F.Fault("sensor_bias", float("nan"), 1.0)
    with pytest.raises(ValueError, match="bearing_stiffness"):
        F.Fault("bearing_stiffness", 0.1, 1.5)
    assert set(F.FAULT_TYPES) == set(F.DEFAULT_MAGNITUDES) == set(F.FAULT_UNITS)


def test_measurement_chain():
    fs = 10_000.0
    t = np.arange(20000) / fs
    clean = np.column_stack([np.sin(2 * np.pi * 50 * t), np.sin(2 * np.pi * 2000 * t)]) * 1e-5
    chain = MeasurementChain()
    y, sp, an = chain.measure(
        clean, np.full(t.size, 300.0), 300.0 * t, fs, np.random.default_rng(1)
    )
    assert np.std(y - clean) == pytest.approx(1e-7, rel=0.02)  # documented default 0.1 um
    np.testing.assert_array_equal(sp, 300.0)
    lp = MeasurementChain(noise_std_m=0.0, lowpass_hz=300.0)
    y, _, _ = lp.measure(clean, np.zeros(t.size), np.zeros(t.size), fs, np.random.default_rng(1))
    tail = slice(5000, None)
    assert np.std(y[tail, 0]) / np.std(clean[tail, 0]) == pytest.approx(
        1.0, abs=0.01
    )  # 50 Hz passes
    assert np.std(y[tail, 1]) / np.std(clean[tail, 1]) < 0.03  # 2 kHz is attenuated (2nd order)
    tach = MeasurementChain(tach_speed_noise_std_rad_s=0.5, tach_angle_noise_std_rad=0.01)
    _, sp, an = tach.measure(clean, np.full(t.size, 300.0), 300.0 * t, fs, np.random.default_rng(2))
    assert np.std(sp - 300.0) == pytest.approx(0.5, rel=0.05)
    assert np.std(an - 300.0 * t) == pytest.approx(0.01, rel=0.05)
    with pytest.raises(ValueError, match="lowpass_hz"):
        MeasurementChain(lowpass_hz=6000.0).measure(clean, t, t, fs, np.random.default_rng(0))
    with pytest.raises(ValueError, match="noise_std_m"):
        MeasurementChain(noise_std_m=-1.0)
