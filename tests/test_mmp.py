"""Model-matching observer: reference (31)-(33), LMIs (36)-(41), verification, cache.

The small problem is designed over a narrow band (495-505 rad/s) around its nominal
speed: over 0-1000 rad/s problem (34) of this 4-state model is degenerate (gamma equals
||G_ref||_inf, which the zero filter achieves), which the verification must report.
"""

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
    reference_hinf_norm,
    verify_mmp,
)
from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import modal_state_space

SIGMA = 1e-7  # sensor noise, m
BAND = (495.0, 505.0)  # design speed range of the small problem, rad/s


def _small_problem(omegas, nominal=500.0):
    """2 modal DOF (4 states), 4 sensors: a small but physical MMP problem."""
    nom = modal_state_space(paper_rig(4), 2)
    E = nom.unbalance_input([Unbalance(0.0665, 1.5e-5, 0.4), Unbalance(0.283, 1.2e-5, 2.0)])
    E = E * 300.0**2  # unit-RMS d ~ unbalance force at 300 rad/s
    p = nom.C.shape[0]
    Dd = np.hstack([np.zeros((p, 2)), SIGMA * np.eye(p)])
    omegas = np.asarray(omegas, dtype=float)
    prob = MMPProblem(
        [nom.A(o) for o in omegas],
        nom.A(nominal),
        nom.B,
        nom.C,
        E,
        nom.disc_fault_input("left"),
        Dd,
        omegas,
    )
    return nom, prob


@pytest.fixture(scope="module")
def small():
    return _small_problem(BAND)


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
    lo, hi = prob.omegas_rad_s[0], prob.omegas_rad_s[-1]
    AG = prob.A_vertices[0] + (omega - lo) / (hi - lo) * (prob.A_vertices[-1] - prob.A_vertices[0])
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
    assert d.solver_status == "central_point"
    check = verify_mmp(prob, d, np.linspace(*BAND, 21), nom.A)
    assert check["verified"], check
    assert check["degenerate"] is False and check["verification_message"] == "verified"
    # not the trivial solution: well below the zero filter's ||G_ref||
    assert check["gamma_over_gref"] < 0.5
    poles = np.linalg.eigvals(prob.A_nominal - d.L @ prob.C)
    assert np.max(poles.real) < -15.0 * 0.99
    assert np.max(np.abs(poles)) < 1e5 * 1.01
    # independent interconnection and dense sweep at a few speeds inside the interval
    for om in (BAND[0], 497.5, BAND[1]):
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
    check = verify_mmp(prob, bad, np.linspace(*BAND, 5), nom.A)
    assert not check["poles_in_region"]
    assert not check["verified"]
    worse = replace(small_design, gamma=0.5 * small_design.gamma)  # claims too small a bound
    assert not verify_mmp(prob, worse, np.linspace(*BAND, 11), nom.A)["hinf_bound_holds"]
    # a bound no better than the zero filter's is degenerate, whatever else holds
    g_ref = reference_hinf_norm(prob, small_design)
    trivial = replace(small_design, gamma=g_ref)
    check = verify_mmp(prob, trivial, np.linspace(*BAND, 5), nom.A)
    assert check["degenerate"] and check["hinf_bound_holds"] and not check["verified"]
    assert "degenerate" in check["verification_message"]
    inaccurate = replace(small_design, solver_status="optimal_inaccurate")
    check = verify_mmp(prob, inaccurate, np.linspace(*BAND, 5), nom.A)
    assert check["verified"] and check["verification_margin_rel"] >= -check["verify_rtol"]


def test_reference_norm_is_that_of_the_zero_filter(small, small_design):
    """V = 0 makes xi = -r_ref, so ||G_xi_w|| = ||G_ref||_inf at every speed."""
    from dataclasses import replace

    nom, prob = small
    zero = replace(small_design, V=np.zeros_like(small_design.V))
    A, B, C, D = augmented_system(
        nom.A(500.0), prob.A_nominal, prob.B, prob.C, prob.E_ext, prob.F, prob.Dd,
        zero.L, zero.V, zero.L_ref, zero.V_ref,
    )
    from rotorfdi_bench.detectors.lti import hinf_norm_sweep

    g, _ = hinf_norm_sweep(A, B, C, D, n_grid=600)
    assert g == pytest.approx(reference_hinf_norm(prob, small_design), rel=1e-3)


