"""Unknown input observer (19)-(25): existence, decoupling, poles, discretisation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from rotorfdi_bench.detectors.estimation import estimate_unknown_input_matrix
from rotorfdi_bench.detectors.uio import (
    check_uio_existence,
    default_estimation_speeds,
    design_uio,
    place_free_modes,
)
from rotorfdi_bench.episodes.designkit import DesignKit


@pytest.fixture(scope="module")
def kit8():
    return DesignKit("paper-8sensor")


@pytest.fixture(scope="module")
def design8(kit8):
    A, B, C = kit8.zero_speed_model()
    est = estimate_unknown_input_matrix(kit8, default_estimation_speeds(kit8))
    return A, B, C, est.E, design_uio(A, B, C, est.E)


def test_decoupling_condition(design8):
    A, B, C, E, d = design8
    # (21) in the original coordinates: the design works in scaled ones, undo them
    assert np.linalg.norm(d.T @ d.E, 2) <= 1e-9 * np.linalg.norm(d.E, 2)
    assert d.decoupling_error() <= 1e-9
    # T = I - HC and K = K1 + F H (22), (24)
    np.testing.assert_allclose(d.T, np.eye(16) - d.H @ d.C, atol=1e-12)
    np.testing.assert_allclose(d.K, d.K1 + d.F @ d.H, rtol=1e-10, atol=1e-10 * np.abs(d.K).max())


def test_observer_stable_and_poles_as_placed(design8):
    A, B, C, E, d = design8
    lam_F = np.linalg.eigvals(d.F)
    assert np.max(lam_F.real) < 0
    # paper rule: plant poles with 10x the real part, same imaginary part
    lam_A = np.linalg.eigvals(A)
    target = 10 * lam_A.real + 1j * lam_A.imag
    for z in target:
        assert np.min(np.abs(lam_F - z)) <= 1e-6 * abs(z)


def test_residual_of_input_in_span_E_decays_to_zero(design8):
    """Plant x' = A x + E d with a sinusoidal d and a random initial state, residual
    generator started at zero state: the residual must decay as e^{F t} to numerical zero.
    The combined autonomous system [x; xi; x_d] is propagated exactly with expm
    (independent of the generator's discretisation)."""
    A, B, C, E, d = design8
    gen = d.residual_generator(1e-4)  # (balanced) realisation r = C_r xi + D_y y
    # the design lives in scaled coordinates x_s = s * x; build the plant there too
    s = np.sqrt(np.abs(np.diag(-A[8:, :8])))
    scale = np.concatenate([s, np.ones(8)])
    As = scale[:, None] * A / scale[None, :]
    Es, Cs = d.E, d.C
    q = Es.shape[1]
    om = 350.0
    Ad = np.kron(np.array([[0.0, om], [-om, 0.0]]), np.eye(q))
    n = 16
    M = np.zeros((2 * n + 2 * q, 2 * n + 2 * q))
    M[:n, :n] = As
    M[:n, 2 * n : 2 * n + q] = Es
    M[n : 2 * n, :n] = gen.B_y @ Cs
    M[n : 2 * n, n : 2 * n] = gen.A
    M[2 * n :, 2 * n :] = Ad
    rng = np.random.default_rng(0)
    state = np.concatenate([rng.standard_normal(n), np.zeros(n), rng.standard_normal(2 * q)])

    def residual(st):
        y = Cs @ st[:n]
        return gen.C_r @ st[n : 2 * n] + gen.D_y @ y

    r0 = residual(state)
    Phi = sla.expm(M * 1e-3)
    ymax = np.abs(Cs @ state[:n]).max()
    for _ in range(2000):  # 2 s: slowest pole -24.5 /s -> e^-49
        state = Phi @ state
        ymax = max(ymax, np.abs(Cs @ state[:n]).max())
    r_end = residual(state)
    assert np.abs(r0).max() > 1e-3 * ymax  # the test starts away from zero
    # numerical zero: the pole-placed UIO gains span ~12 decades (weakly observable
    # zero modes of TA with 1 % modal damping), so the floor is ~1e-8 of the output
    assert np.abs(r_end).max() <= 1e-7 * ymax
    assert np.abs(r_end).max() <= 1e-6 * np.abs(r0).max()


def test_fault_is_not_decoupled(kit8, design8):
    """The disc fault input is outside span(E): its residual gain is clearly nonzero."""
    A, B, C, E, d = design8
    F = kit8.fault_input("left")
    scale = np.concatenate([np.sqrt(np.abs(np.diag(-A[8:, :8]))), np.ones(8)])
    Fs = scale[:, None] * F
    gen = d.residual_generator(1e-4)
    om = 600.0
    As = scale[:, None] * A / scale[None, :]
    Yf = d.C @ np.linalg.solve(1j * om * np.eye(16) - As, Fs)
    Ye = d.C @ np.linalg.solve(1j * om * np.eye(16) - As, d.E)
    Rf = gen.gain_from_y(om) @ Yf
    Re = gen.gain_from_y(om) @ Ye
    assert np.linalg.norm(Re) <= 1e-8 * np.linalg.norm(Ye)
    assert np.linalg.norm(Rf) >= 1e-2 * np.linalg.norm(Yf)


def test_discretised_generator_matches_continuous_gain(design8):
    """Triangle-hold discretisation: steady-state response to a sampled sinusoid equals the
    continuous gain up to O((Omega T)^2)."""
    A, B, C, E, d = design8
    gen = d.residual_generator(1e-4)
    filt = gen.filter
    om, dt = 300.0, 1e-4
    rng = np.random.default_rng(2)
    Y = rng.standard_normal(8) + 1j * rng.standard_normal(8)
    t = np.arange(6000) * dt
    y = (Y[None, :] * np.exp(1j * om * t)[:, None]).real
    v = np.hstack([np.zeros((t.size, 2)), y])
    filt.reset()
    r = filt.process(v)
    tail = slice(4000, None)
    basis = np.column_stack([np.cos(om * t[tail]), np.sin(om * t[tail])])
    coef = np.linalg.lstsq(basis, r[tail], rcond=None)[0]
    R_sim = coef[0] - 1j * coef[1]
    R_cont = gen.gain_from_y(om) @ Y
    assert np.linalg.norm(R_sim - R_cont) <= 1e-3 * np.linalg.norm(R_cont)


def test_block_processing_is_exact(design8):
    A, B, C, E, d = design8
    gen = d.residual_generator(1e-4)
    rng = np.random.default_rng(3)
    v = rng.standard_normal((900, 10))
    gen.filter.reset()
    whole = gen.filter.process(v)
    gen.filter.reset()
    parts = [gen.filter.process(v[a:b]) for a, b in ((0, 1), (1, 100), (100, 101), (101, 900))]
    # block lifting groups the sums by block: equal to rounding, not bit for bit
    np.testing.assert_allclose(np.vstack(parts), whole, rtol=0, atol=1e-12 * np.abs(whole).max())


def test_existence_rank_condition_fails_with_too_few_sensors():
    kit4 = DesignKit("testrig-4sensor")
    A, B, C = kit4.zero_speed_model()
    rng = np.random.default_rng(0)
    E = np.vstack([rng.standard_normal((8, 6)), np.zeros((8, 6))])
    with pytest.raises(ValueError, match=r"rank\(CE\)"):
        design_uio(A, B, C, E)


def test_existence_detectability_condition():
    # x1 unstable and invisible once d is decoupled: (C, TA) not detectable
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    C = np.array([[0.0, 1.0]])
    E = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="not detectable"):
        check_uio_existence(A, C, E)
    # a stable invisible mode is fine
    check_uio_existence(np.diag([-1.0, -1.0]), C, E)


