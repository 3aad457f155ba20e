"""Baselines: Kalman observer, synchronous 1x signal analysis, speed-scheduled oracle."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from rotorfdi_bench.detectors.estimation import input_basis
from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
from rotorfdi_bench.detectors.observer import ObserverDetector, kalman_gain
from rotorfdi_bench.detectors.oracle import OracleDetector
from rotorfdi_bench.detectors.signal import SignalDetector, lowpass_bank, synchronous_phasor
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.recording import Recording
from rotorfdi_bench.episodes.scenario import get_scenario


@pytest.fixture(scope="module")
def kit():
    return DesignKit("quick")


def test_kalman_gain_matches_direct_riccati(kit):
    A, B, C = kit.zero_speed_model()
    L = kalman_gain(A, C, 1.0, 1e-7)
    S = input_basis(16, "force")
    Y = sla.solve_continuous_are(A.T, C.T, S @ S.T, 1e-14 * np.eye(C.shape[0]))
    L_ref = Y @ C.T / 1e-14
    np.testing.assert_allclose(L, L_ref, rtol=1e-4, atol=1e-6 * np.abs(L_ref).max())
    assert np.max(np.linalg.eigvals(A - L @ C).real) < 0


def test_synchronous_phasor_recovers_amplitude_and_phase():
    t = np.arange(3000) / 10000.0
    phi = 250.0 * t + 0.3
    Y = np.array([2e-5 * np.exp(0.7j), 5e-6 * np.exp(-2.0j)])
    y = (Y[None, :] * np.exp(1j * phi)[:, None]).real
    # 3000 samples = 11.9 revolutions: mean-based demodulation has a small leakage
    np.testing.assert_allclose(synchronous_phasor(y, phi), Y, rtol=2e-2)
    n_rev = int(phi[-1] // (2 * np.pi) - phi[0] // (2 * np.pi)) - 1
    k = int(np.searchsorted(phi, phi[0] + 2 * np.pi * n_rev))
    np.testing.assert_allclose(synchronous_phasor(y[:k], phi[:k]), Y, rtol=2e-3)


def test_observer_residual_is_small_for_exact_model_data(kit):
    """Noise-free data of the zero-speed model itself (free response): the Kalman residual
    decays, since the model is exact."""
    det = ObserverDetector(evaluator=ResidualEvaluator(n_calibration=2)).fit(kit)
    A, B, C = kit.zero_speed_model()
    fs = kit.sample_rate_hz
    n = 6000
    rng = np.random.default_rng(0)
    x0 = np.concatenate([rng.standard_normal(8) * 1e-5, np.zeros(8)])
    Phi = sla.expm(A / fs)
    xs = [x0]
    for _ in range(n - 1):
        xs.append(Phi @ xs[-1])
    y = np.array(xs) @ C.T
    rec = Recording(fs, y, np.zeros(n), np.zeros(n), np.zeros((n, 2)), kit.sensor_names)
    r = det.score(rec).residuals
    assert np.abs(r[-1000:]).max() < 1e-3 * np.abs(y).max()
    assert np.abs(r[:50]).max() > 10 * np.abs(r[-1000:]).max()


def test_signal_detector_reference_and_fault(kit):
    det = SignalDetector(
        n_reference_speeds=6,
        n_reference_draws=2,
        evaluator=ResidualEvaluator(n_calibration=3),
    ).fit(kit)
    # constant-speed scenario: one reference speed, all recordings pooled there
    assert det.reference_phasors_.shape == (1, kit.n_sensors)
    assert det.reference_spread_.shape == (1, kit.n_sensors)
    sc = get_scenario("quick")
    # replaying a reference recording: the demodulated phasor stays at that recording's
    # phasor (2x ripple through the 5 Hz low-pass only), i.e. the un-normalised residual
    # sigma_P * r equals P_draw - P_ref
    om = float(det.reference_speeds_rad_s_[0])
    # (a longer recording of the same draw: the demodulator starts at P_ref and settles)
    rec = kit.fault_free_recording(om, duration_s=0.6, seed=0)
    P = synchronous_phasor(rec.y[3000:], rec.angle_rad[3000:])
    r = det.score(rec).residuals
    p = kit.n_sensors
    z = (r[:, :p] + 1j * r[:, p:]) * det.reference_spread_[0]
    ref = np.abs(det.reference_phasors_[0]).max()
    assert np.abs(z[3000:] - (P - det.reference_phasors_[0])).max() < 0.05 * ref
    assert np.abs(P - det.reference_phasors_[0]).max() > 0.05 * ref  # not trivially 0
    # the disc fault changes the 1x phasor (amplitude and phase)
    healthy = make_episode(sc, 11, {"fault_type": "none"})
    faulty = make_episode(sc, 11, {"fault_type": "disc_unbalance", "onset_s": 0.2})
    rh = det.score(healthy.without_truth()).residuals[3500:]
    rf = det.score(faulty.without_truth()).residuals[3500:]
    # same rig: the difference is the fault's 1x change, in units of the healthy
    # rig-to-rig spread sigma_P (the documented limitation: comparable to 1 at 47 Hz)
    change = np.sqrt(np.mean((rf - rh) ** 2))
    assert 0.2 < change < 2.0


def test_oracle_identifies_the_unbalance_forcing(kit):
    """E_u from fault-free phasors reproduces the healthy steady-state outputs."""
    # the quick kit runs at one speed; identify over a band so that E_u is determined
    det = OracleDetector(
        speed_step_rad_s=4.0,
        gain_grid_points=4,
        evaluator=ResidualEvaluator(n_calibration=2),
        identification_speeds_hz=[30.0, 40.0, 47.0, 55.0, 65.0],
    ).fit(kit)
    nom = kit.nominal_model()
    for om in (220.0, 330.0):
        rec = kit.fault_free_recording(om, duration_s=0.3, seed=3)
        Y = synchronous_phasor(rec.y, rec.angle_rad)
        X = np.linalg.solve(1j * om * np.eye(16) - nom.A(om), det.E_u_ @ np.array([1, -1j])) * om**2
        # model mismatch (nominal 8 modes vs perturbed 16-mode truth) limits the match
        assert np.linalg.norm(nom.C @ X - Y) < 0.2 * np.linalg.norm(Y)
    assert det.design_info_["max_pole_real"] < 0


def test_baseline_parameter_validation(kit):
    with pytest.raises(ValueError, match="force_noise"):
        ObserverDetector(force_noise=0.0).fit(kit)
    with pytest.raises(ValueError, match="demod_cutoff_hz"):
        SignalDetector(demod_cutoff_hz=-1.0).fit(kit)
    with pytest.raises(ValueError, match="speed_step_rad_s"):
        OracleDetector(speed_step_rad_s=0.0).fit(kit)
    with pytest.raises(ValueError, match="n_reference_draws"):
        SignalDetector(n_reference_draws=1).fit(kit)
    with pytest.raises(ValueError, match="n_scale_speeds"):
        OracleDetector(speed_step_rad_s=4.0, gain_grid_points=4, n_scale_speeds=0).fit(kit)


def _lfilter_extended(b, a, x, zi):
    """lfilter(b, a, x, axis=0, zi=zi) (transposed direct form II) in numpy.longdouble."""
    b, a = (np.asarray(c, dtype=np.longdouble) / np.longdouble(a[0]) for c in (b, a))
    x = np.asarray(x, dtype=np.longdouble)
    z = np.array(zi, dtype=np.longdouble)
    out = np.empty_like(x)
    for j in range(x.shape[0]):
        out[j] = b[0] * x[j] + z[0]
        z[0] = b[1] * x[j] - a[1] * out[j] + z[1]
        z[1] = b[2] * x[j] - a[2] * out[j]
    return out


def test_signal_residual_is_the_complex_formulation():
    """The real-arithmetic generator (one lifted low-pass of P - P_ref) against the complex
    formula P = LPF{2 y e^{-i phi}}, r = (P - LPF{P_ref(Omega)}) / sigma_P written out with
    numpy's complex arithmetic and lfilter, streamed in uneven frames: equal to the same
    formula in extended precision to 1e-10 of the largest residual, and at least as
    accurate as its float64 evaluation (whose two filtered parts, each of the size of
    the phasor, cancel in the difference; not bit for bit)."""
    from scipy.signal import butter, lfilter, lfilter_zi

    rec = make_episode("runup", 3)  # variable speed: the reference table is interpolated
    det = SignalDetector()  # the learned attributes the generator reads, set directly
    det.b_, det.a_ = butter(2, 5.0 / (0.5 * rec.sample_rate_hz))
    det.zi0_ = lfilter_zi(det.b_, det.a_)
    det.lowpass_ = lowpass_bank(det.b_, det.a_)
    rng = np.random.default_rng(0)
    det.reference_speeds_rad_s_ = np.array([50.0, 300.0, 600.0, 950.0])
    det.reference_phasors_ = 1e-5 * (rng.standard_normal((4, 8)) + 1j * rng.standard_normal((4, 8)))
    det.reference_spread_ = 1e-6 * (1.0 + rng.random((4, 8)))
    n = 4000
    sp, ref, spread = (det.reference_speeds_rad_s_, det.reference_phasors_,
                       det.reference_spread_)
    om = rec.speed_rad_s[:n]
    P_ref = np.array([np.interp(om, sp, ref[:, j].real) + 1j * np.interp(om, sp, ref[:, j].imag)
                      for j in range(ref.shape[1])]).T
    sig = np.array([np.interp(om, sp, spread[:, j]) for j in range(ref.shape[1])]).T
    zi = det.zi0_[:, None] * P_ref[0][None, :]
    prod = 2.0 * rec.y[:n] * np.exp(-1j * rec.angle_rad[:n])[:, None]
    ph = lfilter(det.b_, det.a_, prod.real, axis=0, zi=zi.real)[0] + 1j * lfilter(
        det.b_, det.a_, prod.imag, axis=0, zi=zi.imag)[0]
    pr = lfilter(det.b_, det.a_, P_ref.real, axis=0, zi=zi.real)[0] + 1j * lfilter(
        det.b_, det.a_, P_ref.imag, axis=0, zi=zi.imag)[0]
    z = (ph - pr) / sig
    expected = np.hstack([z.real, z.imag])
    # the same formula in extended precision: the reference of both float64 evaluations
    phase = np.asarray(rec.angle_rad[:n], dtype=np.longdouble)
    y_l = np.asarray(rec.y[:n], dtype=np.longdouble)
    parts_l = [2 * y_l * np.cos(phase)[:, None], -2 * y_l * np.sin(phase)[:, None]]
    z_l = [
        _lfilter_extended(det.b_, det.a_, part, zi_part[None, :] * det.zi0_[:, None])
        - _lfilter_extended(det.b_, det.a_, ref_part, zi_part[None, :] * det.zi0_[:, None])
        for part, ref_part, zi_part in (
            (parts_l[0], P_ref.real, P_ref[0].real), (parts_l[1], P_ref.imag, P_ref[0].imag)
        )
    ]
    exact = (np.hstack(z_l) / np.hstack([sig, sig])).astype(float)
    det._generator_reset()
    edges = [0, 1, 700, 1500, 1501, 4000]
    got = np.vstack([det._generator_process(rec.frame(a, b))
                     for a, b in zip(edges[:-1], edges[1:], strict=True)])
    peak = np.abs(exact).max()
    err_got = np.abs(got - exact).max() / peak
    err_float64_formula = np.abs(expected - exact).max() / peak
    assert err_got <= 1e-10
    assert err_got <= max(err_float64_formula, 1e-13)
