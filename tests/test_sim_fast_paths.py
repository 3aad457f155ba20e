"""Speed-ups of the simulation and measurement hot paths against their previous code paths.

Every rewritten piece must give the *same bits* as the code it replaced (the published
leaderboards are regenerated from the same seeds and compared as exact text), so the
previous implementations are kept here verbatim as references:

* :func:`rotorfdi_bench.sim.exact._lifted` (preallocated doubling buffers) against the
  concatenating version, bit for bit, and against a plain per-sample loop (1e-12);
* :func:`rotorfdi_bench.sim.system.expm_balanced` (LAPACK xGEBAL called directly) against
  the ``scipy.linalg.matrix_balance`` version, bit for bit, and ``scipy.linalg.expm``;
* :meth:`rotorfdi_bench.sim.measurement.MeasurementChain.measure` (one noise buffer,
  tachometer draws skipped when their std is 0 and nothing draws after them) against the
  version that always drew all ``n n_y + 2 n`` numbers, bit for bit;
* the episode assembly's memoised unbalance distribution against the rotor's own.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from rotorfdi_bench.episodes import assembly
from rotorfdi_bench.episodes.sampling import rig_unbalances, varied_rig_config
from rotorfdi_bench.episodes.scenario import Scenario
from rotorfdi_bench.sim import exact
from rotorfdi_bench.sim import system as system_mod
from rotorfdi_bench.sim.faults import SENSOR_FAULTS, Fault, apply_sensor_fault
from rotorfdi_bench.sim.measurement import MeasurementChain
from rotorfdi_bench.sim.system import FaultTiming, expm_balanced


# -- previous implementations (references) --------------------------------------------
def _lifted_previous(Phi, Cz, z0, L):
    N, m, _ = Phi.shape
    ny = Cz.shape[0]
    K = exact._block_length(L, ny)
    Obs = np.broadcast_to(Cz, (N, 1, ny, m))
    P = Phi
    while Obs.shape[1] < K:
        Obs = np.concatenate([Obs, Obs @ P[:, None]], axis=1)
        P = P @ P
    nb = -(-L // K)
    Z = z0[:, None, :]
    Q = P
    while Z.shape[1] < nb:
        Z = np.concatenate([Z, Z @ np.swapaxes(Q, 1, 2)], axis=1)
        if Z.shape[1] < nb:
            Q = Q @ Q
    Z = Z[:, :nb]
    Ot = np.swapaxes(Obs.reshape(N, K * ny, m), 1, 2)
    Y = (Z @ Ot).reshape(N, nb * K, ny)[:, :L]
    rem = L - (nb - 1) * K
    zL = (np.linalg.matrix_power(Phi, rem) @ Z[:, -1, :, None])[..., 0]
    return Y, zL


def _expm_balanced_previous(M):
    ref = M if M.ndim == 2 else M[0]
    _, (scale, _) = sla.matrix_balance(ref, permute=False, separate=True)
    Mb = M * (1.0 / scale)[:, None] * scale[None, :]
    ex = sla.expm(Mb)
    return ex * scale[:, None] * (1.0 / scale)[None, :]


def _measure_previous(chain, y_true, speed, angle, fs, rng, fault=None, fault_rng=None):
    y = np.asarray(y_true, dtype=float)
    n = y.shape[0]
    if fault is not None and fault.fault_type in SENSOR_FAULTS:
        y = apply_sensor_fault(y, fault, fs, fault_rng)
    noise = rng.standard_normal(y.shape)
    speed_noise = rng.standard_normal(n)
    angle_noise = rng.standard_normal(n)
    y = y + chain.noise_std_m * noise
    if fault is not None and fault.fault_type == "sensor_frozen":
        k0 = int(round(fault.onset_s * fs))
        j = int(fault.params.get("sensor", 0))
        if k0 < n:
            y[k0:, j] = y[k0, j]
    y = chain.lowpass(y, fs)
    speed = np.asarray(speed, dtype=float) + chain.tach_speed_noise_std_rad_s * speed_noise
    angle = np.asarray(angle, dtype=float) + chain.tach_angle_noise_std_rad * angle_noise
    return y, speed, angle


# -- tests ----------------------------------------------------------------------------
def _stable_stack(rng, N, m):
    """N random (m, m) matrices with spectral radius < 1 (so long powers stay finite)."""
    Q = np.linalg.qr(rng.standard_normal((N, m, m)))[0]
    return Q * rng.uniform(0.9, 0.9999, size=(N, 1, 1))


@pytest.mark.parametrize("seed", range(6))
def test_lifted_bit_identical_to_previous(seed):
    rng = np.random.default_rng(seed)
    for _ in range(8):
        N, m, ny = int(rng.integers(1, 17)), int(rng.integers(2, 40)), int(rng.integers(1, 10))
        L = int(rng.choice([1, 2, 3, 31, 32, 33, int(rng.integers(1, 12_000))]))
        Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((ny, m))
        z0 = rng.standard_normal((N, m))
        Y, zL = exact._lifted(Phi, Cz, z0, L)
        Y0, zL0 = _lifted_previous(Phi, Cz, z0, L)
        assert Y.shape == (N, L, ny) and zL.shape == (N, m)
        assert np.array_equal(Y, Y0), (N, m, ny, L)
        assert np.array_equal(zL, zL0), (N, m, ny, L)


def test_lifted_matches_per_sample_recursion():
    rng = np.random.default_rng(11)
    N, m, ny, L = 3, 12, 4, 777
    Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((ny, m))
    z0 = rng.standard_normal((N, m))
    Y, zL = exact._lifted(Phi, Cz, z0, L)
    for i in range(N):
        z = z0[i].copy()
        ref = np.empty((L, ny))
        for k in range(L):
            ref[k] = Cz @ z
            z = Phi[i] @ z
        np.testing.assert_allclose(Y[i], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        np.testing.assert_allclose(zL[i], z, rtol=0, atol=1e-12 * np.abs(z).max())


def test_expm_balanced_bit_identical_to_matrix_balance_version():
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = int(rng.integers(2, 40))
        # rotor-like scaling: rows and columns of very different magnitude
        d = 10.0 ** rng.uniform(-4, 4, size=m)
        M = 1e-3 * d[:, None] * rng.standard_normal((m, m)) / d[None, :]
        assert np.array_equal(expm_balanced(M), _expm_balanced_previous(M))
        np.testing.assert_allclose(expm_balanced(M), sla.expm(M), rtol=1e-9,
                                   atol=1e-12 * np.abs(sla.expm(M)).max())
    stack = np.stack([M, 2.0 * M])
    assert np.array_equal(expm_balanced(stack), _expm_balanced_previous(stack))


@pytest.mark.parametrize("seed", range(3))
def test_power_from_squarings_bit_identical_to_matrix_power(seed):
    rng = np.random.default_rng(seed)
    Phi = _stable_stack(rng, 3, int(rng.integers(2, 36)))
    powers = [Phi]
    while len(powers) < 7:
        powers.append(powers[-1] @ powers[-1])
    for k in range(1, 65):
        assert np.array_equal(exact._power(powers, k), np.linalg.matrix_power(Phi, k)), k


def test_lifted_output_buffer_and_work_buffers_change_no_bit():
    rng = np.random.default_rng(21)
    work: dict = {}
    for N, m, ny, L in [(5, 34, 8, 10_000), (3, 34, 8, 10_000), (4, 9, 3, 777), (5, 34, 8, 31)]:
        Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((ny, m))
        z0 = rng.standard_normal((N, m))
        Y0, zL0 = _lifted_previous(Phi, Cz, z0, L)
        out = np.full((N, exact._padded_length(L, ny), ny), np.nan)
        Y, zL = exact._lifted(Phi, Cz, z0, L, out=out, work=work)
        assert np.shares_memory(Y, out)
        assert np.array_equal(Y, Y0) and np.array_equal(zL, zL0), (N, m, ny, L)


@pytest.mark.parametrize("flat, trim", [(False, False), (True, False), (False, True),
                                        (True, True)])
def test_lifted_row_block_short_cuts_change_no_bit(monkeypatch, flat, trim):
    """Either short cut of the doubling (one product for the s observability blocks; the
    last Z step trimmed to whole tiles past nb), forced on or off, gives the previous bits
    (where this BLAS's probe says so; forced on elsewhere, the sizes checked are those whose
    tiles are whole)."""
    probe = exact._row_blocks_exact(34, 8)
    rng = np.random.default_rng(8)
    for N, L in [(1, 10_000), (16, 10_000), (3, 4_321), (2, 777), (4, 3_000)]:
        monkeypatch.setitem(exact._EXACT_PROBES, (34, 8),
                            (flat and probe[0], trim and probe[1]))
        Phi, Cz = _stable_stack(rng, N, 34), rng.standard_normal((8, 34))
        z0 = rng.standard_normal((N, 34))
        Y, zL = exact._lifted(Phi, Cz, z0, L, work={})
        Y0, zL0 = _lifted_previous(Phi, Cz, z0, L)
        assert np.array_equal(Y, Y0) and np.array_equal(zL, zL0), (N, L, flat, trim)


@pytest.mark.parametrize("L1, L2", [(3_000, 7_000), (6_000, 4_000), (4_096, 4_096), (5, 9_995)])
def test_lifted_reuses_the_last_pieces_doubling_bit_for_bit(L1, L2):
    """Two pieces with the same matrices (before and after an abrupt fault): the second
    call continues or reuses the first's observability doubling (block length K larger,
    smaller or equal) and gives the bits of a fresh call."""
    rng = np.random.default_rng(L1)
    N, m, ny = 3, 34, 8
    Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((N, ny, m))
    z0, z1 = rng.standard_normal((N, m)), rng.standard_normal((N, m))
    work: dict = {}
    exact._lifted(Phi, Cz, z0, L1, work=work)
    Y, zL = exact._lifted(Phi, Cz, z1, L2, work=work, same_as_last=True)
    Y0, zL0 = _lifted_previous_per_system_C(Phi, Cz, z1, L2)
    assert np.array_equal(Y, Y0) and np.array_equal(zL, zL0)


def _lifted_previous_per_system_C(Phi, Cz, z0, L):
    out = [_lifted_previous(Phi[i : i + 1], Cz[i], z0[i : i + 1], L) for i in range(len(Phi))]
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def test_lifted_with_one_output_matrix_per_system_equals_one_by_one():
    rng = np.random.default_rng(13)
    N, m, ny, L = 4, 34, 8, 10_000
    Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((N, ny, m))
    z0 = rng.standard_normal((N, m))
    Y, zL = exact._lifted(Phi, Cz, z0, L, work={})
    Y0, zL0 = _lifted_previous_per_system_C(Phi, Cz, z0, L)
    assert np.array_equal(Y, Y0) and np.array_equal(zL, zL0)


@pytest.mark.parametrize("lengths", [
    [3_000, 3_500, 4_000, 3_100, 2_900],  # block length 16, rows of different counts
    [4_200, 6_911, 5_000, 7_000],  # 32
    [9_000, 10_000, 8_191],  # 32, the first's z_L of another remainder
])
def test_lifted_with_a_length_per_system_equals_each_alone(lengths):
    """A stack whose systems have pieces of different lengths (faults with different
    onsets, one block length): each system's samples and end state are the bits it gets
    alone, with the output array or a list of per-system outputs, and so is the next piece
    (the same matrices: the doubling and the powers of the first piece reused)."""
    rng = np.random.default_rng(len(lengths))
    N, m, ny = len(lengths), 36, 8
    Phi, Cz = _stable_stack(rng, N, m), rng.standard_normal((N, ny, m))
    z0, z1 = rng.standard_normal((N, m)), rng.standard_normal((N, m))
    second = [10_000 - v for v in lengths]
    work: dict = {}
    R = max(exact._padded_length(v, ny) for v in lengths)
    out = np.full((N, R, ny), np.nan)
    Y, zL = exact._lifted(Phi, Cz, z0, lengths, out=out, work=work)
    outs = [np.full((exact._padded_length(v, ny), ny), np.nan) for v in second]
    same = len({exact._block_length(v, ny) for v in second}) == 1
    if same:
        Y2, zL2 = exact._lifted(Phi, Cz, z1, second, out=outs, work=work, same_as_last=True)
    for i, v in enumerate(lengths):
        Yi, zLi = exact._lifted(Phi[i : i + 1], Cz[i : i + 1], z0[i : i + 1], v)
        assert np.shares_memory(Y[i], out)
        assert np.array_equal(Y[i], Yi[0]) and np.array_equal(zL[i], zLi[0]), (i, v)
        if same:
            Yi, zLi = exact._lifted(Phi[i : i + 1], Cz[i : i + 1], z1[i : i + 1], second[i])
            assert np.shares_memory(Y2[i], outs[i])
            assert np.array_equal(Y2[i], Yi[0]) and np.array_equal(zL2[i], zLi[0]), (i, v)
    with pytest.raises(ValueError, match="same block length"):
        exact._lifted(Phi[:2], Cz[:2], z0[:2], [100, 10_000])


def test_faults_with_different_onsets_simulated_together_equal_each_alone():
    """simulate_batch stacks the episodes whose pieces have the same block lengths, also
    when their fault onsets (and so the pieces' bounds) differ: each gets its own bits."""
    from rotorfdi_bench.sim.integrators import simulate, simulate_batch
    from rotorfdi_bench.sim.profiles import ConstantSpeed
    from rotorfdi_bench.sim.system import FaultTiming, TruthSystem

    sc = Scenario(n_sensors=8)
    rng = np.random.default_rng(4)
    systems, profiles, timings = [], [], []
    for j, onset in enumerate([3_000, 3_500, 4_100, 5_000, 5_900, 6_500, 3_000, 7_000]):
        cfg = varied_rig_config(sc, rng.standard_normal(5))
        model = assembly.truth_state_space(cfg, sc.truth_model)
        E = model.unbalance_input(rig_unbalances(sc))
        systems.append(TruthSystem(model.A0, model.Ag, model.B, model.C, E, 0.3 * E[:, ::-1]))
        profiles.append(ConstantSpeed(float(rng.uniform(30, 940)), float(rng.uniform(0, 6))))
        timings.append(FaultTiming(onset, 0 if j % 3 else 400))
    sigs = [exact.exact_signature(s, 10_000, t, 20) for s, t in zip(systems, timings,
                                                                     strict=True)]
    assert len(set(sigs)) < len({t.onset_index for t in timings})  # onsets share stacks
    batch = simulate_batch(systems, profiles, 10_000, 1e4, timings=timings)
    for res, s, p, t in zip(batch, systems, profiles, timings, strict=True):
        alone = simulate(s, p, 10_000, 1e4, timing=t)
        assert res.y.tobytes() == alone.y.tobytes()
        assert res.x_final.tobytes() == alone.x_final.tobytes()


@pytest.mark.parametrize("timing", [FaultTiming(), FaultTiming(3_000, 0), FaultTiming(0, 0),
                                    FaultTiming(2_500, 400), FaultTiming(7, 1)])
def test_fault_level_at_one_time_equals_the_array_level(timing):
    h = 1e-4
    ts = [0.0, h, 0.25, 0.3, 0.3 - 1e-13, 0.2499999, 0.2540, 0.25 + 399 * h, 0.29, 0.99,
          timing.onset_index * h if timing.onset_index < 2**40 else 0.5]
    ts += list(np.random.default_rng(0).uniform(0.0, 1.0, 50))
    for t in ts:
        ref = timing.level(np.array([t]), h)[0]
        got = timing.level_at(t, h)
        assert isinstance(got, float)
        assert np.float64(got).tobytes() == ref.tobytes(), (timing, t)


@pytest.mark.parametrize("timing", [FaultTiming(), FaultTiming(3_000, 0), FaultTiming(0, 0),
                                    FaultTiming(2_500, 400), FaultTiming(7, 1),
                                    FaultTiming(9_999, 20_000)])
@pytest.mark.parametrize("h", [1e-4, 1 / 3000.0])
def test_fault_level_into_a_row_equals_the_returned_array(timing, h):
    """level(out=row) (what simulate_batch writes into its levels array) and the array
    level returns equal the defining step / clipped ramp bit for bit, whatever the row
    held before."""
    t = np.arange(10_000) * h
    t_on = timing.onset_index * h
    if timing.ramp_samples == 0:
        ref = (t >= t_on - 1e-12 * h).astype(float)
    else:
        ref = np.clip((t - t_on) / (timing.ramp_samples * h), 0.0, 1.0)
    got = timing.level(t, h)
    assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes()
    out = np.full(t.shape, -3.5)
    assert timing.level(t, h, out=out) is out
    assert out.dtype == ref.dtype and out.tobytes() == ref.tobytes()


def test_augmented_stack_of_several_systems_equals_each_alone():
    from rotorfdi_bench.sim.system import TruthSystem

    rng = np.random.default_rng(3)
    h = 1e-4
    for with_fault in (False, True):
        systems = []
        for _ in range(4):
            A0, Ag = rng.standard_normal((2, 12, 12))
            E = rng.standard_normal((12, 2))
            systems.append(TruthSystem(A0, Ag, np.zeros((12, 1)), np.eye(3, 12), E,
                                       rng.standard_normal((12, 2)) if with_fault else None))
        params = [(float(rng.uniform(30, 940)), float(rng.uniform(0, 50))) for _ in systems]
        picks = [systems[i] for i in (0, 1, 1, 3)]
        M = exact._augmented_stack(picks, params, h)
        for Mi, s, (omega, rho) in zip(M, picks, params, strict=True):
            ref = h * exact._augmented(s.A0 + omega * s.Ag, omega, s.E_unbalance, s.E_fault,
                                       rho)
            assert Mi.tobytes() == ref.tobytes()
        one = exact._augmented_stack(systems[2], params, h)  # one system for all entries
        for Mi, (omega, rho) in zip(one, params, strict=True):
            s = systems[2]
            ref = h * exact._augmented(s.A0 + omega * s.Ag, omega, s.E_unbalance, s.E_fault,
                                       rho)
            assert Mi.tobytes() == ref.tobytes()


def test_varied_model_point_forces_memoised_equal_the_meshs():
    from rotorfdi_bench.episodes.perturbed import fast_truth_state_space
    from rotorfdi_bench.physics.rotor import RotorModel

    sc = Scenario(n_sensors=8)
    rotor = fast_truth_state_space(sc, np.array([1.0, -1.0, 2.0, 0.5, 0.3])).rotor
    for z in (0.0, 0.123, rotor.disc("left").position_m, rotor.config.length_m):
        P = rotor.point_force_matrix(z)
        assert P.tobytes() == RotorModel.point_force_matrix(rotor, z).tobytes()
        assert rotor.point_force_matrix(z) is P and not P.flags.writeable
    ub = rig_unbalances(sc)[:1]
    assert (rotor.unbalance_distribution(ub).tobytes()
            == RotorModel.unbalance_distribution(rotor, ub).tobytes())


def test_row_block_probe_rejects_odd_output_counts():
    # ny not a multiple of the tile: the observability blocks stay separate products
    assert exact._row_blocks_exact(34, 3)[0] is False


def test_row_block_probe_verdict_holds_on_other_data():
    """Where the probe allows a short cut, fresh data of other sizes agree bit for bit too."""
    flat, trim = exact._row_blocks_exact(36, 8)
    rng = np.random.default_rng(99)
    P = rng.standard_normal((3, 36, 36))
    if flat:
        Ob = rng.standard_normal((3, 16, 8, 36))
        assert np.array_equal((Ob @ P[:, None]).reshape(3, -1, 36), Ob.reshape(3, -1, 36) @ P)
    if trim:
        Z = rng.standard_normal((3, 256, 36))
        Qt = np.swapaxes(P, 1, 2)
        assert np.array_equal((Z @ Qt)[:, :64], Z[:, :64] @ Qt)


def test_expm_balanced_each_equals_one_by_one():
    rng = np.random.default_rng(4)
    m = 20
    d = 10.0 ** rng.uniform(-4, 4, size=(6, m))
    M = 1e-3 * d[:, :, None] * rng.standard_normal((6, m, m)) / d[:, None, :]
    ex = system_mod.expm_balanced_each(M)
    for i in range(6):
        assert np.array_equal(ex[i], expm_balanced(M[i]))
    with pytest.raises(ValueError, match="non-finite"):
        system_mod.expm_balanced_each(np.array([[[0.0, np.inf], [0.0, 0.0]]]))


def test_expm_balanced_rejects_non_finite():
    with pytest.raises(ValueError, match="non-finite"):
        expm_balanced(np.array([[0.0, np.inf], [0.0, 0.0]]))


_CHAINS = [
    MeasurementChain(1e-7),
    MeasurementChain(1e-7, tach_speed_noise_std_rad_s=0.3),
    MeasurementChain(1e-7, tach_angle_noise_std_rad=0.01),
    MeasurementChain(2e-7, 300.0, 3, 0.3, 0.01),
    MeasurementChain(0.0),
]
_FAULTS = [None] + [
    Fault(ft, 0.05, 2e-6 if ft != "sensor_gain" else 0.1, 0.02 if ft == "sensor_drift" else 0.0,
          {"sensor": 2})
    for ft in SENSOR_FAULTS
]


@pytest.mark.parametrize("overwrite", [False, True])
@pytest.mark.parametrize("chain", _CHAINS)
@pytest.mark.parametrize("fault", _FAULTS, ids=lambda f: "none" if f is None else f.fault_type)
def test_measure_bit_identical_to_previous(chain, fault, overwrite):
    fs, n, ny = 10_000.0, 1200, 4
    rng = np.random.default_rng(5)
    y = 1e-5 * rng.standard_normal((n, ny))
    t = np.arange(n) / fs
    speed, angle = np.full(n, 300.0), 0.4 + 300.0 * t
    y_in = y.copy()
    new = chain.measure(y_in, speed, angle, fs, np.random.default_rng(9), fault,
                        np.random.default_rng(10), overwrite_y_true=overwrite)
    old = _measure_previous(chain, y, speed, angle, fs, np.random.default_rng(9), fault,
                            np.random.default_rng(10))
    for a, b in zip(new, old, strict=True):
        assert np.array_equal(a, b)
    assert new[1] is not speed and new[2] is not angle  # new arrays, as before
    if not overwrite:
        assert np.array_equal(y_in, y)  # the input is left alone by default
    elif fault is None and not chain.lowpass_hz:
        assert new[0] is y_in  # the noisy signal took the input's memory


def test_memoised_unbalance_distribution_equals_the_rotors():
    sc = Scenario(n_sensors=8)
    layout = tuple(rig_unbalances(sc))
    for e in (np.zeros(5), np.array([1.0, -2.0, 0.5, 3.0, -1.0])):
        rotor = varied_rig_config(sc, e).build()
        E = assembly._unbalance_distribution(rotor, layout)
        assert np.array_equal(E, rotor.unbalance_distribution(list(layout)))
        assert not E.flags.writeable


# -- deferred displacement noise (environments) ---------------------------------------
@pytest.mark.parametrize("fault", _FAULTS, ids=lambda f: "none" if f is None else f.fault_type)
def test_deferred_noise_rows_give_measure_bit_for_bit(fault):
    chain = MeasurementChain(1e-7)
    fs, n, ny = 10_000.0, 1000, 4
    rng = np.random.default_rng(5)
    y = 1e-5 * rng.standard_normal((n, ny))
    speed, angle = np.full(n, 300.0), 300.0 * np.arange(n) / fs
    ref = chain.measure(y, speed, angle, fs, np.random.default_rng(9), fault,
                        np.random.default_rng(10))
    if not chain.can_defer_noise(fault):
        assert fault.fault_type == "sensor_frozen"
        with pytest.raises(ValueError, match="can_defer_noise"):
            chain.measure_deferred(y, speed, angle, fs, np.random.default_rng(9), fault)
        return
    y0, sp, an, noise = chain.measure_deferred(y, speed, angle, fs, np.random.default_rng(9),
                                               fault, np.random.default_rng(10))
    out = y0.copy()
    start = 0
    for k in (1, 7, 100, 392, 500):  # uneven blocks, in order
        noise.add_to(out[start : start + k], start)
        start += k
    assert start == n
    assert np.array_equal(out, ref[0])
    assert np.array_equal(sp, ref[1]) and np.array_equal(an, ref[2])
    with pytest.raises(ValueError, match="next undrawn sample"):
        noise.add_to(out[:5], 0)


def test_no_deferral_with_lowpass_or_tachometer_noise():
    for chain in _CHAINS[1:4]:
        assert not chain.can_defer_noise()
    assert MeasurementChain(0.0).can_defer_noise()


@pytest.mark.parametrize(
    "scenario, overrides",
    [("sensor-faults", {}), ("quick", {"lowpass_hz": 300.0}),
     ("quick", {"tach_speed_noise_std_rad_s": 0.5})],
)
def test_env_frames_with_deferred_noise_equal_make_episode(scenario, overrides):
    import gymnasium as gym

    import rotorfdi_bench.envs  # noqa: F401  (registers the environments)

    env = gym.make("RotorFDI-v0", scenario=scenario, frame_s=0.01, scenario_overrides=overrides,
                   terminate_on_alarm=False)
    sc = env.unwrapped.scenario
    for seed in (3, 4, 8):
        obs, _ = env.reset(seed=seed)
        rec = assembly.make_episode(sc, seed, fast_truth=True)
        k, n_s = obs.shape[0], sc.n_sensors
        for f in range(4):
            # the environment simulates lazily: equal to rounding (tests/test_env_lazy.py)
            peak = np.abs(rec.y).max()
            assert np.abs(obs[:, :n_s] - rec.y[f * k : (f + 1) * k]).max() <= 1e-12 * peak
            assert np.array_equal(obs[:, n_s], rec.speed_rad_s[f * k : (f + 1) * k])
            obs, *_ = env.step(0)
        raw = env.unwrapped._batch.raw_frames(0)
        assert np.abs(raw[..., :n_s].reshape(-1, n_s) - rec.y[: 5 * k]).max() <= 1e-12 * peak


def test_varied_model_sensor_names_are_its_configs():
    from rotorfdi_bench.episodes.perturbed import fast_truth_state_space

    sc = Scenario(n_sensors=8)
    model = fast_truth_state_space(sc, np.array([1.0, -1.0, 2.0, 0.5, 0.3]))
    names = list(model.sensor_names)  # read before the varied config is built
    assert names == [s.name for s in varied_rig_config(sc, model.rotor._config.args[1]).sensors]
    assert names == [s.name for s in model.rotor.config.sensors]  # config built now


def test_piece_matrices_keys_are_per_episode_with_shared_new_discretisations():
    """The keys that decide whether a piece reuses the last piece's doubling are one per
    episode, also when two episodes of the stack need the same new discretisation (a
    local variable of the new-matrix branch overwrote them with the unique keys)."""
    from rotorfdi_bench.sim.profiles import ConstantSpeed
    from rotorfdi_bench.sim.system import FaultTiming, TruthSystem

    rng = np.random.default_rng(3)
    n = 4
    A0 = -np.eye(n) + 0.1 * rng.standard_normal((n, n))
    system = TruthSystem(A0, 0.01 * rng.standard_normal((n, n)), np.zeros((n, 1)),
                         rng.standard_normal((2, n)), rng.standard_normal((n, 2)))
    items = [(system, ConstantSpeed(300.0), FaultTiming(), np.zeros(n)) for _ in range(3)]
    pieces = [exact._pieces(100, it[2], False, 1) for it in items]
    X = np.zeros((3, n))
    Phis, _, keys = exact._piece_matrices(items, range(3), pieces, 0, [300.0] * 3, X,
                                          1e-4, n + 2, {})
    assert len(keys) == 3 and keys[0] == keys[1] == keys[2]
    _, _, again = exact._piece_matrices(items, range(3), pieces, 0, [300.0] * 3, X,
                                        1e-4, n + 2, {})
    assert again == keys and np.array_equal(Phis[0], Phis[2])