def test_user_poles_and_validation(design8):
    A, B, C, E, d = design8
    lam = np.linalg.eigvals(A)
    poles = 5 * lam.real + 1j * lam.imag
    d2 = design_uio(A, B, C, E, poles=poles)
    got = np.linalg.eigvals(d2.F)
    for z in poles:
        assert np.min(np.abs(got - z)) <= 1e-6 * abs(z)
    with pytest.raises(ValueError, match="poles must hold"):
        design_uio(A, B, C, E, poles=poles[:4])
    with pytest.raises(ValueError, match="negative real"):
        design_uio(A, B, C, E, poles=-poles)


def test_partial_placement_keeps_far_left_poles():
    """Kept eigenvalues stay exactly where they are; the others go to the targets."""
    rng = np.random.default_rng(4)
    lam = np.array([-1e4 + 50j, -1e4 - 50j, -3 + 20j, -3 - 20j, 0.5, -2.0])
    Q = np.linalg.qr(rng.standard_normal((6, 6)))[0]
    D = np.zeros((6, 6))
    D[0:2, 0:2] = [[-1e4, 50], [-50, -1e4]]
    D[2:4, 2:4] = [[-3, 20], [-20, -3]]
    D[4, 4], D[5, 5] = 0.5, -2.0
    Acl = Q @ D @ Q.T
    C = rng.standard_normal((3, 6))
    target = np.array([-30 + 20j, -30 - 20j, -40.0, -50.0])
    K1 = place_free_modes(Acl, C, lambda re, im: re < -5e3, target)[0]
    got = np.linalg.eigvals(Acl - K1 @ C)
    for z in np.concatenate([lam[:2], target]):
        assert np.min(np.abs(got - z)) <= 1e-6 * abs(z)
    assert np.sort(np.abs(lam))[0] > 0  # sanity of the construction


