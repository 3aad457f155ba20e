"""Time simulation against scipy.integrate.solve_ivp and internal invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rotorfdi_bench.physics.rig import paper_rig
from rotorfdi_bench.physics.rotor import Unbalance
from rotorfdi_bench.physics.statespace import modal_state_space
from rotorfdi_bench.sim import integrators as sim
from rotorfdi_bench.sim.faults import bearing_stiffness_change
from rotorfdi_bench.sim.profiles import ConstantSpeed, FluctuatingSpeed, PiecewiseLinearSpeed
from rotorfdi_bench.sim.system import (
    FaultTiming,
    TruthSystem,
    check_sample_rate,
    highest_mode_hz,
    steady_state,
    steady_states,
)

FS = 10_000.0


@pytest.fixture(scope="module")
def truth():
    ss = modal_state_space(paper_rig(8), 16)
    E = ss.unbalance_input(
        [Unbalance(0.0665, 14.3e-6, 0.3), Unbalance(0.283, 12e-6, 2.0), Unbalance(0.15, 2e-6, 4.0)]
    )
    EF = ss.unbalance_input([Unbalance(0.0665, 14.3e-6, 0.3 + np.pi / 2)])
    return ss, E, EF


def reference(ss, E, profile, n, x0, EF=None, level=None, dA=None, b_level=None, motion=None):
    """solve_ivp (DOP853, rtol 1e-11, atol 1e-14) of the same ODE, sampled at the
    simulator's times.

    The absolute tolerance is far below every output (1e-5 to 1e-4 m) but not at the
    round-off floor: with atol 1e-18, zero crossings of the small modal states forced
    steps 3-4 times shorter for nothing. Against that tighter reference (rtol 1e-10,
    atol 1e-18) the outputs of every test here agree to 3e-12 - 6e-11 of their peak
    (measured), four orders below the strictest assertion (1e-6).

    ``motion(t) -> (phi, omega, alpha)`` may replace ``profile.evaluate`` (faster).
    """
    A0, Ag = ss.A0, ss.Ag

    def rhs(t, x):
        if motion is not None:
            phi, om, al = motion(t)
        else:
            phi, om, al = (float(v) for v in profile.evaluate(np.array(t)))
        c, s = math.cos(phi), math.sin(phi)
        w = np.array([om * om * c + al * s, om * om * s - al * c])
        if dA is None:
            return (
                A0 @ x + om * (Ag @ x) + E @ w
                if EF is None
                else (A0 @ x + om * (Ag @ x) + E @ w + level(t) * (EF @ w))
            )
        A = A0 + om * Ag
        if dA is not None:
            A = A + b_level(t) * dA
        f = E @ w
        if EF is not None:
            f = f + level(t) * (EF @ w)
        return A @ x + f

    t = np.arange(n) / FS
    breaks = [0.0]
    sol_y = [x0[:, None]]
    # integrate piece by piece across discontinuities of the fault level
    cut = getattr(level or b_level, "breaks", [])
    edges = sorted({0.0, t[-1], *[c for c in cut if 0 < c < t[-1]]})
    x = x0
    out = np.empty((ss.n_states, n))
    out[:, 0] = x0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (t > a + 1e-12) & (t <= b + 1e-12)
        s = solve_ivp(
            rhs,
            (a, b),
            x,
            t_eval=np.append(t[sel], b) if t[sel][-1] < b else t[sel],
            rtol=1e-11,
            atol=1e-14,
            method="DOP853",
        )
        out[:, sel] = s.y[:, : sel.sum()]
        x = s.y[:, -1]
    del breaks, sol_y
    return (ss.C @ out).T


def rel_err(y, yr):
    return float(np.abs(y - yr).max() / np.abs(yr).max())


def test_constant_speed_matches_solve_ivp(truth):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E)
    prof = ConstantSpeed(300.0, 0.7)
    n = 1500
    x0 = np.zeros(ss.n_states)  # transient plus forced response
    res = sim.simulate(system, prof, n, FS, x0=x0)
    err = rel_err(res.y, reference(ss, E, prof, n, x0))
    print(f"constant-speed relative error vs solve_ivp: {err:.2e}")
    assert err < 1e-6


def test_steady_start_is_periodic_response(truth):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E)
    prof = ConstantSpeed(650.0, 1.1)
    res = sim.simulate(system, prof, 3000, FS)
    t = np.arange(3000) / FS
    X = np.linalg.solve(
        1j * 650.0 * np.eye(ss.n_states) - ss.A(650.0), E @ np.array([1, -1j]) * 650.0**2
    )
    y_an = np.real(np.outer(np.exp(1j * (1.1 + 650.0 * t)), ss.C @ X))
    assert rel_err(res.y, y_an) < 1e-9


class _Level:
    def __init__(self, on, ramp):
        self.on, self.ramp = on, ramp
        self.breaks = [on] if ramp == 0 else [on, on + ramp]

    def __call__(self, t):
        if self.ramp == 0:
            return 1.0 if t >= self.on else 0.0
        return float(np.clip((t - self.on) / self.ramp, 0, 1))


@pytest.mark.parametrize("ramp_samples", [0, 400])
def test_unbalance_fault_matches_solve_ivp(truth, ramp_samples):
    ss, E, EF = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, E_fault=EF)
    prof = ConstantSpeed(400.0)
    n, on = 1500, 300
    timing = FaultTiming(on, ramp_samples)
    res = sim.simulate(system, prof, n, FS, timing=timing)
    x0 = steady_state(system, 400.0, 0.0)
    yr = reference(ss, E, prof, n, x0, EF=EF, level=_Level(on / FS, ramp_samples / FS))
    err = rel_err(res.y, yr)
    print(f"unbalance fault (ramp {ramp_samples}) relative error: {err:.2e}")
    assert err < 1e-6
    np.testing.assert_allclose(
        res.fault_level[on - 1 : on + 1], [0.0, 0.0 if ramp_samples else 1.0]
    )


def test_bearing_fault_matches_solve_ivp(truth):
    ss, E, _ = truth
    dA = bearing_stiffness_change(ss, "passive", 0.3)
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, dA_fault=dA)
    prof = ConstantSpeed(500.0)
    n, on = 1200, 400
    res = sim.simulate(system, prof, n, FS, timing=FaultTiming(on, 0))
    yr = reference(
        ss, E, prof, n, steady_state(system, 500.0, 0.0), dA=dA, b_level=_Level(on / FS, 0)
    )
    assert rel_err(res.y, yr) < 1e-6


def _runup_error(truth, duration_s, top=800.0):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E)
    prof = PiecewiseLinearSpeed((0.0, duration_s), (0.0, top))
    n = int(duration_s * FS)
    acc = top / duration_s
    # quasi-static start (the constant acceleration term of w): no ringing of the kHz modes
    x0 = steady_state(system, 0.0, 0.0, acc)
    res = sim.simulate(system, prof, n, FS, x0=x0)

    def motion(t):  # analytic linear run-up (t <= duration_s)
        return 0.5 * acc * t * t, acc * t, acc

    return rel_err(res.y, reference(ss, E, prof, n, x0, motion=motion))


def test_fast_runup_through_both_resonances(truth):
    # 0 -> 800 rad/s (127 Hz) in 0.25 s passes 295 and 678 rad/s (47 Hz, 108 Hz)
    err = _runup_error(truth, 0.25)
    print(f"run-up 0-800 rad/s in 0.25 s, relative error vs solve_ivp: {err:.2e}")
    assert err < 1e-4


@pytest.mark.slow
def test_runup_one_second_through_both_resonances(truth):
    err = _runup_error(truth, 1.0)
    print(f"run-up 0-800 rad/s in 1 s, relative error vs solve_ivp: {err:.2e}")
    assert err < 1e-4


def test_variable_path_matches_exact_at_constant_speed(truth):
    ss, E, EF = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, E_fault=EF)
    prof = ConstantSpeed(350.0, 0.2)
    timing = FaultTiming(500, 300)
    a = sim.simulate(system, prof, 2000, FS, timing=timing, method="exact")
    b = sim.simulate(system, prof, 2000, FS, timing=timing, method="variable")
    assert rel_err(b.y, a.y) < 1e-6


def test_actuator_input_zoh(truth):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, np.zeros_like(E))
    n = 400
    rng = np.random.default_rng(1)
    u = np.repeat(rng.normal(0, 10, (n // 50, 2)), 50, axis=0)  # piecewise constant volts
    res = sim.simulate(system, ConstantSpeed(200.0), n, FS, u=u, x0=np.zeros(ss.n_states))
    # exact ZOH recursion as reference
    import scipy.linalg as sla

    h = 1 / FS
    A = ss.A(200.0)
    M = np.zeros((34, 34))
    M[:32, :32] = h * A
    M[:32, 32:] = h * ss.B
    ex = sla.expm(M)
    x = np.zeros(32)
    ys = []
    for k in range(n):
        ys.append(ss.C @ x)
        x = ex[:32, :32] @ x + ex[:32, 32:] @ u[k]
    assert rel_err(res.y, np.array(ys)) < 1e-8


def test_batch_identical_to_single(truth):
    ss, E, EF = truth
    systems = [TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, E_fault=EF) for _ in range(3)]
    profiles = [
        ConstantSpeed(300.0),
        PiecewiseLinearSpeed((0, 0.05), (100, 200)),
        ConstantSpeed(310.0),
    ]
    timings = [FaultTiming(100, 0), FaultTiming(200, 50), FaultTiming()]
    batch = sim.simulate_batch(systems, profiles, 500, FS, timings=timings)
    for s, p, t, b in zip(systems, profiles, timings, batch, strict=True):
        one = sim.simulate(s, p, 500, FS, timing=t)
        np.testing.assert_array_equal(one.y, b.y)


def test_batch_in_several_stacks_identical_to_single(truth, monkeypatch):
    # more episodes than one stack holds: shared output array and doubling buffers, the
    # exponentials of a stack in one call; every episode equals its own simulate() bit
    # for bit (abrupt, ramped and no fault; a speed repeated, a bearing-fault staircase)
    ss, E, EF = truth
    monkeypatch.setattr(sim, "_STACK", 2)
    dA = bearing_stiffness_change(ss, "passive", 0.3)
    sys_u = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, E_fault=EF)
    sys_b = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, dA_fault=dA)
    cases = [
        (sys_u, ConstantSpeed(300.0), FaultTiming(100, 0)),
        (sys_u, ConstantSpeed(320.0, 0.4), FaultTiming(100, 0)),
        (sys_u, ConstantSpeed(300.0), FaultTiming(100, 0)),
        (sys_u, ConstantSpeed(350.0), FaultTiming(200, 150)),
        (sys_u, ConstantSpeed(360.0), FaultTiming(200, 150)),
        (sys_u, ConstantSpeed(370.0), FaultTiming(200, 150)),
        (sys_u, ConstantSpeed(380.0), FaultTiming()),
        (sys_u, ConstantSpeed(390.0), FaultTiming()),
        (sys_u, ConstantSpeed(400.0), FaultTiming()),
        (sys_b, ConstantSpeed(500.0), FaultTiming(300, 200)),
        (sys_b, ConstantSpeed(510.0), FaultTiming(300, 200)),
        (sys_b, ConstantSpeed(520.0), FaultTiming(300, 200)),
    ]
    systems, profiles, timings = (list(c) for c in zip(*cases, strict=True))
    batch = sim.simulate_batch(systems, profiles, 777, FS, timings=timings)
    for (s, p, t), b in zip(cases, batch, strict=True):
        one = sim.simulate(s, p, 777, FS, timing=t)
        for field in ("y", "x_final", "angle_rad", "speed_rad_s", "fault_level"):
            np.testing.assert_array_equal(getattr(one, field), getattr(b, field))
        assert b.y.shape == (777, ss.n_outputs) and b.y.flags.c_contiguous


def test_steady_states_equal_steady_state_bit_for_bit(truth):
    ss, E, EF = truth
    dA = bearing_stiffness_change(ss, "passive", 0.3)
    small = modal_state_space(paper_rig(8), 8)
    systems = [
        TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E, E_fault=EF, dA_fault=dA),
        TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E),
        TruthSystem(small.A0, small.Ag, small.B, small.C, small.unbalance_input(
            [Unbalance(0.0665, 14.3e-6, 0.3)])),  # another state dimension in the same call
    ]
    requests = [
        (systems[0], 300.0, 0.4, 0.0, 1.0, 1.0),
        (systems[0], 310.0, 0.0, 20.0, 0.0, 0.5),
        (systems[1], 0.0, 1.0, 50.0, 0.0, 0.0),
        (systems[2], 400.0, 2.0, 0.0, 0.0, 0.0),
        (systems[1], 650.0, -0.3, 0.0, 0.0, 0.0),
    ]
    xs = steady_states(requests)
    for (s, om, phi, al, r, rb), x in zip(requests, xs, strict=True):
        assert np.array_equal(x, steady_state(s, om, phi, al, fault_level=r, bearing_level=rb))
    assert steady_states([]) == []


def test_sample_rate_too_low(truth):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E)
    f = highest_mode_hz(system)
    assert 4000 < f < 5000  # ~4.6 kHz highest retained mode
    with pytest.raises(ValueError, match="sample_rate_hz"):
        check_sample_rate(2 * f * 0.99, f)
    check_sample_rate(FS, f)


def test_profiles():
    p = PiecewiseLinearSpeed((0.5, 1.5), (100.0, 300.0), phase_rad=0.3)
    t = np.linspace(0, 2, 20001)
    phi, om, al = p.evaluate(t)
    assert phi[0] == pytest.approx(0.3)
    np.testing.assert_allclose(np.gradient(phi, t)[1:-1], om[1:-1], atol=0.2)
    assert om[0] == 100 and om[-1] == 300 and al[10000] == pytest.approx(200.0)
    rng = np.random.default_rng(0)
    f = FluctuatingSpeed.random(rng, 500.0, 5.0, 2.0)
    phi, om, al = f.evaluate(t)
    assert phi[0] == pytest.approx(0.0)
    np.testing.assert_allclose(np.gradient(phi, t)[1:-1], om[1:-1], atol=1e-3)
    np.testing.assert_allclose(np.gradient(om, t)[1:-1], al[1:-1], rtol=1e-3, atol=1e-2)
    with pytest.raises(ValueError, match="times_s"):
        PiecewiseLinearSpeed((1.0, 0.5), (1.0, 2.0))
    with pytest.raises(ValueError, match="omega_rad_s"):
        ConstantSpeed(-1.0)


def test_bad_inputs(truth):
    ss, E, _ = truth
    system = TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, E)
    with pytest.raises(ValueError, match="n_samples"):
        sim.simulate(system, ConstantSpeed(1.0), 0, FS)
    with pytest.raises(ValueError, match="u must have shape"):
        sim.simulate(system, ConstantSpeed(1.0), 10, FS, u=np.ones((3, 2)))
    with pytest.raises(ValueError, match="method"):
        sim.simulate(system, ConstantSpeed(1.0), 10, FS, method="rk4")
