"""Unknown-input estimation (paper Sec. 3.1) against independent references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from rotorfdi_bench.detectors.estimation import (
    augmented_observer_history,
    combine_estimates,
    deconvolution_history,
    discrete_to_continuous_input,
    estimate_unknown_input_matrix,
    input_basis,
    rotating_average,
    select_directions,
)
from rotorfdi_bench.detectors.lti import zoh_input_matrix
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.statespace import modal_state_space


@pytest.fixture(scope="module")
def nominal8():
    return modal_state_space(paper_rig(8), 8)


@pytest.fixture(scope="module")
def kit8():
    return DesignKit("paper-8sensor")


def test_select_directions_rank_and_scaling():
    rng = np.random.default_rng(1)
    U = np.linalg.qr(rng.standard_normal((10, 3)))[0]
    coeff = rng.standard_normal((3, 500)) * np.array([[5.0], [2.0], [1.0]])
    M = U @ coeff + 1e-6 * rng.standard_normal((10, 500))
    E, s, q = select_directions(M)
    assert q == 3
    # E E^T equals M M^T / k restricted to the kept subspace
    P = U @ U.T
    np.testing.assert_allclose(E @ E.T, P @ (M @ M.T / 500) @ P, atol=1e-4)
    # span(E) == span(U)
    assert np.linalg.norm(E - U @ (U.T @ E)) < 1e-5 * np.linalg.norm(E)
    E2, _, q2 = select_directions(M, n_directions=2)
    assert q2 == 2 and E2.shape == (10, 2)
    with pytest.raises(ValueError, match="n_directions"):
        select_directions(M, n_directions=0)
    with pytest.raises(ValueError, match="n_directions"):
        select_directions(M, n_directions="many")


def test_discrete_to_continuous_matches_scipy_zoh(nominal8):
    A, E = nominal8.A0, nominal8.disc_fault_input("left")
    dt = 1e-4
    _, Ed, *_ = cont2discrete((A, E, nominal8.C, np.zeros((8, 2))), dt, method="zoh")
    np.testing.assert_allclose(
        discrete_to_continuous_input(A, Ed, dt), E, rtol=1e-7, atol=1e-9 * np.abs(E).max()
    )
    Phi, Gamma = zoh_input_matrix(A, dt)
    np.testing.assert_allclose(Gamma @ E, Ed, rtol=1e-9, atol=1e-12 * np.abs(Ed).max())


def test_deconvolution_recovers_known_increments(nominal8):
    """(13): with x(0) = 0 and d1 in span(S), the recursion returns d1 exactly."""
    A, C = nominal8.A0, nominal8.C
    dt = 1e-4
    S = input_basis(16, "position")
    Phi, _ = zoh_input_matrix(A, dt)
    rng = np.random.default_rng(3)
    f = rng.standard_normal((200, 8)) * 1e-6
    x = np.zeros(16)
    ys = [C @ x]
    for k in range(200):
        x = Phi @ x + S @ f[k]
        ys.append(C @ x)
    d1 = deconvolution_history(A, C, np.array(ys), dt, S)
    np.testing.assert_allclose(d1, f @ S.T, atol=1e-9 * np.abs(f).max())


def test_augmented_observer_recovers_sinusoidal_input(nominal8):
    """(17)-(18): the oscillator states converge to the synchronous input amplitude."""
    A, C = nominal8.A0, nominal8.C
    S = input_basis(16, "position")
    om, dt = 400.0, 1e-4
    rng = np.random.default_rng(4)
    W = (rng.standard_normal(8) + 1j * rng.standard_normal(8)) * 1e-3
    Y = C @ np.linalg.solve(1j * om * np.eye(16) - A, S @ W)  # exact steady state
    t = np.arange(8000) * dt
    y = (Y[None, :] * np.exp(1j * om * t)[:, None]).real
    d1 = augmented_observer_history(A, C, y, dt, om, S)
    tail = slice(4000, None)
    two = rotating_average(d1[tail], om * t[tail])
    assert two.shape == (16, 2)
    # triangle-hold error of the observer is O((Omega T)^2 / 12) = 1.3e-4 here
    np.testing.assert_allclose(
        np.sqrt(2) * (two[:, 0] + 1j * two[:, 1]), S @ W, atol=5e-4 * np.abs(W).max()
    )


def test_input_basis_validation():
    assert input_basis(16, "force", 4).shape == (16, 4)
    assert np.all(input_basis(16, "force", 4)[:8] == 0)
    with pytest.raises(ValueError, match="basis"):
        input_basis(16, "torque")
    with pytest.raises(ValueError, match="n_modes"):
        input_basis(16, "position", 9)


def test_paper_finding_whole_range_needs_six_directions(kit8):
    """Paper Sec. 4: 8 sensors, 5 speeds over the range -> 6 significant directions,
    with a clear drop after the 6th singular value (gyroscopic moments of 2 discs = 4,
    plus 2 for the unbalance forces)."""
    speeds = np.linspace(0.1 * kit8.speed_max_rad_s, kit8.speed_max_rad_s, 5)
    est = estimate_unknown_input_matrix(kit8, speeds)
    s = est.singular_values / est.singular_values[0]
    assert est.n_directions == 6
    assert s[6] / s[5] < 0.1  # singular-value drop
    assert s[5] > 0.05


def test_paper_finding_narrow_range_needs_two_directions(kit8):
    """A narrow range around the first resonance (46-48 Hz) -> 2 directions."""
    est = estimate_unknown_input_matrix(kit8, 2 * np.pi * np.array([46.0, 47.0, 48.0]))
    s = est.singular_values / est.singular_values[0]
    assert est.n_directions == 2
    assert s[1] / s[2] > 10.0  # singular-value drop after the 2nd
    # and the 2 narrow-range directions lie (nearly) in the span of the whole-range 6
    whole = estimate_unknown_input_matrix(
        kit8, np.linspace(0.1 * kit8.speed_max_rad_s, kit8.speed_max_rad_s, 5)
    )
    Q = np.linalg.qr(whole.E)[0]
    resid = est.E - Q @ (Q.T @ est.E)
    assert np.linalg.norm(resid) < 0.3 * np.linalg.norm(est.E)


def test_deconvolution_on_kit_finds_six(kit8):
    speeds = np.linspace(0.1 * kit8.speed_max_rad_s, kit8.speed_max_rad_s, 5)
    est = estimate_unknown_input_matrix(
        kit8, speeds, method="deconvolution", duration_s=0.6, settle_s=0.3
    )
    assert est.n_directions == 6
    assert est.E.shape == (16, 6)


def test_combine_estimates_spans_union():
    rng = np.random.default_rng(5)
    E1, E2 = rng.standard_normal((8, 2)), rng.standard_normal((8, 2))
    E, s, q = combine_estimates([E1, E2])
    assert q == 4
    Q = np.linalg.qr(E)[0]
    for Ei in (E1, E2):
        assert np.linalg.norm(Ei - Q @ (Q.T @ Ei)) < 1e-10


def test_estimation_validates_inputs(kit8):
    with pytest.raises(ValueError, match="speeds_rad_s"):
        estimate_unknown_input_matrix(kit8, [])
    with pytest.raises(ValueError, match="method"):
        estimate_unknown_input_matrix(kit8, [300.0], method="magic")
    with pytest.raises(ValueError, match="design_model"):
        estimate_unknown_input_matrix(kit8, [300.0], design_model="exact")