def test_single_vertex_at_the_nominal_speed_matches_the_reference():
    """Analytical limit: at Omega = Omega_n, L = L*, V = V* gives xi = 0. The LMI finds a
    gamma near 0 (the paper's coordinates with the block-diagonal P of (37) gave
    gamma = ||G_ref||_inf here: they cannot certify the cancellation)."""
    nom, prob = _small_problem([500.0])
    d = design_mmp(prob)
    check = verify_mmp(prob, d, [500.0], nom.A)
    # the central point does not exist numerically here (the storage grows like 1 / gamma:
    # a barrier Hessian of condition ~1e20); the design falls back to the solver's optimum
    # and says so
    assert d.solver_status == "optimal" and check["verified"], check
    assert "error" in d.info["central_point"]
    assert d.gamma < 0.05 * check["gref_hinf"]
    def poles(L):
        z = np.linalg.eigvals(prob.A_nominal - L @ prob.C)
        return z[np.argsort(z.imag)]

    np.testing.assert_allclose(poles(d.L), poles(d.L_ref), rtol=0.02)


def test_whole_range_of_the_small_model_is_reported_degenerate():
    nom, prob = _small_problem([0.0, 1000.0])
    d = design_mmp(prob)
    check = verify_mmp(prob, d, np.linspace(0.0, 1000.0, 11), nom.A)
    assert check["degenerate"] is True and check["verified"] is False
    assert check["gamma_over_gref"] >= 0.999
    assert "degenerate" in check["verification_message"]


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


def test_design_is_unique_under_a_1e12_perturbation(small, small_design):
    """Issue 8: the LMI optimum in gamma alone is flat in (L, V): a 1e-12 change of the
    data moved L by 3e-2, V by 2e-2 and gamma by 5e-4 relative here; with the selection
    term alone (the storage P still free on the optimal face, the solver's stopping point
    deciding) by 7e-6, 5e-6 and 1e-8. The central point (:mod:`.central`) is unique and
    computed to round-off: the design moves like the data, by ~1e-12 (bound 1e-9)."""
    from dataclasses import replace

    nom, prob = small
    rng = np.random.default_rng(np.random.SeedSequence(8))

    def perturbed(M):
        return M * (1.0 + 1e-12 * rng.standard_normal(np.shape(M)))

    prob2 = replace(
        prob,
        A_vertices=[perturbed(A) for A in prob.A_vertices],
        A_nominal=perturbed(prob.A_nominal),
        B=perturbed(prob.B),
        C=perturbed(prob.C),
        E=perturbed(prob.E),
        F=perturbed(prob.F),
    )
    d2 = design_mmp(prob2)
    assert d2.solver_status == "central_point"
    d1 = small_design
    for a, b in ((d1.L, d2.L), (d1.V, d2.V)):
        assert np.abs(b - a).max() <= 1e-9 * np.abs(a).max()
    assert d2.gamma == pytest.approx(d1.gamma, rel=1e-10)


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


#: gamma of the 8-sensor design by the conic route (benchmarks/leaderboard/
#: design_mmp_8sensors.json as published at 5a2d0d7, solver_status central_point)
CONIC_ROUTE_GAMMA_8_SENSORS = 18.82528050016801


