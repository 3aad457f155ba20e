"""Fault physics of the truth model: breathing crack, coupling misalignment, rotor-stator rub.

References used by the tests (independent of the code under test where possible):
- crack: the sub-critical resonances are where the 2x and 3x lines cross the forward
  whirl branch, from the Hermitian pencil ``K v = w^2 (M - i G / n) v`` (n x crossing);
  without disc gyroscopics that is half and a third of the first critical speed
  (``physics.campbell.critical_speeds``); the steady-state harmonic balance is checked
  against the time integration; exact section properties at half depth.
- misalignment: the exact frequency response of each harmonic versus the time integration
  and its spectrum;
- rub: ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11) on the same equations, energy
  conservation of the frictionless undamped contact (closed-form contact potential), the
  energy balance with friction and damping, and the penetration bound.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.special import spence

from rotorfdi_bench.physics.campbell import critical_speeds, whirl_direction
from rotorfdi_bench.physics.components import Unbalance
from rotorfdi_bench.physics.rig import PAPER_RIG_GEOMETRY, paper_rig_config
from rotorfdi_bench.physics.statespace import modal_state_space
from rotorfdi_bench.sim.crack import (
    BreathingCrack,
    CrackForce,
    CrackHarmonicBalance,
    crack_stiffness_loss,
)
from rotorfdi_bench.sim.misalignment import (
    CouplingMisalignment,
    MisalignmentForce,
    misalignment_steady_state,
)
from rotorfdi_bench.sim.nonlinear import UnbalanceForce, constant_speed, simulate_forced
from rotorfdi_bench.sim.rub import RotorStatorRub, RubForce

MID_SPAN_M = 0.16


def _model(n_modes=8, no_disc_gyro=False, damping=0.01):
    cfg = paper_rig_config(4, modal_damping_ratio=damping)
    if no_disc_gyro:
        cfg = cfg.replace(discs=tuple(dataclasses.replace(d, polar_inertia_kg_m2=0.0)
                                      for d in cfg.discs))
    return modal_state_space(cfg.build(), n_modes)


def _harmonic(y, angle, k):
    """Amplitude of the k x component of y over whole revolutions (angle-synchronous DFT)."""
    return abs(2.0 * np.mean(y * np.exp(-1j * k * angle))) if k else abs(np.mean(y))


def _speed(fs, samples_per_rev):
    """A speed (rad/s) with a whole number of samples per revolution (leakage-free DFT)."""
    return 2 * np.pi * fs / samples_per_rev


def _whole_revolutions(result, samples_per_rev):
    n = (result.y.shape[0] - 1) // samples_per_rev * samples_per_rev
    return result.y[-n:], result.angle_rad[-n:]


# -- crack ---------------------------------------------------------------------------------
def test_crack_section_losses():
    # half depth: the remaining half disc has I_eta = I_0 / 2 exactly (about its diameter)
    d_xi, d_eta = crack_stiffness_loss(0.5)
    assert d_eta == pytest.approx(0.5, abs=1e-12)
    # parallel-axis theorem on the half disc: I_xi = (pi/8 - 8/(9 pi)) R^4
    assert d_xi == pytest.approx(1 - (math.pi / 8 - 8 / (9 * math.pi)) / (math.pi / 4), abs=1e-12)
    assert crack_stiffness_loss(0.0) == (0.0, 0.0)
    losses = [crack_stiffness_loss(m) for m in (0.1, 0.2, 0.3, 0.4)]
    assert all(a[0] < b[0] and a[1] < b[1] for a, b in zip(losses, losses[1:], strict=False))
    with pytest.raises(ValueError, match="depth_ratio"):
        BreathingCrack(0.1, 0.95)


def _forward_crossing(rotor, n):
    """Lowest speed (rad/s) where the n x line meets a forward whirl frequency (undamped)."""
    mu, vec = sla.eigh(rotor.M - 1j * rotor.G / n, rotor.K)
    return min(1 / math.sqrt(m) / n for m, v in zip(mu, vec.T, strict=True)
               if m > 0 and whirl_direction(v) == 1)


def _peak_speed(hb, harmonic, centre, halfwidth=0.05, n=41):
    speeds = np.linspace(centre * (1 - halfwidth), centre * (1 + halfwidth), n)
    amps = [hb.output_amplitudes(w)[harmonic, 0] for w in speeds]
    i = int(np.argmax(amps))
    assert 0 < i < n - 1, "peak at the edge of the search window"
    return speeds[i], amps[i]


@pytest.mark.slow
@pytest.mark.parametrize("no_disc_gyro", [True, False])
def test_crack_subcritical_resonances(no_disc_gyro):
    """2x peak at the 2x forward crossing (= half the first critical speed without disc
    gyroscopics) within 2 %, 3x peak likewise at a third."""
    ss = _model(no_disc_gyro=no_disc_gyro)
    hb = CrackHarmonicBalance(ss, BreathingCrack(MID_SPAN_M, 0.3, 0.4), n_harmonics=6)
    rotor = ss.rotor
    for n in (2, 3):
        ref = _forward_crossing(rotor, n)
        peak, _ = _peak_speed(hb, n, ref)
        assert abs(peak / ref - 1) < 0.02, (n, peak, ref)
        if no_disc_gyro:
            crit = critical_speeds(rotor)[0]
            assert abs(peak / (crit / n) - 1) < 0.02, (n, peak, crit / n)


def test_crack_harmonics_vanish_with_zero_depth():
    ss = _model()
    for depth in (0.0, 0.2):
        amps = CrackHarmonicBalance(ss, BreathingCrack(MID_SPAN_M, depth), 6).output_amplitudes(
            120.0)
        if depth == 0.0:
            assert np.all(amps == 0.0)
        else:
            assert amps[2].max() > 1e-8 and amps[3].max() > 1e-10


def test_crack_time_integration_matches_harmonic_balance():
    """From the periodic orbit, RK4 stays on it: 1x, 2x, 3x amplitudes within 1e-3."""
    ss = _model()
    crack = BreathingCrack(MID_SPAN_M, 0.3, 0.4)
    fs, per_rev = 4000.0, 193
    speed = _speed(fs, per_rev)  # 130.2 rad/s
    hb = CrackHarmonicBalance(ss, crack, n_harmonics=8)
    X = hb.states(speed)
    x0 = X.sum(axis=0).real  # phi = 0 at t = 0
    res = simulate_forced(ss, [CrackForce(ss, crack)], fs, 1200, constant_speed(speed),
                          x0=x0, substeps=4)
    y, angle = _whole_revolutions(res, per_rev)
    ref = hb.output_amplitudes(speed)
    for k in (1, 2, 3):
        got = _harmonic(y[:, 0], angle, k)
        assert got == pytest.approx(ref[k, 0], rel=1e-3), k
    assert ref[2, 0] > 10 * ref[4, 0]  # 2x dominates the higher harmonics near 1/2 critical


# -- misalignment ---------------------------------------------------------------------------
def test_misalignment_spectrum_and_scaling():
    ss = _model()
    fs, per_rev = 4000.0, 125
    speed = _speed(fs, per_rev)  # 201 rad/s
    mis = CouplingMisalignment(PAPER_RIG_GEOMETRY.shaft_length_m, delta_m=50e-6,
                               alpha_rad=2e-3, psi_rad=0.7)
    X = misalignment_steady_state(ss, mis, speed)
    x0 = sum(X.values()).real
    res = simulate_forced(ss, [MisalignmentForce(ss, mis)], fs, 1000, constant_speed(speed),
                          x0=x0, substeps=4)
    y, angle = _whole_revolutions(res, per_rev)
    for s in range(ss.n_outputs):
        pred = {n: abs(ss.C[s] @ X[n]) for n in (0, 1, 2)}
        for n in (1, 2):
            assert _harmonic(y[:, s], angle, n) == pytest.approx(pred[n], rel=1e-6)
        assert _harmonic(y[:, s], angle, 0) == pytest.approx(pred[0], rel=1e-6)
        for n in (3, 4, 5):  # the model has no 3x or higher
            assert _harmonic(y[:, s], angle, n) < 1e-6 * pred[2]
    # the 2x amplitude is linear in the misalignment and in eps2; no eps2, no 2x
    amp2 = lambda m: np.abs(ss.C @ misalignment_steady_state(ss, m, speed)[2])  # noqa: E731
    base = amp2(mis)
    np.testing.assert_allclose(amp2(dataclasses.replace(mis, delta_m=100e-6, alpha_rad=4e-3)),
                               2 * base, rtol=1e-12)
    np.testing.assert_allclose(amp2(dataclasses.replace(mis, eps2=0.15)), base / 2, rtol=1e-12)
    assert np.all(amp2(dataclasses.replace(mis, eps2=0.0)) == 0.0)
    with pytest.raises(ValueError, match="alpha_rad"):
        CouplingMisalignment(0.32, alpha_rad=0.5)
    with pytest.raises(ValueError, match="not a node"):
        MisalignmentForce(ss, CouplingMisalignment(0.1234, delta_m=1e-5))


# -- rub --------------------------------------------------------------------------------------
RUB = RotorStatorRub(MID_SPAN_M, 40e-6, contact_stiffness_n_m=2e6, friction_coefficient=0.2)


def _rub_run(ss, rub, substeps, n=1500, fs=5000.0, speed=290.0):
    unb = UnbalanceForce(ss, [Unbalance(PAPER_RIG_GEOMETRY.left_disc_position_m, 30e-6)])
    rf = RubForce(ss, rub)
    res = simulate_forced(ss, [unb, rf], fs, n, constant_speed(speed), substeps=substeps)
    return res, unb, rf


def test_rub_matches_solve_ivp():
    """Near the first critical speed the orbit hits the stator; RK4 (16 steps per sample)
    agrees with DOP853 at rtol 1e-11 to 2e-6 of the largest output (measured 6e-7; 4 and 8
    steps give 1.6e-4 and 9.7e-6: fourth order)."""
    ss = _model()
    speed, fs, n = 290.0, 5000.0, 1500
    res, unb, rf = _rub_run(ss, RUB, 16, n, fs, speed)
    rot = constant_speed(speed)

    def rhs(t, x):
        a, s = rot(t)
        return ss.A(s) @ x + unb(t, a, s, x) + rf(t, a, s, x)

    sol = solve_ivp(rhs, (0.0, (n - 1) / fs), np.zeros(ss.n_states), method="DOP853",
                    rtol=1e-11, atol=1e-15, t_eval=res.t_s)
    assert sol.status == 0
    y_ref = sol.y.T @ ss.C.T
    assert np.abs(res.y - y_ref).max() < 2e-6 * np.abs(y_ref).max()
    d = np.array([rf.relative_motion(x)[0] for x in res.x])
    assert np.hypot(*d.T).max() > RUB.clearance_m  # the contact was active


def test_rub_penetration_follows_the_impact_law_of_a_linear_contact_spring():
    """The orbit strikes the stator: for an impact on a linear contact spring k_c the
    peak penetration scales as k_c^-1/2 and the peak contact force as k_c^1/2 (the
    rotor's kinetic energy at contact goes into k_c pen^2 / 2). Ten times the stiffness:
    penetration x 0.316 and force x 3.16 (measured 0.318 and 3.19), and the penetration
    stays small against the clearance. (Replaces a bound pen <= F_n,max / k_c, which the
    softplus law satisfies identically: it could not fail.)"""
    ss = _model()
    pens, forces = [], []
    for k_c in (2e6, 2e7):
        rub = dataclasses.replace(RUB, contact_stiffness_n_m=k_c)
        res, _, rf = _rub_run(ss, rub, 16, n=1000)
        d = np.array([rf.relative_motion(x)[0] for x in res.x])
        r = np.hypot(*d.T)
        assert (r > rub.clearance_m).sum() > 50  # in contact for a while
        fn = np.array([np.hypot(*rub.contact_force(di, np.zeros(2), 0.0)) for di in d])
        pens.append((r - rub.clearance_m).max())
        forces.append(fn.max())
    assert pens[1] / pens[0] == pytest.approx(10**-0.5, rel=0.05)
    assert forces[1] / forces[0] == pytest.approx(10**0.5, rel=0.05)
    assert pens[1] < 0.1 * RUB.clearance_m


def _energy(ss, x):
    half = ss.n_states // 2
    K = -ss.A0[half:, :half]
    return 0.5 * x[half:] @ x[half:] + 0.5 * x[:half] @ (0.5 * (K + K.T)) @ x[:half]


def test_rub_frictionless_undamped_contact_conserves_energy():
    """No damping, no friction, spinning (gyroscopic forces do no work): kinetic + strain +
    contact potential U = -k_c eps^2 Li2(-e^{(r-c)/eps}) stays constant while the rotor
    bounces on the stator."""
    ss = _model(damping=0.0)
    rub = dataclasses.replace(RUB, friction_coefficient=0.0)
    rf = RubForce(ss, rub)
    half = ss.n_states // 2
    x0 = np.zeros(ss.n_states)
    # initial velocity: 0.05 m/s at the rub station along x (through the modal basis)
    x0[half:] = np.linalg.lstsq(rf.C_pos, np.array([0.05, 0.0]), rcond=None)[0]
    res = simulate_forced(ss, [rf], 20000.0, 2000, constant_speed(500.0), x0=x0, substeps=4)
    eps, c = rub.epsilon_m, rub.clearance_m

    def total(x):
        d, _ = rf.relative_motion(x)
        p = (math.hypot(*d) - c) / eps
        return _energy(ss, x) - rub.contact_stiffness_n_m * eps**2 * spence(1 + math.exp(p))

    e = np.array([total(x) for x in res.x])
    r = np.array([math.hypot(*rf.relative_motion(x)[0]) for x in res.x])
    assert r.max() > c  # contacts happened
    assert np.abs(e - e[0]).max() < 1e-6 * e[0]


def test_rub_energy_balance_with_friction_and_damping():
    """E(T) - E(0) equals the work of unbalance and contact minus the damping dissipation."""
    ss = _model()
    fs = 40000.0
    res, unb, rf = _rub_run(ss, RUB, 2, n=4000, fs=fs)
    half = ss.n_states // 2
    D = -ss.A0[half:, half:]
    power = []
    for t, a, s, x in zip(res.t_s, res.angle_rad, res.speed_rad_s, res.x, strict=True):
        v = x[half:]
        f = unb(t, a, s, x)[half:] + rf(t, a, s, x)[half:]
        power.append(v @ f - v @ D @ v)
    power = np.array(power)
    work = np.sum(0.5 * (power[1:] + power[:-1])) / fs
    gain = _energy(ss, res.x[-1]) - _energy(ss, res.x[0])
    assert gain == pytest.approx(work, rel=1e-3)
    with pytest.raises(ValueError, match="clearance_m"):
        RotorStatorRub(0.1, 0.0)
    with pytest.raises(ValueError, match="friction_coefficient"):
        RotorStatorRub(0.1, 1e-5, friction_coefficient=1.5)


# -- fault library entries: time course and parameter checks --------------------------------------
def test_physics_faults_in_the_library():
    from rotorfdi_bench.sim.faults import PHYSICS_FAULTS
    from rotorfdi_bench.sim.physics_faults import PHYSICS_FAULT_MAGNITUDES, PHYSICS_FAULT_UNITS

    assert PHYSICS_FAULTS == ("crack", "misalignment", "rub")
    assert set(PHYSICS_FAULT_UNITS) == set(PHYSICS_FAULT_MAGNITUDES) == set(PHYSICS_FAULTS)


def test_incipient_physics_faults_follow_their_level():
    from rotorfdi_bench.sim.physics_faults import fault_level, physics_fault_force

    ss = _model()
    x = np.zeros(ss.n_states)
    x[0] = 1e-5
    lv = fault_level(0.1, 0.2)
    assert (lv(0.05), lv(0.2), lv(0.4)) == (0.0, 0.5, 1.0)
    crack = physics_fault_force(ss, "crack", 0.4, {"position_m": MID_SPAN_M}, 0.1, 0.2)
    full = CrackForce(ss, BreathingCrack(MID_SPAN_M, 0.4))
    assert np.all(crack(0.05, -np.pi / 2, 100.0, x) == 0.0)  # not yet grown
    np.testing.assert_allclose(crack(0.5, -np.pi / 2, 100.0, x), full(0.5, -np.pi / 2, 100.0, x))
    half = CrackForce(ss, BreathingCrack(MID_SPAN_M, 0.2))  # grown to half its depth
    np.testing.assert_allclose(crack(0.2, -np.pi / 2, 100.0, x), half(0.2, -np.pi / 2, 100.0, x),
                               rtol=2e-3)
    mis = physics_fault_force(ss, "misalignment", 5e-5, {"position_m": 0.32}, 0.1, 0.2)
    np.testing.assert_allclose(mis(0.2, 0.3, 100.0, x),
                               0.5 * mis(0.4, 0.3, 100.0, x), rtol=1e-12)
    rub = physics_fault_force(ss, "rub", 4e-5, {"position_m": MID_SPAN_M}, 0.1, 0.0)
    # rotor 60 um off centre: in contact with the 40 um clearance, not with the open 80 um
    xr = np.zeros(ss.n_states)
    xr[: ss.n_states // 2] = np.linalg.lstsq(RubForce(ss, RUB).C_pos, [6e-5, 0.0], rcond=None)[0]
    assert np.abs(rub(0.05, 0.0, 100.0, xr)).max() < 1e-12 * np.abs(rub(0.2, 0.0, 100.0, xr)).max()
    with pytest.raises(ValueError, match="position_m"):
        physics_fault_force(ss, "crack", 0.3, {})
    with pytest.raises(ValueError, match="unknown parameter"):
        physics_fault_force(ss, "rub", 4e-5, {"position_m": 0.1, "clearance": 1.0})
    with pytest.raises(ValueError, match="depth_ratio"):
        physics_fault_force(ss, "crack", 1.2, {"position_m": 0.1})
    with pytest.raises(ValueError, match="fault_type"):
        physics_fault_force(ss, "spall", 1.0, {"position_m": 0.1})


def test_rub_softplus_is_numpys_logaddexp_bit_for_bit():
    """The contact force's scalar softplus gives the bits of numpy.logaddexp(0, p), the
    function the published rotor-faults episodes were made with."""
    from rotorfdi_bench.sim.rub import _softplus

    rng = np.random.default_rng(0)
    ps = np.concatenate([rng.uniform(-40.0, 40.0, 20000), rng.uniform(-1e-3, 1e-3, 2000),
                         [0.0, -0.0, 5e-324, -5e-324, -40.0, 40.0, 700.0, 1e300]])
    ours = np.array([_softplus(float(p)) for p in ps])
    theirs = np.array([float(np.logaddexp(0.0, float(p))) for p in ps])
    assert np.array_equal(ours.view(np.int64), theirs.view(np.int64))
    assert math.isnan(_softplus(math.nan))
