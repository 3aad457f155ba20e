"""Riccati reference observer (step 1 of the MMP, eq. (31)) and the shared design helpers."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.signal import lsim

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.detectors.riccati import (
    DD_CANDIDATE_DECADES,
    RiccatiDetector,
    design_speed_range,
    modelled_fault_gain,
    noise_dd,
    reference_design,
    reference_design_scaled,
)
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.scenario import get_scenario
from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import modal_state_space

SIGMA = 1e-7


@pytest.fixture(scope="module")
def small():
    nom = modal_state_space(paper_rig(4), 2)
    E = nom.unbalance_input([Unbalance(0.0665, 1.5e-5, 0.4), Unbalance(0.283, 1.2e-5, 2.0)])
    return nom, E * 300.0**2


@pytest.fixture(scope="module")
def kit():
    return DesignKit("quick")


@pytest.fixture(scope="module")
def fitted(kit):
    return get_detector("riccati", evaluator__n_calibration=3).fit(kit)


def test_scaled_reference_is_the_kalman_filter(small):
    """With E Dd^T = 0, (31)-(32) is the Kalman filter W = E E^T, R = sigma^2 I; the scaled
    solve gives the same gains as scipy's Riccati solver in physical units."""
    nom, E = small
    A = nom.A(500.0)
    p = nom.C.shape[0]
    Dd = noise_dd(p, 2, SIGMA)
    E_ext = np.hstack([E, np.zeros((A.shape[0], p))])
    L, V = reference_design_scaled(A, nom.C, E_ext, Dd)
    Yk = sla.solve_continuous_are(A.T, nom.C.T, E @ E.T, SIGMA**2 * np.eye(p))
    Lk = Yk @ nom.C.T / SIGMA**2
    # the unscaled physical-units solves are the less accurate side (entries 1e-14..1e8):
    # agreement to their accuracy, a few 1e-6
    np.testing.assert_allclose(L, Lk, rtol=2e-5, atol=1e-9 * np.abs(Lk).max())
    np.testing.assert_allclose(V, np.eye(p) / SIGMA, rtol=1e-12)
    L2, V2, _ = reference_design(A, nom.C, E_ext, Dd)
    np.testing.assert_allclose(L, L2, rtol=2e-5, atol=1e-9 * np.abs(Lk).max())


def test_modelled_fault_gain_matches_a_time_simulation(small):
    """The phasor of G_rf against a simulation of plant + observer driven by the rotating
    force [cos Omega t, sin Omega t] (after the transient)."""
    nom, E = small
    A_n, A_G, C, F = nom.A(500.0), nom.A(300.0), nom.C, nom.disc_fault_input("left")
    p, n = C.shape[0], A_n.shape[0]
    L, V = reference_design_scaled(A_n, C, np.hstack([E, np.zeros((n, p))]), noise_dd(p, 2, 1e-6))
    om = 300.0
    g = modelled_fault_gain(A_n, A_G, C, F, L, V, om)
    Z = np.zeros((n, n))
    Acl = np.block([[A_G, Z], [L @ C, A_n - L @ C]])
    Bcl = np.vstack([F, np.zeros((n, 2))])
    Ccl = np.hstack([V @ C, -V @ C])
    t = np.linspace(0.0, 4.0, 40001)
    f = np.column_stack([np.cos(om * t), np.sin(om * t)])
    _, r, _ = lsim((Acl, Bcl, Ccl, np.zeros((p, 2))), f, t)
    tail = t > 3.0
    expected = np.real(g[None, :] * np.exp(1j * om * t[tail, None]))
    np.testing.assert_allclose(r[tail], expected, rtol=0, atol=2e-3 * np.abs(g).max())


def test_design_speed_range(kit):
    om = 295.31
    assert design_speed_range(kit, "whole") == (0.0, om)
    lo, hi = design_speed_range(kit, "operating", 0.05)
    assert lo == pytest.approx(0.95 * om) and hi == pytest.approx(1.05 * om)
    assert design_speed_range(kit, "operating", 0.0) == (om, om)
    assert design_speed_range(kit, (100, 200)) == (100.0, 200.0)
    wide = DesignKit("paper-8sensor")  # 30..940 rad/s: wider than +-5 % already
    assert design_speed_range(wide, "operating", 0.05) == (30.0, 940.0)
    for bad, match in [("half", "speed_range"), ((300, 200), "lo <= hi"), ("x", "speed_range")]:
        with pytest.raises(ValueError, match=match):
            design_speed_range(kit, bad)
    with pytest.raises(ValueError, match="speed_band"):
        design_speed_range(kit, "operating", 1.5)


def test_dd_auto_picks_the_best_candidate(fitted, kit):
    info = fitted.design_info_
    table = info["dd_criterion"]
    levels = [row["dd_m"] for row in table]
    np.testing.assert_allclose(levels, [kit.noise_std_m * 10.0**k for k in DD_CANDIDATE_DECADES])
    best = max(table, key=lambda row: row["median"])
    assert info["dd_m"] == best["dd_m"]
    for row in table:
        assert 1.0 <= row["min"] <= row["median"] <= row["max"]
    assert info["speed_range_rad_s"] == pytest.approx([0.95 * 295.31, 1.05 * 295.31])
    assert info["nominal_speed_rad_s"] == pytest.approx(295.31)


def test_riccati_is_a_registered_stable_detector(fitted):
    assert isinstance(get_detector("riccati"), RiccatiDetector)
    info = fitted.design_info_
    assert info["detector"] == "riccati" and info["observer_stable"]
    assert info["pole_max_real"] < 0
    assert np.isfinite(fitted.threshold_) and fitted.threshold_ > 0


def test_riccati_separates_the_disc_fault(fitted):
    """Same episode seed with and without the paper's disc fault: the residual RMS after
    the onset is clearly larger with it (measured 2.01 for seed 11; over seeds 11-15 it is
    0.30-3.09 at this critical speed, where the added unbalance can also cancel part of
    the rig-variation response - the detector is not perfect, but it sees the fault)."""
    sc = get_scenario("quick")
    faulty = make_episode(sc, 11, {"fault_type": "disc_unbalance", "onset_s": 0.2})
    healthy = make_episode(sc, 11, {"fault_type": "none"})
    rf = fitted.score(faulty.without_truth()).residuals[3000:]
    rh = fitted.score(healthy.without_truth()).residuals[3000:]
    assert np.sqrt(np.mean(rf**2) / np.mean(rh**2)) > 1.5


def test_fit_is_deterministic(fitted, kit):
    again = get_detector("riccati", evaluator__n_calibration=3).fit(kit)
    np.testing.assert_array_equal(again.L_, fitted.L_)
    assert again.threshold_ == fitted.threshold_


def test_bad_parameters_are_rejected(kit):
    with pytest.raises(ValueError, match="dd"):
        get_detector("riccati", dd="loud", evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="dd noise level"):
        get_detector("riccati", dd=-1.0, evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="nominal_speed_rad_s"):
        get_detector("riccati", nominal_speed_rad_s=900.0, evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="design_fault_g_mm"):
        get_detector("riccati", design_fault_g_mm=0.0, evaluator__n_calibration=1).fit(kit)
