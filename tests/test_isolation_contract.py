"""Isolating detectors: score() equals streaming, detection-only detectors unchanged,
and the isolation environment's reward agrees with the harness (issue 10)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import rotorfdi_bench  # noqa: F401  (registers the environments)
from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.detectors.isolation import IsolationResult
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.harness.scoring import score_episode
from rotorfdi_bench.harness.scoring.isolation import score_isolation
from rotorfdi_bench.sim.faults import ISOLATION_CLASSES, isolation_class

FAST_EVAL = {"evaluator__n_calibration": 4}


@pytest.fixture(scope="module")
def kit():
    return DesignKit("quick")


@pytest.fixture(scope="module")
def oracle_iso(kit):
    return get_detector("oracle-iso", **FAST_EVAL).fit(kit)


def test_score_equals_streaming(oracle_iso):
    det = oracle_iso
    rec = make_episode("quick", 3, overrides={"fault_type": "sensor_frozen", "onset_s": 0.3,
                                               "fault_params": {"sensor": 0}}).without_truth()
    res = det.score(rec)
    assert isinstance(res, IsolationResult)
    assert res.classes.shape == res.alarms.shape and res.alarms.any()
    assert set(res.classes[res.alarms]) <= set(det.isolation_classes_)
    assert (res.classes[~res.alarms] == "").all()
    np.testing.assert_allclose(res.class_scores.sum(axis=1), 1.0)
    det.reset()
    parts, k, sizes = [], 0, [1, 7, 250, 1000, 3]
    i = 0
    while k < rec.n_samples:
        b = min(sizes[i % len(sizes)], rec.n_samples - k)
        parts.append(det.update_isolation_block(rec.frame(k, k + b)))
        k += b
        i += 1
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), res.alarms)
    np.testing.assert_array_equal(np.concatenate([p[3] for p in parts]), res.classes)
    np.testing.assert_allclose(np.concatenate([p[4] for p in parts]), res.class_scores,
                               rtol=1e-7, atol=1e-9)
    # update_isolation: the class of the block's last alarmed sample
    det.reset()
    first = int(np.flatnonzero(res.alarms)[0])
    _, alarm, cls = det.update_isolation(rec.frame(0, first + 1))
    assert alarm and cls == res.classes[first]


def test_design_info_names_the_classes(oracle_iso):
    info = oracle_iso.design_info_
    assert info["isolation_classes"] == list(oracle_iso.isolation_classes_)
    assert set(info["isolation_classes"]) <= set(ISOLATION_CLASSES)


def test_detection_only_detectors_unchanged(kit):
    det = get_detector("observer", **FAST_EVAL).fit(kit)
    res = det.score(make_episode("quick", 4).without_truth())
    assert not hasattr(res, "classes")


def test_bad_hypotheses_are_named(kit):
    with pytest.raises(ValueError, match="hypotheses"):
        get_detector("oracle-iso", hypotheses=["sensor_9"], **FAST_EVAL).fit(kit)


ENV_FAULTS = {"fault_types": ["disc_unbalance", "sensor_bias"]}


def _env_return(seed, opts, action_of_frame, frame_s=0.01):
    env = gym.make("rotorfdi_bench:RotorFDIIsolation-v0", scenario="quick", frame_s=frame_s,
                   terminate_on_alarm=False, scenario_overrides=ENV_FAULTS)
    env.reset(seed=seed, options=opts)
    total, f, done = 0.0, 0, False
    while not done:
        _, r, term, trunc, _ = env.step(action_of_frame(f))
        total += r
        f += 1
        done = term or trunc
    return total, env.unwrapped.fault_classes


@pytest.mark.parametrize("reported", ["sensor_2", "sensor_3"])
def test_env_isolation_reward_agrees_with_harness(reported):
    """The env pays the full detection reward exactly when the harness counts the
    isolation as correct (class at the first true alarm), else ``wrong_class_factor``."""
    opts = {"fault_type": "sensor_bias", "onset_s": 0.2, "fault_params": {"sensor": 1}}
    rec = make_episode("quick", 5, overrides={**opts, **ENV_FAULTS})
    fs, k = rec.sample_rate_hz, int(round(0.01 * rec.sample_rate_hz))
    alarm_frame = 25  # decision at the frame's last sample, 0.2599 s
    alarms = np.zeros(rec.n_samples, bool)
    alarms[(alarm_frame + 1) * k - 1:] = True
    classes = np.where(alarms, reported, "").astype(object)
    true = isolation_class(rec.truth.fault_type, rec.truth.params)
    iso = score_isolation(alarms, classes, fs, rec.truth.onset_s, true)
    ep = score_episode(alarms, fs, onset_s=rec.truth.onset_s, fault_type="sensor_bias")

    env_classes = gym.make("rotorfdi_bench:RotorFDIIsolation-v0", scenario="quick",
                           scenario_overrides=ENV_FAULTS).unwrapped.fault_classes

    def action(f):
        return 0 if f < alarm_frame else 1 + env_classes.index(reported)

    total, _ = _env_return(5, opts, action)
    expected = 2.0 ** (-ep.detection_delay_s / 0.1) * (1.0 if iso["isolation_correct"] else 0.5)
    assert total == pytest.approx(expected)
    assert iso["isolation_correct"] is (reported == "sensor_2")
    assert math.isclose(ep.detection_delay_s, alarm_frame * 0.01 + 0.0099 - 0.2)


def test_decision_function_and_predict_of_isolators(oracle_iso):
    """The scikit-learn style aliases: scores and alarms of score(), for every isolator."""
    import importlib

    from rotorfdi_bench.detectors.base import BaseDetector
    from rotorfdi_bench.detectors.registry import BUILTIN_ISOLATORS

    for path in BUILTIN_ISOLATORS.values():  # inherited unchanged: same meaning everywhere
        module, name = path.split(":")
        cls = getattr(importlib.import_module(module), name)
        assert cls.predict is BaseDetector.predict, name
        assert cls.decision_function is BaseDetector.decision_function, name
    rec = make_episode("quick", 3, overrides={"fault_type": "sensor_frozen", "onset_s": 0.3,
                                               "fault_params": {"sensor": 0}})
    res = oracle_iso.score(rec.without_truth())
    np.testing.assert_array_equal(oracle_iso.predict(rec), res.alarms)
    np.testing.assert_array_equal(oracle_iso.decision_function(rec), res.scores)
