"""Modal reduction vs the full FE model."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import full_state_space, modal_state_space


def _frequencies_below(model, omega, f_max_hz):
    ev = model.eigenvalues(omega)
    f = np.sort(ev.imag[ev.imag > 0]) / (2 * np.pi)
    return f[f <= f_max_hz]


@pytest.fixture(scope="module")
def models(rig8):
    return modal_state_space(rig8, 8), full_state_space(rig8)


@pytest.mark.parametrize("omega", [0.0, 300.0, 680.0, 1000.0])
def test_reduced_frequencies_within_one_percent_below_200hz(models, omega):
    reduced, full = models
    f_full = _frequencies_below(full, omega, 200.0)
    f_red = _frequencies_below(reduced, omega, 260.0)[: f_full.size]
    assert f_full.size >= 6  # both bending pairs, split by the gyroscopic effect
    np.testing.assert_allclose(f_red, f_full, rtol=1e-2)


def test_speed_affinity_is_exact(models):
    reduced, _ = models
    a = reduced.A(250.0) + reduced.A(750.0)
    np.testing.assert_allclose(a, 2 * reduced.A(500.0), rtol=0, atol=1e-9 * np.abs(a).max())
    assert np.abs(reduced.Ag[:8, :]).max() == 0.0  # gyroscopic terms act on velocities only


def _steady_state_fe(rotor, unbalances, omega):
    """Second-order FE steady state to w = Omega^2 [cos, sin] (an independent formulation)."""
    Eq = rotor.unbalance_distribution(unbalances)
    force = Eq @ np.array([1.0, -1.0j]) * omega**2
    dyn = rotor.K - omega**2 * rotor.M + 1j * omega * (rotor.D + omega * rotor.G)
    q = np.linalg.solve(dyn, force)
    return rotor.Cq @ q


def _steady_state_ss(model, unbalances, omega):
    E = model.unbalance_input(unbalances)
    x = np.linalg.solve(
        1j * omega * np.eye(model.n_states) - model.A(omega), E @ np.array([1.0, -1.0j]) * omega**2
    )
    return model.C @ x


def _worst_relative_error(rotor, model, unbalances, f_max_hz=150.0):
    worst = 0.0
    for f_hz in np.linspace(2.0, f_max_hz, 149):
        omega = 2 * np.pi * f_hz
        y_full = _steady_state_fe(rotor, unbalances, omega)
        y_red = _steady_state_ss(model, unbalances, omega)
        worst = max(worst, np.linalg.norm(y_red - y_full) / np.linalg.norm(y_full))
    return worst


def test_unbalance_response_nominal_model_vs_full_fe(rig8):
    """16-state nominal model: disc unbalances (the dominant ones) within 3 % below 150 Hz."""
    reduced = modal_state_space(rig8, 8)
    disc_unbalances = [Unbalance(0.0665, 15e-6, 0.3), Unbalance(0.283, 10e-6, 2.0)]
    assert _worst_relative_error(rig8, reduced, disc_unbalances) < 0.03


def test_unbalance_response_truth_model_vs_full_fe(rig8):
    """32-state truth model: any layout, a mid-span point unbalance included, within 1 %.

    A point force between the discs excites the local shaft flexibility, which
    8 modes miss (about 20 % at 120 Hz): the nominal model's unmodelled dynamics.
    """
    truth = modal_state_space(rig8, 16)
    layout = [
        Unbalance(0.0665, 15e-6, 0.3),
        Unbalance(0.283, 10e-6, 2.0),
        Unbalance(0.17, 3e-6, -1.0),
    ]
    assert _worst_relative_error(rig8, truth, layout) < 0.01
    assert _worst_relative_error(rig8, modal_state_space(rig8, 8), layout) > 0.05


def test_full_state_space_reproduces_second_order_response(rig8):
    """First-order full model == second-order solve (checks M^-1 mapping and signs)."""
    full = full_state_space(rig8)
    ub = [Unbalance(0.1, 1e-5, 0.7)]
    for omega in (100.0, 500.0, 900.0):
        np.testing.assert_allclose(
            _steady_state_ss(full, ub, omega), _steady_state_fe(rig8, ub, omega), rtol=1e-7
        )


def test_unbalance_force_direction_matches_physics(rig4):
    """A unit unbalance at angle 0 pushes +x at phi = 0 (centrifugal force along the mass)."""
    z = 0.0665
    Eq = rig4.unbalance_distribution([Unbalance(z, 1.0, 0.0)])
    node = rig4.node_index(z)
    w = np.array([1.0, 0.0])  # phi = 0, phi' = 1, phi'' = 0
    f = Eq @ w
    assert f[4 * node] == pytest.approx(1.0)
    assert f[4 * node + 1] == pytest.approx(0.0)
    # at angle pi/2 the force points +y
    Eq2 = rig4.unbalance_distribution([Unbalance(z, 1.0, np.pi / 2)])
    f2 = Eq2 @ w
    assert f2[4 * node + 1] == pytest.approx(1.0)
    assert abs(f2[4 * node]) < 1e-12
