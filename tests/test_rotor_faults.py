"""Physics faults in scenarios and episodes (issue 11): schema, sampling, the nonlinear branch.

Independent references:
- zero-strength faults and a rub whose stator is out of reach: the nonlinear branch gives
  the linear (fault-free) episode bit for bit;
- crack: the 1x/2x/3x steady state of the harmonic balance
  (:class:`~rotorfdi_bench.sim.crack.CrackHarmonicBalance`, a frequency-domain solve);
- misalignment: the exact frequency response of each harmonic
  (:func:`~rotorfdi_bench.sim.misalignment.misalignment_steady_state`);
- rub: ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10) on the full nonlinear state
  equations of the episode, from the same initial state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rotorfdi_bench.episodes import assembly as A
from rotorfdi_bench.episodes.sampling import episode_seed_sequence
from rotorfdi_bench.episodes.scenario import Scenario, get_scenario
from rotorfdi_bench.sim.crack import BreathingCrack, CrackHarmonicBalance
from rotorfdi_bench.sim.faults import (
    FAULT_TYPES,
    PHYSICS_FAULTS,
    Fault,
    isolation_class,
    scenario_isolation_classes,
)
from rotorfdi_bench.sim.misalignment import CouplingMisalignment, misalignment_steady_state
from rotorfdi_bench.sim.system import steady_state

FS = 10_000.0
PER_REV = 500  # samples per revolution: 20 Hz, leakage-free angle-synchronous DFT
SPEED = 2 * math.pi * FS / PER_REV

#: 8 sensors (7/8 at mid-span, the default rub station), nominal rig, no noise
BASE = dict(
    name="rf-test", n_sensors=8, duration_s=0.3, sample_rate_hz=FS, speed_profile="constant",
    speed_min_rad_s=SPEED, speed_max_rad_s=SPEED, noise_std_m=0.0,
    variation_bearing_stiffness=0.0, variation_disc_mass=0.0, variation_damping=0.0,
    fault_types=["crack", "misalignment", "rub"], fault_free_probability=0.0,
    onset_min_s=0.1, onset_max_s=0.1,
)
#: no unbalance and 10 % damping: the deviation is the fault's own response, and the
#: start transient (tau = 1 / (zeta omega_1) = 0.04 s) has decayed by e^-7.5 when the
#: analysed window (the last 0.4 s) starts, 0.3 s after the onset
QUIET = dict(BASE, unbalance_disc_g_mm=0.0, unbalance_shaft_max_count=0,
             modal_damping_ratio=0.1, duration_s=0.8)


def _harmonic(y, angle, k):
    """Amplitude of the k x component of each column of y (whole revolutions)."""
    return np.abs(2.0 * np.mean(y * np.exp(-1j * k * angle)[:, None], axis=0))


def _tail(rec, n_rev):
    n = n_rev * PER_REV
    return rec.y[-n:], rec.angle_rad[-n:]


# -- schema and validation --------------------------------------------------------------------
def test_physics_faults_are_fault_types_with_classes():
    assert FAULT_TYPES[-3:] == PHYSICS_FAULTS == ("crack", "misalignment", "rub")
    assert [isolation_class(f, {}) for f in PHYSICS_FAULTS] == [
        "crack_shaft", "misalignment_coupling", "rub_stator"]
    assert scenario_isolation_classes(["rub", "disc_unbalance", "crack"], 4) == (
        "unbalance_left_disc", "unbalance_right_disc", "crack_shaft", "rub_stator")
    Scenario(**BASE)  # valid


@pytest.mark.parametrize("changes,match", [
    ({"fault_magnitudes": {"crack": 0.6}, "magnitude_scale_max": 2.0},
     r"crack magnitude x magnitude_scale_max must lie in \[0, 0.9\], got 1.2"),
    ({"fault_magnitudes": {"rub": 0.0}}, r"rub magnitude x magnitude_scale_min must lie in "
                                         r"\(0, 0.01\] m"),
    ({"fault_magnitudes": {"misalignment": 0.02}}, "misalignment magnitude .* 0.01"),
    ({"misalignment_position_m": 0.1234}, "misalignment_position_m must be an FE node"),
    ({"misalignment_angle_rad": 0.2}, r"misalignment_angle_rad must lie in \[0, 0.1\] rad"),
    ({"misalignment_eps2": 1.5}, r"misalignment_eps2 must lie in \[0, 1\]"),
    ({"rub_friction_coefficient": -0.1}, r"rub_friction_coefficient must lie in \[0, 1\]"),
    ({"rub_contact_stiffness_n_m": 0.0}, "rub_contact_stiffness_n_m must lie in"),
    ({"rub_stator_offset_m": 0.5}, r"rub_stator_offset_m must lie in \[0, 0.01\] m"),
    ({"crack_position_m": 0.5}, "crack_position_m must be a finite number <= shaft length"),
    ({"rub_position_m": "middle"}, "rub_position_m must be a position in m or one of"),
    ({"nonlinear_substeps": 0}, "nonlinear_substeps must be an integer"),
])
def test_bad_parameters_are_named_with_their_range(changes, match):
    with pytest.raises(ValueError, match=match):
        Scenario(**{**BASE, **changes})


def test_fault_magnitude_range_and_named_positions():
    with pytest.raises(ValueError, match=r"magnitude of crack must lie in \[0, 0.9\]"):
        Fault("crack", 0.1, 0.95)
    with pytest.raises(ValueError, match=r"magnitude of rub must lie in \(0, 0.01\] m"):
        Fault("rub", 0.1, 0.0)
    sc = Scenario(**{**BASE, "crack_position_m": "left_disc"})
    assert sc.crack_position_m == pytest.approx(0.0665)
    # a misalignment away from a node is refused when drawn, not when not in the types
    Scenario(**{**BASE, "fault_types": ["crack"], "misalignment_position_m": 0.1234})


# -- sampling ------------------------------------------------------------------------------------
def _fault(sc, seed, ftype):
    spec = A.build_episode_spec(sc, episode_seed_sequence(seed), seed, {"fault_type": ftype})
    return spec.fault


def test_draws_come_from_the_episode_generator():
    sc = Scenario(**BASE)
    L = 0.32
    cracks = [_fault(sc, s, "crack") for s in range(12)]
    z = np.array([f.params["position_m"] for f in cracks])
    assert np.all((z >= 0.2 * L) & (z <= 0.8 * L)) and np.unique(z).size == z.size
    assert _fault(sc, 5, "crack").params == cracks[5].params  # reproducible from the seed
    angles = [f.params["angle_rad"] for f in cracks]
    assert min(angles) >= 0 and max(angles) < 2 * math.pi and len(set(angles)) == 12
    rub = _fault(sc.replace(rub_stator_offset_m=3e-5), 3, "rub")
    off = math.hypot(rub.params["stator_offset_x_m"], rub.params["stator_offset_y_m"])
    assert off == pytest.approx(3e-5, rel=1e-12) and rub.params["position_m"] == 0.16
    mis = _fault(sc, 3, "misalignment")
    assert mis.params["position_m"] == 0.32 and mis.magnitude == 5e-5
    # the fault type does not shift any other component's draws
    a = A.build_episode_spec(sc, episode_seed_sequence(3), 3, {"fault_type": "rub"})
    b = A.build_episode_spec(sc, episode_seed_sequence(3), 3, {"fault_type": "none"})
    assert a.profile == b.profile
    assert a.noise_rng.random() == b.noise_rng.random()


# -- the nonlinear branch --------------------------------------------------------------------------
def _pair(sc, seed, ftype, **over):
    healthy = A.make_episode(sc, seed, overrides={"fault_type": "none"})
    faulty = A.make_episode(sc, seed, overrides={"fault_type": ftype, **over})
    return healthy, faulty


@pytest.mark.parametrize("ftype", ["crack", "misalignment"])
def test_zero_strength_fault_is_the_linear_episode(ftype):
    sc = Scenario(**{**BASE, "noise_std_m": 1e-7})
    healthy, faulty = _pair(sc, 4, ftype, magnitude=0.0)
    np.testing.assert_allclose(faulty.y, healthy.y, rtol=0, atol=1e-9 * np.abs(healthy.y).max())
    assert np.array_equal(faulty.y, healthy.y)  # in fact bit for bit (e stays 0)
    assert faulty.truth.fault_type == ftype and faulty.truth.fault_active[1000:].all()


def test_rub_acts_only_when_the_orbit_reaches_the_stator():
    sc = Scenario(**{**BASE, "noise_std_m": 1e-7})
    healthy = A.make_episode(sc, 4, overrides={"fault_type": "none", "noise_std_m": 0.0})
    r = np.hypot(healthy.y[:, 6], healthy.y[:, 7])  # sensors 7/8: the rub station (mid-span)
    r_max = r.max()
    eps = 0.01  # softplus width / clearance: exactly zero force below c (1 - 40 eps)
    # out of reach (r < c - 40 epsilon): the fault-free episode bit for bit, noise included
    clear = 1.01 * r_max / (1 - 40 * eps)
    h2, far = _pair(sc, 4, "rub", magnitude=clear)
    assert np.array_equal(far.y, h2.y)
    # just out of reach (r_max = 0.97 c): a force of at most k_c eps e^{-3} leaves the
    # signals within a small fraction of the orbit
    _, near = _pair(sc, 4, "rub", magnitude=r_max / 0.97)
    assert 0 < np.abs(near.y - h2.y).max() < 0.05 * r_max
    # in reach (c = 0.8 r_max): no change before the onset, a clear change after it
    _, hit = _pair(sc, 4, "rub", magnitude=0.8 * r_max)
    d = np.abs(hit.y - h2.y).max(axis=1)
    assert d[:1001].max() == 0.0 and d[1200:].max() > 0.1 * r_max


def test_batch_equals_one_by_one_and_fast_truth_is_exact_for_physics():
    sc = Scenario(**{**BASE, "duration_s": 0.15, "onset_min_s": 0.05, "onset_max_s": 0.1,
                     "noise_std_m": 1e-7, "fault_free_probability": 0.3})
    seeds = [1, 2, 3, 4]
    batch = A.make_episodes(sc, seeds)
    assert {r.truth.fault_type for r in batch} - {"none"}  # physics faults in the batch
    for s, rec in zip(seeds, batch, strict=True):
        one = A.make_episode(sc, s)
        assert np.array_equal(rec.y, one.y)
        if rec.truth.fault_type in PHYSICS_FAULTS:  # the exact truth model either way
            assert np.array_equal(A.make_episode(sc, s, fast_truth=True).y, one.y)


def _spec_model(sc, seed):
    return A.build_episode_spec(sc, episode_seed_sequence(seed), seed, None).truth_model


def test_crack_2x_grows_with_depth_as_the_harmonic_balance():
    """Deviation from the healthy episode after the transient vs the harmonic balance of the
    same truth model: 1x, 2x, 3x within 2 % at every sensor; 2x grows with the depth."""
    sc = Scenario(**QUIET)
    model = _spec_model(sc, 2)
    amps2 = []
    for depth in (0.1, 0.3):
        rec = A.make_episode(sc, 2, overrides={"fault_type": "crack", "magnitude": depth})
        crack = BreathingCrack(rec.truth.params["position_m"], depth,
                               rec.truth.params["angle_rad"])
        ref = CrackHarmonicBalance(model, crack, n_harmonics=6).output_amplitudes(SPEED)
        y, angle = _tail(rec, 8)  # the last 0.4 s
        for k in (1, 2, 3):
            got = _harmonic(y, angle, k)
            np.testing.assert_allclose(got, ref[k], rtol=0.02, atol=0.02 * ref[k].max())
        amps2.append(_harmonic(y, angle, 2))
    assert np.all(amps2[1] > 2 * amps2[0])
    rec0 = A.make_episode(sc, 2, overrides={"fault_type": "crack", "magnitude": 0.0})
    assert np.all(rec0.y == 0.0)  # no unbalance, no crack: nothing moves


def test_misalignment_force_at_2x_running_speed():
    sc = Scenario(**QUIET)
    model = _spec_model(sc, 2)
    rec = A.make_episode(sc, 2, overrides={"fault_type": "misalignment"})
    p = rec.truth.params
    mis = CouplingMisalignment(p["position_m"], rec.truth.magnitude, p["alpha_rad"],
                               p["psi_rad"], p["stiffness_n_m"], eps1=p["eps1"],
                               eps2=p["eps2"])
    X = misalignment_steady_state(model, mis, SPEED)
    y, angle = _tail(rec, 8)
    for k in (1, 2):
        np.testing.assert_allclose(_harmonic(y, angle, k), np.abs(model.C @ X[k]), rtol=0.01)
    assert np.all(_harmonic(y, angle, 2) > 2 * _harmonic(y, angle, 1))  # eps2 = 3 eps1
    assert np.all(_harmonic(y, angle, 3) < 0.01 * _harmonic(y, angle, 2))


def _rub_vs_solve_ivp(substeps_list):
    """Errors of the rub episode at each number of RK4 steps per sample against one
    DOP853 solution (the reference does not depend on the steps: solved once)."""
    errors, y_ref = [], None
    for substeps in substeps_list:
        sc = Scenario(**{**BASE, "duration_s": 0.12, "onset_min_s": 0.02, "onset_max_s": 0.02,
                         "rub_stator_offset_m": 1e-6, "rub_friction_coefficient": 0.2,
                         "nonlinear_substeps": substeps})
        healthy = A.make_episode(sc, 6, overrides={"fault_type": "none"})
        # clearance 80 % of the healthy orbit radius at the rub station (sensors 7/8)
        over = {"fault_type": "rub", "magnitude": 0.8 * np.hypot(*healthy.y[:, 6:8].T).max()}
        rec = A.make_episode(sc, 6, overrides=over)
        if y_ref is None:
            y_ref = _rub_reference(sc, over, rec.n_samples)
        scale = np.abs(y_ref).max()
        assert np.abs(rec.y - healthy.y).max() > 0.5 * scale  # the rub changed the orbit
        errors.append(np.abs(rec.y - y_ref).max() / scale)
    return errors


def _rub_reference(sc, over, n_samples):
    """DOP853 (rtol 1e-11, atol 1e-14: 1.2e-9 of the largest state from rtol 1e-10,
    atol 1e-16, measured, in two thirds of the time) of the full nonlinear state equations
    from the episode's initial state."""
    spec = A.build_episode_spec(sc, episode_seed_sequence(6), 6, over)
    sysm, model, force = spec.system, spec.truth_model, spec.physics_force
    phi0 = float(spec.profile.evaluate(np.zeros(1))[0][0])
    x0 = steady_state(sysm, SPEED, phi0)
    A_om = sysm.A0 + SPEED * sysm.Ag

    def rhs(t, x):
        phi = phi0 + SPEED * t
        w = SPEED**2 * np.array([math.cos(phi), math.sin(phi)])
        return A_om @ x + sysm.E_unbalance @ w + force(t, phi, SPEED, x)

    t = np.arange(n_samples) / FS
    sol = solve_ivp(rhs, (0.0, t[-1]), x0, method="DOP853", rtol=1e-11, atol=1e-14, t_eval=t)
    assert sol.status == 0
    return sol.y.T @ model.C.T


