"""The paper's rig: calibration targets, layout and sensor numbering."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.physics.campbell import campbell_diagram, critical_speeds
from rotorfdi_bench.physics.rig import SPEED_MAX_RAD_S, paper_rig
from rotorfdi_bench.physics.statespace import modal_state_space


def test_calibrated_frequencies(rig4, rig8):
    for rig in (rig4, rig8):
        f = rig.natural_frequencies_hz()
        assert abs(f[0] - 39.0) <= 1.0 and abs(f[1] - 39.0) <= 1.0
        assert abs(f[2] - 97.0) <= 2.0 and abs(f[3] - 97.0) <= 2.0
        crit = critical_speeds(rig, SPEED_MAX_RAD_S) / (2 * np.pi)
        assert crit.size == 2
        assert abs(crit[0] - 47.0) <= 1.5
        assert abs(crit[1] - 108.0) <= 3.0


def test_critical_speeds_agree_with_campbell_crossings(rig4):
    """Second method: 1x crossings of the tracked damped Campbell branches."""
    model = modal_state_space(rig4, 8)
    diagram = campbell_diagram(model, np.linspace(0.0, SPEED_MAX_RAD_S, 401), n_branches=8)
    crossings = diagram.synchronous_crossings_hz(whirl=+1)
    exact = critical_speeds(rig4, SPEED_MAX_RAD_S) / (2 * np.pi)
    np.testing.assert_allclose(crossings, exact, rtol=2e-3)
    # gyroscopic stiffening: forward critical speeds above the non-rotating frequencies
    assert exact[0] > rig4.natural_frequencies_hz()[0] * 1.1


def test_backward_whirl_softens_forward_stiffens(rig4):
    model = modal_state_space(rig4, 8)
    diagram = campbell_diagram(model, np.linspace(0.0, SPEED_MAX_RAD_S, 51), n_branches=8)
    for j in range(8):
        df = diagram.frequencies_hz[-1, j] - diagram.frequencies_hz[0, j]
        w = diagram.whirl[-1, j]
        assert (df > 0) == (w > 0)


def test_sensor_numbering_follows_figure_5(rig4, rig8):
    names4 = [s.name for s in rig4.config.sensors]
    names8 = [s.name for s in rig8.config.sensors]
    assert names4 == ["s1", "s2", "s3", "s4"]
    assert names8[:4] == names4
    assert len(names8) == 8
    left = rig8.disc("left").position_m
    z = {s.name: s.position_m for s in rig8.config.sensors}
    d = {s.name: s.direction for s in rig8.config.sensors}
    # sensor 1 is the left-disc sensor, sensor 7 sits at the middle of the rotor
    assert min(z, key=lambda k: abs(z[k] - left)) == "s1"
    assert abs(z["s7"] - rig8.config.length_m / 2) < 1e-12
    assert [d[f"s{i}"] for i in range(1, 9)] == ["x", "y"] * 4


def test_active_bearing_input_matrix(rig4):
    """Two piezo actuators at the left bearing: 0.4 um/V free stroke times the stack stiffness."""
    ab = rig4.config.active_bearings[0]
    assert rig4.actuator_names == ["active_bearing_x", "active_bearing_y"]
    assert ab.free_stroke_m / ab.max_voltage_v == pytest.approx(0.4e-6, rel=1e-12)
    node = rig4.node_index(0.0)
    Bq = rig4.Bq
    assert Bq[4 * node, 0] == pytest.approx(ab.stack_stiffness_n_m * 0.4e-6, rel=1e-12)
    assert Bq[4 * node + 1, 1] == pytest.approx(ab.stack_stiffness_n_m * 0.4e-6, rel=1e-12)
    assert np.count_nonzero(Bq) == 2
    # static check: a voltage deflects the bearing by less than the free stroke
    u = np.array([ab.max_voltage_v, 0.0])
    q = np.linalg.solve(rig4.K, Bq @ u)
    assert 0.0 < q[4 * node] < ab.free_stroke_m


def test_modal_damping_ratio(rig4):
    model = modal_state_space(paper_rig(4, modal_damping_ratio=0.02), 8)
    ev = model.eigenvalues(0.0)
    ev = ev[ev.imag > 0]
    zeta = -ev.real / np.abs(ev)
    np.testing.assert_allclose(zeta, 0.02, rtol=1e-6)
