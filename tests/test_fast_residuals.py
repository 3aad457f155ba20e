"""Fast residual generation (issue 14, item 1) against independent references.

* The lifted evaluation of real 8-sensor residual generators (``paper-8sensor``: the
  UIO and the Kalman observer) equals the plain sample recursion written out here, and
  the triangle-hold defining recursion, to 1e-12 of the largest residual.
* Long records (1e6 samples at 10 kHz) do not drift: at the end of the record the lifted
  output equals the analytical steady-state response C (z I - F)^-1 B + D of a sinusoid
  (independent of any recursion; the start transient has decayed by then).
* The lifted low-pass bank of the ``signal`` detector equals ``lfilter`` in extended
  precision, streams, and has the analytical steady state at the end of a long record.
* Streaming ``update_block`` equals ``score()`` to 1e-12 (not bit for bit: the lifting
  groups sums by block).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, lfilter

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.detectors.signal import lowpass_bank
from rotorfdi_bench.episodes.designkit import DesignKit


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def kit():
    return DesignKit("paper-8sensor")


@pytest.fixture(scope="module")
def recording(kit):
    return kit.fault_free_recording(2 * np.pi * 64.0, duration_s=0.5, seed=7).without_truth()


@pytest.fixture(scope="module", params=["uio", "observer"])
def generator(request, kit):
    det = get_detector(request.param).set_params(evaluator__n_calibration=2).fit(kit)
    return det


def _inputs(det, rec):
    gen = det.generator_
    return np.hstack([np.zeros((rec.n_samples, gen.n_u)), rec.y])


def _plain(F, B, C, D, x0, U):
    """x_{j+1} = F x_j + B u_j, y_j = C x_j + D u_j, one sample at a time."""
    x = np.array(x0, dtype=float)
    Y = np.empty((U.shape[0], C.shape[0]))
    for j in range(U.shape[0]):
        Y[j] = C @ x + D @ U[j]
        x = F @ x + B @ U[j]
    return Y, x


def test_lifted_equals_plain_recursion_on_a_real_design(generator, recording):
    f = generator.generator_.filter
    s = f._system
    v = _inputs(generator, recording)
    x0 = np.linspace(-1.0, 1.0, s.n_states) * 1e-6
    Y, x_end = s.simulate(x0, v)
    Y_ref, x_ref = _plain(s.F, s.B, s.C, s.D, x0, v)
    assert _rel(Y, Y_ref) <= 1e-12
    assert _rel(x_end, x_ref) <= 1e-12


def test_filter_equals_triangle_hold_recursion_on_a_real_design(generator, recording):
    """DiscreteFilter (shifted standard form, chosen coordinates, initial state from the
    first measurement) against x_j = Phi x_{j-1} + Ga v_{j-1} + Gb v_j, r = C x + D v."""
    f = generator.generator_.filter
    v = _inputs(generator, recording)[:3000]
    f.reset()
    got = f.process(v)
    x = np.asarray(f.x0_from_first(v[0]), dtype=float)
    ref = np.empty_like(got)
    ref[0] = f.C @ x + f.D @ v[0]
    for j in range(1, v.shape[0]):
        x = f.Phi @ x + f.Ga @ v[j - 1] + f.Gb @ v[j]
        ref[j] = f.C @ x + f.D @ v[j]
    f.reset()
    assert _rel(got, ref) <= 1e-12


def test_streaming_equals_score(generator, recording):
    res = generator.score(recording)
    generator.reset()
    cuts = [0, 1, 2, 63, 64, 65, 1000, 1001, 3333, recording.n_samples]
    parts = [
        generator.update_block(recording.frame(a, b))
        for a, b in zip(cuts[:-1], cuts[1:], strict=True)
    ]
    residuals = np.vstack([r for _, _, r in parts])
    scores = np.concatenate([s for s, _, _ in parts])
    assert _rel(residuals, res.residuals) <= 1e-12
    assert _rel(scores, res.scores) <= 1e-12


def _steady_state(F, B, C, D, amp, omega):
    """y_k = Re(G(e^{i omega}) amp e^{i omega k}) for u_k = Re(amp e^{i omega k})."""
    n = F.shape[0]
    z = np.exp(1j * omega)
    G = C @ np.linalg.solve(z * np.eye(n) - F, B) + D
    return lambda k: (G @ amp[:, None] * np.exp(1j * omega * k)[None, :]).real.T


@pytest.mark.slow
def test_long_record_does_not_drift(kit):
    """1e6 samples of a sinusoid through the UIO's lifted generator: at the end of the
    record the output equals the analytical steady state (no drift of the block-start
    recursion, whose rounding would otherwise accumulate over 2.5e5 blocks)."""
    det = get_detector("uio").set_params(evaluator__n_calibration=2).fit(kit)
    s = det.generator_.filter._system
    rng = np.random.default_rng(3)
    amp = rng.standard_normal(s.n_inputs) + 1j * rng.standard_normal(s.n_inputs)
    omega = 2 * np.pi * 64.0 / 10_000.0  # 64 Hz at 10 kHz, rad/sample
    N = 1_000_000
    k = np.arange(N)
    U = (amp[None, :] * np.exp(1j * omega * k)[:, None]).real
    Y, _ = s.simulate(np.zeros(s.n_states), U)
    tail = k[-2000:]
    ref = _steady_state(s.F, s.B, s.C, s.D, amp, omega)(tail)
    assert _rel(Y[-2000:], ref) <= 1e-11
    # the same record streamed in uneven blocks ends in the same place
    x = np.zeros(s.n_states)
    for a, b in ((0, 123_457), (123_457, 700_001), (700_001, N)):
        Yb, x = s.simulate(x, U[a:b])
    assert _rel(Yb[-2000:], ref) <= 1e-11


def _lfilter_extended(b, a, x):
    """Direct form II transposed, from rest, in numpy.longdouble; x (c, N)."""
    b, a = (np.asarray(c, dtype=np.longdouble) / np.longdouble(a[0]) for c in (b, a))
    x = np.asarray(x, dtype=np.longdouble)
    z0 = np.zeros(x.shape[0], dtype=np.longdouble)
    z1 = np.zeros_like(z0)
    out = np.empty_like(x)
    for j in range(x.shape[1]):
        out[:, j] = b[0] * x[:, j] + z0
        z0 = b[1] * x[:, j] - a[1] * out[:, j] + z1
        z1 = b[2] * x[:, j] - a[2] * out[:, j]
    return out.astype(float)


def test_lowpass_bank_equals_its_recursion_and_lfilter_in_extended_precision():
    """Lifted = the plain sample recursion of the same realisation (to 1e-12), and as
    accurate as float64 ``lfilter`` against ``lfilter`` in extended precision (poles
    close to 1 make both lose about 1e-12: the filter's own conditioning)."""
    b, a = butter(2, 5.0 / 5000.0)  # the signal detector's demodulation low-pass
    bank = lowpass_bank(b, a)
    rng = np.random.default_rng(4)
    U = rng.standard_normal((6, 5003)) + np.linspace(-3.0, 3.0, 6)[:, None]
    Y, x = bank.process(U, np.zeros((6, bank.n_states)))
    xs = np.zeros((6, bank.n_states))
    plain = np.empty_like(U)
    for j in range(U.shape[1]):
        plain[:, j] = xs @ bank.C + bank.D * U[:, j]
        xs = xs @ bank.F.T + U[:, j][:, None] * bank.B[None, :]
    assert _rel(Y, plain) <= 1e-12
    assert _rel(x, xs) <= 1e-12
    exact = _lfilter_extended(b, a, U)
    assert _rel(Y, exact) <= max(2.0 * _rel(lfilter(b, a, U, axis=-1), exact), 1e-13)
    # streaming: the state carries over (uneven blocks, some shorter than a lifted block)
    x = np.zeros((6, bank.n_states))
    parts = []
    for lo, hi in ((0, 1), (1, 40), (40, 2000), (2000, 2001), (2001, 5003)):
        Yb, x = bank.process(U[:, lo:hi], x)
        parts.append(Yb)
    assert _rel(np.hstack(parts), Y) <= 1e-13


@pytest.mark.slow
def test_lowpass_bank_long_record_has_the_analytic_steady_state():
    b, a = butter(2, 5.0 / 5000.0)
    bank = lowpass_bank(b, a)
    N = 1_000_000
    k = np.arange(N)
    omega = 2 * np.pi * np.array([0.0, 2.0, 5.0, 128.0]) / 10_000.0  # rad/sample
    U = np.cos(omega[:, None] * k[None, :] + 0.3)
    Y, _ = bank.process(U, np.zeros((omega.size, bank.n_states)))
    z = np.exp(1j * omega)
    H = np.polyval(b[::-1], 1 / z) / np.polyval(a[::-1], 1 / z)  # b(z^-1) / a(z^-1)
    tail = k[-3000:]
    ref = (H[:, None] * np.exp(1j * (omega[:, None] * tail[None, :] + 0.3))).real
    assert np.max(np.abs(Y[:, -3000:] - ref)) <= 1e-11