def test_rub_episode_matches_solve_ivp():
    """The full nonlinear state equations (unbalance forcing + rub force, contact active)
    by DOP853 from the episode's initial state agree with the episode's signals (RK4 in
    deviation form) and RK4 converges at its order: measured 2.2e-3, 2.0e-4, 1.4e-5 of the
    largest signal at 4, 8, 16 steps per sample."""
    err8, err16 = _rub_vs_solve_ivp((8, 16))
    assert err16 < 3e-5
    assert err8 / err16 > 8  # fourth order: 16 ideally


def test_incipient_physics_fault_grows():
    sc = Scenario(**{**BASE, "duration_s": 0.3})
    h, ramp = _pair(sc, 5, "misalignment", onset_s=0.1, ramp_s=0.15)
    d = np.abs(ramp.y - h.y).max(axis=1)
    assert d[:1001].max() == 0.0
    assert d[1100:1300].max() < d[2700:2900].max()
    assert ramp.truth.params["ramp_s"] == pytest.approx(0.15)


def test_rk4_step_too_long_is_refused():
    sc = Scenario(**{**BASE, "duration_s": 0.05, "onset_min_s": 0.01, "onset_max_s": 0.01,
                     "nonlinear_substeps": 1})
    with pytest.raises(ValueError, match="too long for the fastest mode"):
        A.make_episode(sc, 1, overrides={"fault_type": "crack"})


def test_builtin_suite_scenario_draws_physics_faults():
    sc = get_scenario("rotor-faults")
    types = {A.build_episode_spec(sc, episode_seed_sequence(s), s).fault.fault_type
             for s in range(700000, 700040)}
    assert {"crack", "misalignment", "rub", "none"} <= types
