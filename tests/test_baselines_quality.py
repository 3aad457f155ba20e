"""Quality of the baselines where they used to fail for a defect rather than a limit.

* ``oracle`` on a run-up: the healthy residual (rig mismatch) is ~30x larger at the
  second critical speed than at 50-90 Hz; with the speed-dependent normalisation
  sigma_c(Omega) the paper's disc fault is detected and the fault-free episode is not
  (with one global scale it scored below the threshold set at the critical speed);
* ``signal`` on a constant-speed scenario pools all reference recordings at the one
  speed (before, np.interp on repeated abscissae kept a single rig draw).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from rotorfdi_bench.detectors.evaluation import ResidualEvaluator
from rotorfdi_bench.detectors.oracle import OracleDetector
from rotorfdi_bench.detectors.signal import SignalDetector, synchronous_phasor
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.scenario import get_scenario

# runup test seeds (suite test_start 400000): 400000 fault-free, 400002 left-disc fault
_FAULT_FREE_SEED = 400000
_FAULTY_SEED = 400002


@pytest.fixture(scope="module")
def runup_oracle():
    kit = DesignKit("runup")
    det = OracleDetector(
        speed_step_rad_s=4.0,
        gain_grid_points=6,
        n_scale_speeds=24,
        # the oracle normalises by speed itself (tested here); global evaluation on top
        evaluator=ResidualEvaluator(n_calibration=4, calibration_seed=4, normalisation="global"),
    ).fit(kit)
    return kit, det


def test_oracle_scale_follows_the_critical_speed(runup_oracle):
    kit, det = runup_oracle
    sp, tab = det.scale_speeds_rad_s_, det.residual_scale_
    assert sp.size == 24 and tab.shape == (24, kit.n_sensors)
    # the healthy residual is at the noise floor at low speed and grows towards the
    # second critical speed (~700 rad/s) by more than an order of magnitude
    low = tab[sp < 250].max()
    high = tab[(sp > 600) & (sp < 800)].max()
    assert low < 5 * kit.noise_std_m
    assert high > 10 * low


def test_oracle_detects_the_disc_fault_on_a_runup(runup_oracle):
    kit, det = runup_oracle
    sc = get_scenario("runup")
    healthy = make_episode(sc, _FAULT_FREE_SEED)
    faulty = make_episode(sc, _FAULTY_SEED)
    assert healthy.truth.fault_type == "none" and faulty.truth.fault_type == "disc_unbalance"
    fs = faulty.sample_rate_hz
    rh = det.score(healthy.without_truth())
    rf = det.score(faulty.without_truth())
    assert not rh.alarmed
    onset = int(np.ceil(faulty.truth.onset_s * fs))
    assert not rf.alarms[:onset].any()
    assert rf.alarms[onset:].any()
    # detection within 0.1 s of the onset (the fault adds 41 % unbalance on the left disc)
    assert rf.first_alarm_s - faulty.truth.onset_s < 0.1


def test_oracle_streaming_blocks_and_pickle(runup_oracle):
    kit, det = runup_oracle
    rec = make_episode(get_scenario("runup"), _FAULTY_SEED).without_truth()
    whole = det.score(rec)
    det2 = pickle.loads(pickle.dumps(det))
    det2.reset()
    scores, alarms = [], []
    for a in range(0, rec.n_samples, 777):
        s, al, _ = det2.update_block(rec.frame(a, min(a + 777, rec.n_samples)))
        scores.append(s)
        alarms.append(al)
    np.testing.assert_array_equal(np.concatenate(alarms), whole.alarms)
    # block-lifted per run of equal speed index: equal to rounding, not bit for bit
    scale = np.abs(whole.scores).max()
    np.testing.assert_allclose(np.concatenate(scores), whole.scores, rtol=1e-12, atol=1e-12 * scale)


def test_signal_pools_the_reference_at_a_constant_speed():
    kit = DesignKit("quick")
    det = SignalDetector(
        n_reference_speeds=5,
        n_reference_draws=2,
        evaluator=ResidualEvaluator(n_calibration=2),
    ).fit(kit)
    om = float(det.reference_speeds_rad_s_[0])
    assert det.reference_speeds_rad_s_.shape == (1,)
    draws = []
    for d in range(5):
        rec = kit.fault_free_recording(om, duration_s=det.reference_duration_s, seed=1000 * d)
        k0 = rec.n_samples // 3
        draws.append(synchronous_phasor(rec.y[k0:], rec.angle_rad[k0:]))
    draws = np.array(draws)
    np.testing.assert_allclose(det.reference_phasors_[0], draws.mean(axis=0), rtol=1e-12)
    # the rig-to-rig spread at the first critical speed is a large fraction of |P|:
    # the documented limit of a population reference there
    rel = det.reference_spread_[0] / np.abs(det.reference_phasors_[0])
    assert np.all(rel > 0.1)