def _isotropic_with_far_left_pair(seed: int = 2):
    """Modal-form pair (A, C): repeated (isotropic) pairs plus one far-left pair, n = 12."""
    from rotorfdi_bench.detectors.numerics import modal_pairs

    rng = np.random.default_rng(seed)
    n = 12
    A = np.zeros((n, n))
    blocks = [(40.0, 0.8), (40.0, 0.8), (90.0, 1.8), (90.0, 1.8), (150.0, 3.0),
              (1.2e4, 2.0e4)]  # (w, 2 sigma): the last pair at -1e4 +- 6.6e3 i
    for (i, j), (w, two_sigma) in zip(modal_pairs(n), blocks, strict=True):
        A[i, j], A[j, i], A[j, j] = w, -w, -two_sigma
    return A, rng.standard_normal((3, n))


def test_partial_placement_with_repeated_poles_is_canonical():
    """Kept far-left pair + repeated free poles: K1 is a smooth function of (A, C) (the
    Schur basis of the free part rotated inside repeated pairs: K1 moved by ~100 %), and
    the error coordinates reproduce F = A - K1 C."""
    from rotorfdi_bench.detectors.numerics import modal_pairs

    A, C = _isotropic_with_far_left_pair()
    lam = np.linalg.eigvals(A)
    free = lam[lam.real > -5e3]
    target = 10 * free.real + 1j * free.imag
    keep = lambda re, im: re < -5e3  # noqa: E731
    K1, co = place_free_modes(A, C, keep, target, modal_pairs(12))
    got = np.linalg.eigvals(A - K1 @ C)
    for z in np.concatenate([lam[lam.real < -5e3], target]):
        assert np.min(np.abs(got - z)) <= 1e-8 * abs(z)
    np.testing.assert_allclose(co.S @ co.S_inv, np.eye(12), atol=1e-10)
    F = A - K1 @ C
    np.testing.assert_allclose(co.S @ F @ co.S_inv, co.F, atol=1e-8 * np.abs(co.F).max())
    np.testing.assert_allclose(co.S @ K1, co.SK1, atol=1e-8 * np.abs(co.SK1).max())
    rng = np.random.default_rng(0)
    for _ in range(3):
        A2 = A * (1 + 1e-12 * rng.standard_normal(A.shape))
        C2 = C * (1 + 1e-12 * rng.standard_normal(C.shape))
        K2 = place_free_modes(A2, C2, keep, target, modal_pairs(12))[0]
        assert np.linalg.norm(K2 - K1) <= 1e-8 * np.linalg.norm(K1)


def test_uio_detector_fits_on_kit(kit8):
    from rotorfdi_bench.detectors import get_detector

    # the design is under test here; a global evaluation keeps the fit short
    det = get_detector("uio", evaluator__n_calibration=2, evaluator__normalisation="global").fit(
        kit8
    )
    info = det.design_info_
    assert info["n_directions"] == 6 and info["verified"] is True
    assert info["rank_CE"] == info["rank_E"] == 6
    assert np.isfinite(det.threshold_) and det.threshold_ > 0
    # discrete observer poles inside the unit circle
    assert np.max(np.abs(det.generator_.filter.poles_discrete)) < 1.0


def test_degenerate_uio_without_free_outputs_is_rejected():
    kit4 = DesignKit("testrig-4sensor")
    A, B, C = kit4.zero_speed_model()
    rng = np.random.default_rng(1)
    E = np.vstack([rng.standard_normal((4, 4)), np.zeros((12, 4))])  # rank(CE) = 4 = p
    with pytest.raises(ValueError, match="identically zero"):
        design_uio(A, B, C, E)