@pytest.mark.slow
def test_mmp_detector_8_sensors_cli_json(cold_design_cache, capsys):
    """``rotorfdi-bench design mmp --sensors 8 --json``: verified design with the keys.

    Solved cold (``$ROTORFDI_BENCH_CACHE`` is an empty root); the design then goes to the
    session's shared cache, where ``rotorfdi-bench reproduce`` (same problem) finds it."""
    from rotorfdi_bench.cli.main import main

    assert main(DESIGN_MMP_8) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("design_time_s", "gamma", "solver_status", "verified", "poles_re_im"):
        assert key in info
    assert info["verified"] is True
    assert info["degenerate"] is False and info["gamma"] < 0.999 * info["gref_hinf"]
    assert info["solver_status"] == "central_point"
    assert info["dd_m"] in [row["dd_m"] for row in info["dd_criterion"]]
    assert info["from_cache"] is False
    assert info["pole_max_real"] < -15.0 * 0.99 and info["pole_max_modulus"] < 1e5 * 1.01
    assert info["hinf_max_over_grid"] <= info["gamma"] * 1.01
    assert info["lmi_size"] == 70 and info["n_vertices"] == 2
    # the structured barrier method (issue 14) reaches the central point that the conic
    # route (Clarabel start, Newton on cvxpy's data) found and published at 5a2d0d7
    assert info["central_point"]["method"] == "structured barrier"
    assert info["gamma"] == pytest.approx(CONIC_ROUTE_GAMMA_8_SENSORS, rel=1e-9)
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
    lo, hi = info["speed_range_rad_s"]
    np.testing.assert_allclose([lo, hi], [0.95 * 295.31, 1.05 * 295.31], rtol=1e-12)
    assert info["n_vertices"] == 3
    np.testing.assert_allclose(info["vertices_rad_s"], [lo, (lo + hi) / 2, hi], rtol=1e-12)
    assert info["verified"] is True
    assert info["degenerate"] is False and info["solver_status"] == "central_point"
    # not a near-zero filter: the modelled fault response at the operating speed is of
    # the order of the reference filter's (the degenerate designs had 1e-5..1e-3 of it)
    from rotorfdi_bench.detectors.riccati import modelled_fault_gain

    prob = det.problem_
    A_G = kit.identified_model(295.31)[0]
    args = (prob.A_nominal, A_G, prob.C, prob.F)
    g_mmp = modelled_fault_gain(*args, det.design_.L, det.design_.V, 295.31)
    g_ref = modelled_fault_gain(*args, det.design_.L_ref, det.design_.V_ref, 295.31)
    assert 0.1 < np.linalg.norm(g_mmp) / np.linalg.norm(g_ref) < 10.0
    with pytest.raises(ValueError, match="n_grid"):
        MMPDetector(model="identified", n_grid=1).fit(kit)
    with pytest.raises(ValueError, match="model"):
        MMPDetector(model="magic").fit(kit)


def test_stored_verification_is_reused_only_for_its_own_key(small, tmp_path):
    """A cached entry keeps each passing verification by its key: the same key returns
    the stored result without running the verification (the same dict as the fresh
    one); another key (another grid) runs it once and adds it; an edited stored result
    breaks the entry's tag, so the entry is set aside and recomputed."""
    from rotorfdi_bench.detectors.mmp.cache import cached_verified_design_mmp

    nom, prob = small
    calls = []

    def verifier(points):
        def run(d):
            calls.append(points)
            return verify_mmp(prob, d, np.linspace(BAND[0], BAND[1], points), nom.A)
        return run

    d1, c1, hit1, key = cached_verified_design_mmp(prob, tmp_path, True, verifier(5), "grid5")
    d2, c2, hit2, _ = cached_verified_design_mmp(prob, tmp_path, True, verifier(5), "grid5")
    assert (hit1, hit2) == (False, True) and calls == [5]
    assert c2 == c1 and c1["hinf_bound_holds"] is True and json.dumps(c1)
    np.testing.assert_array_equal(d2.L, d1.L)
    _, c3, hit3, _ = cached_verified_design_mmp(prob, tmp_path, True, verifier(7), "grid7")
    assert hit3 and calls == [5, 7] and c3["verify_grid_points"] >= 7
    _, c4, _, _ = cached_verified_design_mmp(prob, tmp_path, True, verifier(7), "grid7")
    _, c5, _, _ = cached_verified_design_mmp(prob, tmp_path, True, verifier(5), "grid5")
    assert calls == [5, 7] and (c4, c5) == (c3, c1)
    # without a key the verification always runs (cached_design_mmp's contract)
    cached_verified_design_mmp(prob, tmp_path, True, verifier(5), None)
    assert calls == [5, 7, 5]
    # an edited stored verification: the tag no longer matches
    path = tmp_path / f"{key}.npz"
    with np.load(path) as z:
        arrays = dict(z)
    stored = json.loads(str(arrays["verifications"]))
    stored["grid5"]["hinf_max_over_grid"] = 0.0
    arrays["verifications"] = np.array(json.dumps(stored))
    np.savez(path, **arrays)
    with pytest.warns(RuntimeWarning, match="tag mismatch.*recomputed"):
        _, c6, hit6, _ = cached_verified_design_mmp(prob, tmp_path, True, verifier(5), "grid5")
    assert not hit6 and calls == [5, 7, 5, 5] and c6 == c1
