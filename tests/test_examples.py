"""The example user detector (examples/custom_detector.py) against the public contract.

It is loaded the way a user loads it: ``examples.custom_detector`` from the repository
root (put on ``sys.path`` here, as ``PYTHONPATH=.`` does on the command line), and by
its ``module:Class`` string through ``get_detector``, the runner and the CLI.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from examples.custom_detector import SynchronousChangeDetector  # noqa: E402
from rotorfdi_bench.detectors import BaseDetector, ResidualEvaluator, get_detector  # noqa: E402
from rotorfdi_bench.episodes.assembly import make_episode, make_episodes  # noqa: E402
from rotorfdi_bench.episodes.designkit import DesignKit  # noqa: E402
from rotorfdi_bench.episodes.recording import Frame  # noqa: E402
from rotorfdi_bench.episodes.scenario import Scenario  # noqa: E402
from rotorfdi_bench.harness.suites import load_suite  # noqa: E402

PATH = "examples.custom_detector:SynchronousChangeDetector"


def _det(**params) -> SynchronousChangeDetector:
    """The example detector with (nested) parameters on top of its own defaults."""
    return SynchronousChangeDetector().set_params(**params)
N_CAL = 4  # calibration episodes in these tests (the suite uses 10)


@pytest.fixture(scope="module")
def scenario():
    return Scenario.from_dict(load_suite("quick").scenario)


@pytest.fixture(scope="module")
def kit(scenario):
    return DesignKit(scenario)


@pytest.fixture(scope="module")
def fitted(kit):
    return _det(evaluator__n_calibration=N_CAL, evaluator__calibration_seed=1).fit(kit)


@pytest.fixture(scope="module")
def faulty(scenario):
    # seeds far from the quick suite's test seeds (100000...)
    return make_episodes(
        scenario, [11, 12, 13], overrides={"fault_type": "disc_unbalance", "onset_s": 0.33}
    )


@pytest.fixture(scope="module")
def healthy(scenario):
    return make_episodes(scenario, [21, 22, 23, 24], overrides={"fault_type": "none"})


# ---- parameters --------------------------------------------------------------------------
def test_init_only_stores_params_and_round_trips():
    det = SynchronousChangeDetector(
        demod_cutoff_hz=12.0, evaluator=ResidualEvaluator(window_s=0.02, n_calibration=3)
    )
    params = det.get_params()
    assert set(vars(det)) == set(det.get_params(deep=False))  # no work, no hidden state
    assert params["demod_cutoff_hz"] == 12.0 and params["evaluator__n_calibration"] == 3
    clone = SynchronousChangeDetector(**det.get_params(deep=False))
    assert clone.get_params() == params
    assert get_detector(PATH, **params).get_params() == params
    assert isinstance(get_detector(PATH), BaseDetector)
    assert clone.set_params(evaluator__window_s=0.03) is clone
    assert clone.get_params()["evaluator__window_s"] == 0.03
    with pytest.raises(ValueError, match="unknown parameter"):
        clone.set_params(no_such_param=1)
    assert repr(det).startswith("SynchronousChangeDetector(demod_cutoff_hz=12.0")


def test_fit_returns_self_and_learned_attributes(kit, fitted):
    det = _det(evaluator__n_calibration=N_CAL, evaluator__calibration_seed=1)
    assert det.fit(kit) is det
    learned = {k for k in vars(det) if not k.startswith("_")} - set(det.get_params())
    assert learned and all(k.endswith("_") for k in learned)
    assert {"threshold_", "evaluator_", "design_info_", "sos_"} <= learned
    assert np.isfinite(det.threshold_) and det.threshold_ > 0
    # deterministic fit; the parameters are untouched by fitting
    assert det.threshold_ == fitted.threshold_
    assert det.get_params() == _det(
        evaluator__n_calibration=N_CAL, evaluator__calibration_seed=1
    ).get_params()
    # auto cut-off: min(25 Hz, half the 47 Hz running speed)
    assert det.demod_cutoff_hz_ == pytest.approx(0.5 * 295.31 / (2 * np.pi))
    assert det.design_info_["n_calibration"] == N_CAL


def test_healthy_amplitude_matches_direct_phasor(kit, fitted):
    """Independent reference: 2 mean(y e^{-i phi}) over the baseline window."""
    n0, n1 = fitted.baseline_n_
    amps = []
    for rec in kit.calibration_episodes(N_CAL, seed=1):
        z = 2.0 * np.mean(rec.y[n0:n1] * np.exp(-1j * rec.angle_rad[n0:n1])[:, None], axis=0)
        amps.append(np.abs(z))
    np.testing.assert_allclose(fitted.healthy_amplitude_m_, np.median(amps, axis=0), rtol=0.02)
    assert np.all(fitted.healthy_amplitude_m_ > 10 * kit.noise_std_m)


def test_demodulation_of_a_pure_sinusoid(fitted):
    """A synthetic 1x signal A cos(phi + theta) gives the phasor A e^{i theta}: the
    residual is only the 2x image, attenuated by the Butterworth gain
    |H(2 f)| = 1 / sqrt(1 + (2 f / f_c)^(2 N)), while it stays; a phasor step shows up
    with its exact size once the filter has settled."""
    fs = fitted.sample_rate_hz_
    n = int(0.8 * fs)
    t = np.arange(n) / fs
    f_hz = 47.0
    phi = 2 * np.pi * f_hz * t
    amp = np.array([1e-4, 2e-4, 5e-5, 1e-4])
    theta = np.array([0.3, -1.0, 2.0, 0.0])
    y = amp * np.cos(phi[:, None] + theta)
    step = 2e-5 * np.exp(1j * 0.7)  # phasor change of sensor 0 at 0.35 s
    k_step = int(0.35 * fs)
    y[k_step:, 0] += (step * np.exp(1j * phi[k_step:])).real
    fitted.reset()
    r = fitted._generator_process(
        Frame(y, np.full(n, 2 * np.pi * f_hz), phi, np.zeros((n, 2)), t))
    assert r.shape == (n, 8)
    n1 = fitted.baseline_n_[1]
    assert np.all(r[:n1] == 0.0)
    gain_2x = 1.0 / np.sqrt(1.0 + (2 * f_hz / fitted.demod_cutoff_hz_) ** (2 * 4))
    ripple = np.abs(r[n1:k_step, :4] + 1j * r[n1:k_step, 4:]).max(axis=0)
    np.testing.assert_allclose(ripple, amp * gain_2x, rtol=0.15)
    # mean over 10 revolutions from 0.5 s: the 2x ripple averages out
    a, b = int(0.5 * fs), int(0.5 * fs) + int(round(10 / f_hz * fs))
    mean = r[a:b, :4].mean(axis=0) + 1j * r[a:b, 4:].mean(axis=0)
    # what is left is the baseline's error: the tail of the filter's start transient and
    # a non-integer number of 2x cycles in the baseline window, well below 0.1 % of the
    # 1x amplitude
    err = np.abs(mean - np.array([step, 0, 0, 0]))
    assert np.all(err < 1e-3 * amp)
    fitted.reset()


# ---- streaming == whole episode --------------------------------------------------------------
@pytest.mark.parametrize("which", ["faulty", "healthy"])
def test_score_equals_streaming_update(fitted, faulty, healthy, which):
    rec = (faulty if which == "faulty" else healthy)[0].without_truth()
    whole = fitted.score(rec)
    fitted.reset()
    rng = np.random.default_rng(5)
    scores, alarms, block_alarms = [], [], []
    a = 0
    while a < rec.n_samples:
        b = min(rec.n_samples, a + int(rng.integers(1, 400)))
        frame = rec.frame(a, b)
        s, al, _ = fitted.update_block(frame)
        scores.append(s)
        alarms.append(al)
        block_alarms.append(bool(np.any(al)))
        a = b
    np.testing.assert_array_equal(np.concatenate(alarms), whole.alarms)
    # equal to round-off, not bit for bit: the evaluator's window sums group the BLAS
    # products by block (base.BaseDetector: streaming equals score() to 1e-12)
    np.testing.assert_allclose(np.concatenate(scores), whole.scores, rtol=1e-12, atol=0)
    # update() (the policy's call) answers "any alarm in this block"
    fitted.reset()
    a, got = 0, []
    for b in np.cumsum([len(x) for x in alarms]):
        got.append(fitted.update(rec.frame(a, int(b)))[1])
        a = int(b)
    assert got == block_alarms
    assert whole.alarmed == (which == "faulty")


def test_pickle_round_trip_scores_identically(fitted, faulty):
    rec = faulty[1].without_truth()
    clone = pickle.loads(pickle.dumps(fitted))
    np.testing.assert_array_equal(clone.score(rec).scores, fitted.score(rec).scores)


# ---- detection -------------------------------------------------------------------------------
def test_detects_injected_fault_soon_after_onset(fitted, faulty):
    for rec in faulty:
        res = fitted.score(rec.without_truth())
        assert res.alarmed
        assert 0.33 <= res.first_alarm_s < 0.33 + 0.06  # never before the onset
        assert res.scores.max() > 10 * fitted.threshold_


def test_quiet_on_fault_free_episodes(fitted, healthy):
    for rec in healthy:
        res = fitted.score(rec.without_truth())
        assert not res.alarmed
        assert res.scores.max() < fitted.threshold_


def test_smaller_fault_still_detected(fitted, scenario):
    rec = make_episode(scenario, 31, overrides={"fault_type": "disc_unbalance",
                                                "onset_s": 0.3, "magnitude": 0.25})
    res = fitted.score(rec.without_truth())
    assert res.alarmed and res.first_alarm_s >= 0.3


def test_bad_parameters_name_the_parameter(kit):
    with pytest.raises(ValueError, match="warmup_s"):
        _det(evaluator__warmup_s=0.1, baseline_end_s=0.2, evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="baseline_start_s"):
        _det(baseline_start_s=0.2, baseline_end_s=0.1, evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="demod_cutoff_hz"):
        _det(demod_cutoff_hz=6000.0, evaluator__n_calibration=1).fit(kit)
    with pytest.raises(ValueError, match="demod_order"):
        _det(demod_order=0, evaluator__n_calibration=1).fit(kit)


# ---- through the harness by its module:Class string ------------------------------------------
def test_runs_through_the_runner_by_import_path(tmp_path):
    from rotorfdi_bench.harness.runner import parse_detector_list, run_suite

    suite = dataclasses.replace(load_suite("quick"), n_test_episodes=4, n_calibration_episodes=3,
                                n_examples=0)
    specs = parse_detector_list(None, [PATH], suite)
    assert [s.name for s in specs] == [PATH]
    res = run_suite(suite, specs, tmp_path / "run", workers=1, progress=False)
    row = res.leaderboard.set_index("detector").loc[PATH]
    assert row["n_episodes"] == 4 and row["n_errors"] == 0
    assert row["n_faulty"] >= 1 and row["n_fault_free"] >= 1
    assert row["detection_rate"] == 1.0 and row["false_alarm_rate"] == 0.0
    assert row["detector_class"] == "examples.custom_detector.SynchronousChangeDetector"
    # the runner gave the detector the suite's calibration count and seed (one design per rig)
    designs = sorted((tmp_path / "run" / "designs").glob("*.json"))
    assert len(designs) == suite.n_rigs == 2
    assert all('"n_calibration": 3' in d.read_text() for d in designs)


def test_cli_command_of_the_readme(tmp_path):
    """``PYTHONPATH=. rotorfdi-bench run --suite quick --detector ...`` from the repo root."""
    script = Path(sys.executable).with_name("rotorfdi-bench")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "rotorfdi_bench.cli"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO_ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    out = tmp_path / "mine"
    proc = subprocess.run(
        cmd + ["run", "--suite", "quick", "--detector", PATH, "--out", str(out),
               "--workers", "1", "--max-episodes", "2", "--no-progress", "--format", "markdown"],
        cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert PATH in proc.stdout and "| 2 |" in proc.stdout
    board = subprocess.run(cmd + ["leaderboard", str(out)], cwd=REPO_ROOT, env=env,
                           capture_output=True, text=True, timeout=60)
    assert board.returncode == 0 and PATH in board.stdout
