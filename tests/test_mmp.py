"""Model-matching observer: reference (31)-(33), LMIs (36)-(41), verification, cache."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla

from rotorfdi_bench.detectors.mmp import (
    MMPProblem,
    augmented_system,
    cached_design_mmp,
    design_mmp,
    reference_design,
    verify_mmp,
)
from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import modal_state_space

SIGMA = 1e-7  # sensor noise, m


@pytest.fixture(scope="module")
def small():
    """2 modal DOF (4 states), 4 sensors: a small but physical MMP problem."""
    nom = modal_state_space(paper_rig(4), 2)
    E = nom.unbalance_input([Unbalance(0.0665, 1.5e-5, 0.4), Unbalance(0.283, 1.2e-5, 2.0)])
    E = E * 300.0**2  # unit-RMS d ~ unbalance force at 300 rad/s
    p = nom.C.shape[0]
    Dd = np.hstack([np.zeros((p, 2)), SIGMA * np.eye(p)])
    omegas = np.array([0.0, 1000.0])
    prob = MMPProblem(
        [nom.A(o) for o in omegas],
        nom.A(500.0),
        nom.B,
        nom.C,
        E,
        nom.disc_fault_input("left"),
        Dd,
        omegas,
    )
    return nom, prob


@pytest.fixture(scope="module")
def small_design(small):
    return design_mmp(small[1])


def test_reference_is_the_kalman_filter(small):
    nom, prob = small
    L, V, Y = reference_design(prob.A_nominal, prob.C, prob.E_ext, prob.Dd)
    # independent: with E Dd^T = 0, (31)-(32) is the Kalman filter with W = E E^T, R = s^2 I
    Yk = sla.solve_continuous_are(
        prob.A_nominal.T, prob.C.T, prob.E @ prob.E.T, SIGMA**2 * np.eye(4)
    )
    np.testing.assert_allclose(Y, Yk, rtol=1e-6, atol=1e-9 * np.abs(Yk).max())
    np.testing.assert_allclose(L, Yk @ prob.C.T / SIGMA**2, rtol=1e-6, atol=1e-9 * np.abs(L).max())
    np.testing.assert_allclose(V, np.eye(4) / SIGMA, rtol=1e-12)
    assert np.max(np.linalg.eigvals(prob.A_nominal - L @ prob.C).real) < 0


def _interconnection_hinf(prob, design, omega, n_grid=3000):
    """||G_{r - r_ref, w}|| by a dense sweep of an independently built interconnection
    [x; x_hat; x_ref] (observer state instead of the error used by (35))."""
    n, p = prob.A_nominal.shape[0], prob.C.shape[0]
    AG = prob.A_vertices[0] + omega / prob.omegas_rad_s[-1] * (
        prob.A_vertices[-1] - prob.A_vertices[0]
    )
    Lr, Vr = design.L_ref, design.V_ref
    L, V = design.L, design.V
    B, F, E, Dd, C, An = prob.B, prob.F, prob.E_ext, prob.Dd, prob.C, prob.A_nominal
    Z = np.zeros
    A = np.block(
        [
            [AG, Z((n, n)), Z((n, n))],
            [L @ C, An - L @ C, Z((n, n))],
            [Z((n, n)), Z((n, n)), An - Lr @ C],
        ]
    )
    Bw = np.block(
        [[B, F, E], [B, Z((n, F.shape[1])), L @ Dd], [Z((n, B.shape[1])), F, E - Lr @ Dd]]
    )
    Cw = np.hstack([V @ C, -V @ C, -Vr @ C])
    Dw = np.hstack([Z((p, B.shape[1] + F.shape[1])), V @ Dd - Vr @ Dd])
    w = np.concatenate([[0.0], np.geomspace(1e-1, 1e6, n_grid)])
    best = 0.0
    for wi in w:
        G = Cw @ np.linalg.solve(1j * wi * np.eye(3 * n) - A, Bw) + Dw
        best = max(best, np.linalg.norm(G, 2))
    return best


def test_design_is_verified_and_bound_holds(small, small_design):
    nom, prob = small
    d = small_design
    assert d.solver_status in ("optimal", "optimal_inaccurate")
    check = verify_mmp(prob, d, np.linspace(0, 1000, 21), nom.A)
    assert check["verified"], check
    poles = np.linalg.eigvals(prob.A_nominal - d.L @ prob.C)
    assert np.max(poles.real) < -15.0 * 0.99
    assert np.max(np.abs(poles)) < 1e5 * 1.01
    # independent interconnection and dense sweep at a few speeds inside the interval
    for om in (0.0, 250.0, 1000.0):
        g = _interconnection_hinf(prob, d, om)
        assert g <= d.gamma * (1 + 1e-2)
    # the LMI bound is not vacuous: within a factor of the achieved worst case
    assert check["hinf_max_over_grid"] >= 0.2 * d.gamma


def test_augmented_system_matches_interconnection(small, small_design):
    nom, prob = small
    d = small_design
    om = 700.0
    A, B, C, D = augmented_system(
        nom.A(om),
        prob.A_nominal,
        prob.B,
        prob.C,
        prob.E_ext,
        prob.F,
        prob.Dd,
        d.L,
        d.V,
        d.L_ref,
        d.V_ref,
    )
    G1 = C @ np.linalg.solve(1j * 333.0 * np.eye(A.shape[0]) - A, B) + D
    g_aug = np.linalg.norm(G1, 2)
    n = 4
    AG = nom.A(om)
    Z = np.zeros
    Ai = np.block(
        [
            [AG, Z((n, n)), Z((n, n))],
            [d.L @ prob.C, prob.A_nominal - d.L @ prob.C, Z((n, n))],
            [Z((n, n)), Z((n, n)), prob.A_nominal - d.L_ref @ prob.C],
        ]
    )
    Bi = np.block(
        [
            [prob.B, prob.F, prob.E_ext],
            [prob.B, Z((n, 2)), d.L @ prob.Dd],
            [Z((n, 2)), prob.F, prob.E_ext - d.L_ref @ prob.Dd],
        ]
    )
    Ci = np.hstack([d.V @ prob.C, -d.V @ prob.C, -d.V_ref @ prob.C])
    Di = np.hstack([Z((4, 4)), (d.V - d.V_ref) @ prob.Dd])
    G2 = Ci @ np.linalg.solve(1j * 333.0 * np.eye(3 * n) - Ai, Bi) + Di
    np.testing.assert_allclose(G1, G2, rtol=1e-7, atol=1e-9 * np.abs(G2).max())
    assert g_aug > 0


def test_verification_rejects_a_bad_design(small, small_design):
    nom, prob = small
    from dataclasses import replace

    bad = replace(small_design, L=np.zeros_like(small_design.L))  # open loop: slow poles
    check = verify_mmp(prob, bad, np.linspace(0, 1000, 5), nom.A)
    assert not check["poles_in_region"]
    assert not check["verified"]
    worse = replace(small_design, gamma=0.5 * small_design.gamma)  # claims too small a bound
    assert not verify_mmp(prob, worse, np.linspace(0, 1000, 11), nom.A)["hinf_bound_holds"]


def test_cache_roundtrip_and_key(small, tmp_path):
    nom, prob = small
    d1, hit1, key1 = cached_design_mmp(prob, tmp_path)
    d2, hit2, key2 = cached_design_mmp(prob, tmp_path)
    assert (hit1, hit2) == (False, True) and key1 == key2
    np.testing.assert_array_equal(d1.L, d2.L)
    assert d1.gamma == d2.gamma and d2.info["gamma"] == d1.gamma
    from dataclasses import replace

    assert replace(prob, delta=20.0).digest() != key1
    assert list(tmp_path.glob("*.npz"))


def test_design_is_deterministic(small, small_design):
    again = design_mmp(small[1])
    np.testing.assert_array_equal(again.L, small_design.L)
    assert again.gamma == small_design.gamma


def test_problem_validation(small):
    nom, prob = small
    from dataclasses import replace

    with pytest.raises(ValueError, match="Dd"):
        replace(prob, Dd=np.zeros((4, 6)))
    with pytest.raises(ValueError, match="Dd"):
        replace(prob, Dd=np.zeros((3, 6)))
    with pytest.raises(ValueError, match="radius"):
        replace(prob, delta=-1.0)


DESIGN_MMP_8 = [
    "design",
    "mmp",
    "--sensors",
    "8",
    "--json",
    "--param",
    "evaluator__n_calibration=2",
]


@pytest.mark.slow
def test_mmp_detector_8_sensors_cli_json(tmp_path, monkeypatch, capsys):
    """``rotorfdi-bench design mmp --sensors 8 --json``: verified design with the keys."""
    from rotorfdi_bench.cli.main import main

    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path))
    assert main(DESIGN_MMP_8) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("design_time_s", "gamma", "solver_status", "verified", "poles_re_im"):
        assert key in info
    assert info["verified"] is True
    assert info["from_cache"] is False
    assert info["pole_max_real"] < -15.0 * 0.99 and info["pole_max_modulus"] < 1e5 * 1.01
    assert info["hinf_max_over_grid"] <= info["gamma"] * 1.01
    assert info["lmi_size"] == 70 and info["n_vertices"] == 2
    # second design comes from the disk cache with the same gamma
    assert main(DESIGN_MMP_8) == 0
    info2 = json.loads(capsys.readouterr().out)
    assert info2["from_cache"] is True and info2["gamma"] == info["gamma"]


@pytest.mark.slow
def test_identified_model_grid_design(tmp_path):
    """Case (iii): identified models at 3 speeds as LMI vertices; verified on the
    piecewise-linear family between them."""
    from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
    from rotorfdi_bench.detectors.mmp import MMPDetector
    from rotorfdi_bench.episodes.designkit import DesignKit

    kit = DesignKit("quick")
    det = MMPDetector(
        model="identified",
        n_grid=3,
        evaluator=ResidualEvaluator(n_calibration=2),
        cache_dir=str(tmp_path),
    )
    det.fit(kit)
    info = det.design_info_
    omax = kit.max_speed_rad_s
    assert info["n_vertices"] == 3
    np.testing.assert_allclose(info["vertices_rad_s"], [0.0, omax / 2, omax], rtol=1e-12)
    assert info["verified"] is True
    with pytest.raises(ValueError, match="n_grid"):
        MMPDetector(model="identified", n_grid=1).fit(kit)
    with pytest.raises(ValueError, match="model"):
        MMPDetector(model="magic").fit(kit)
