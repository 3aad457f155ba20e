"""RotorFDI-v0: Gymnasium API, determinism, observation contents, reward formula."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rotorfdi_bench  # noqa: F401  (registers the environments)
from rotorfdi_bench.envs import RotorFDIEnv
from rotorfdi_bench.episodes.assembly import make_episode

FAST = {"scenario": "quick", "frame_s": 0.05}


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scenario": "quick"},
        {"scenario": "quick", "frame_samples": 1},
        {"scenario": "quick", "include_angle": True, "terminate_on_alarm": False},
    ],
)
def test_check_env_warnings_as_errors(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("rotorfdi_bench:RotorFDI-v0", **kwargs)
        check_env(env.unwrapped)
        env.close()


def test_check_env_isolation_variant():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(
            "rotorfdi_bench:RotorFDIIsolation-v0",
            scenario="quick",
            scenario_overrides={"fault_types": ["disc_unbalance", "sensor_bias"]},
        )
        check_env(env.unwrapped)
    # location-level classes (issue 10): both discs and every sensor of the 4-sensor rig
    assert env.action_space == gym.spaces.Discrete(7)
    assert env.unwrapped.fault_classes == (
        "unbalance_left_disc", "unbalance_right_disc", "sensor_1", "sensor_2", "sensor_3",
        "sensor_4")


def test_spaces_and_frames_match_make_episode():
    # fast_truth=False: bit for bit the benchmark's episode (the default's fast truth model
    # is compared in test_default_frames_are_the_fast_truth_episode)
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST, fast_truth=False)
    assert env.action_space == gym.spaces.Discrete(2)
    assert env.observation_space.shape == (500, 5)
    obs, info = env.reset(seed=21)
    rec = make_episode("quick", 21)
    np.testing.assert_array_equal(obs[:, :4], rec.y[:500])
    np.testing.assert_array_equal(obs[:, 4], rec.speed_rad_s[:500])
    assert info["episode_seed"] == 21 and info["t_s"] == pytest.approx(0.0499)
    obs2, *_ = env.step(0)
    np.testing.assert_array_equal(obs2[:, :4], rec.y[500:1000])


def test_default_frames_are_the_fast_truth_episode():
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST)
    obs, info = env.reset(seed=21)
    fast = make_episode("quick", 21, fast_truth=True)
    # simulated lazily (the first frames at reset): equal to the unsplit recursion to
    # rounding (tests/test_env_lazy.py), the speed bit for bit
    peak = np.abs(fast.y).max()
    assert np.abs(obs[:, :4] - fast.y[:500]).max() <= 1e-12 * peak
    np.testing.assert_array_equal(obs[:, 4], fast.speed_rad_s[:500])
    exact = make_episode("quick", 21)
    scale = np.abs(exact.y).max()
    assert np.abs(obs[:, :4] - exact.y[:500]).max() <= 1e-7 * scale
    assert info["fault_type"] == exact.truth.fault_type


def test_same_seed_same_episode_and_reset_sequence():
    e1 = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST)
    e2 = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST)
    o1, i1 = e1.reset(seed=5)
    o2, i2 = e2.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(3):  # following episodes drawn from the env generator
        o1, i1 = e1.reset()
        o2, i2 = e2.reset()
        np.testing.assert_array_equal(o1, o2)
        assert i1 == i2


def _run(env, options, alarm_at_s=None, seed=3):
    obs, info = env.reset(seed=seed, options=options)
    total, steps = 0.0, 0
    while True:
        a = int(alarm_at_s is not None and info["t_s"] + 1e-9 >= alarm_at_s)
        obs, r, term, trunc, info = env.step(a)
        total += r
        steps += 1
        if term or trunc:
            return total, term, trunc, info, steps


def test_reward_formula():
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST)
    faulty = {"fault_type": "disc_unbalance", "onset_s": 0.2}
    # decision on the frame ending at t = 0.2999 s: delay 0.0999 s -> 2^(-0.999)
    total, term, trunc, info, _ = _run(env, faulty, alarm_at_s=0.29)
    assert term and not trunc and info["detected"]
    assert total == pytest.approx(2.0 ** (-0.0999 / 0.1))
    assert info["detection_delay_s"] == pytest.approx(0.0999)
    # never alarm: missed at the horizon
    total, term, trunc, info, steps = _run(env, faulty)
    assert trunc and not term and total == pytest.approx(-1.0) and steps == 12  # 0.6 s / 0.05 s
    # false alarm in a healthy episode ends it with -A_fp
    total, term, _, info, _ = _run(env, {"fault_type": "none"}, alarm_at_s=0.1)
    assert term and total == pytest.approx(-0.11) and info["n_false_alarms"] == 1
    # false alarm in a faulty episode with termination: -A_fp - A_fn
    total, *_ = _run(env, faulty, alarm_at_s=0.1)
    assert total == pytest.approx(-1.11)
    # without termination: one false alarm event, then the detection counts
    env2 = gym.make("rotorfdi_bench:RotorFDI-v0", terminate_on_alarm=False, **FAST)
    total, term, trunc, info, _ = _run(env2, faulty, alarm_at_s=0.1)
    assert trunc and not term and info["n_false_alarms"] == 1 and info["detected"]
    # the alarm that is on at the onset frame (t = 0.2499 s) detects with delay 0.0499 s
    assert total == pytest.approx(-0.11 + 2.0 ** (-0.0499 / 0.1))
    # warm-up: alarms before warmup_s are ignored
    env3 = gym.make("rotorfdi_bench:RotorFDI-v0", warmup_s=0.3, terminate_on_alarm=False, **FAST)
    total, *_, info, _ = _run(env3, {"fault_type": "none"}, alarm_at_s=0.0)
    assert info["n_false_alarms"] == 1 and total == pytest.approx(-0.11)


def test_isolation_reward():
    env = gym.make(
        "rotorfdi_bench:RotorFDIIsolation-v0",
        scenario="quick",
        frame_s=0.05,
        scenario_overrides={"fault_types": ["disc_unbalance", "sensor_bias"]},
    )
    opts = {"fault_type": "sensor_bias", "onset_s": 0.2, "fault_params": {"sensor": 2}}
    classes = env.unwrapped.fault_classes
    env.reset(seed=1, options=opts)
    for _ in range(5):
        env.step(0)
    # frame ending 0.2999 s, class sensor_3 (sensor index 2, 1-based class name)
    _, r_right, term, _, _ = env.step(1 + classes.index("sensor_3"))
    assert term and r_right == pytest.approx(2.0 ** (-0.999))
    for wrong in ("sensor_2", "unbalance_left_disc"):
        env.reset(seed=1, options=opts)
        for _ in range(5):
            env.step(0)
        _, r_wrong, *_ = env.step(1 + classes.index(wrong))
        assert r_wrong == pytest.approx(0.5 * r_right)


def test_info_ground_truth():
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST)
    _, info = env.reset(seed=2, options={"fault_type": "sensor_gain", "onset_s": 0.12})
    assert set(info) == {
        "t_s",
        "episode_seed",
        "fault_active",
        "fault_type",
        "onset_s",
        "magnitude",
        "n_false_alarms",
        "detected",
        "detection_delay_s",
    }
    assert info["fault_type"] == "sensor_gain" and not info["fault_active"]
    _, _, _, _, info = env.step(0)
    assert not info["fault_active"]  # frame ends at 0.0999 s
    _, _, _, _, info = env.step(0)
    assert info["fault_active"] and info["onset_s"] == pytest.approx(0.12)


def test_bad_arguments():
    with pytest.raises(ValueError, match="frame_s"):
        RotorFDIEnv(scenario="quick", frame_s=1.0)
    with pytest.raises(ValueError, match="frame_samples"):
        RotorFDIEnv(scenario="quick", frame_samples=10**6)
    with pytest.raises(ValueError, match="scenario"):
        RotorFDIEnv(scenario="nope")
    env = RotorFDIEnv(scenario="quick")
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(5)


def test_env_does_not_import_detectors():
    code = (
        "import sys, gymnasium as gym, rotorfdi_bench; "
        "env = gym.make('rotorfdi_bench:RotorFDI-v0', scenario='quick'); env.reset(seed=0); "
        "bad = [m for m in sys.modules if m.startswith('rotorfdi_bench.detectors')]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_reset_options_cannot_change_shapes():
    env = RotorFDIEnv(scenario="quick")
    with pytest.raises(ValueError, match="duration_s"):
        env.reset(seed=0, options={"duration_s": 1.0})
    obs, _ = env.reset(seed=0, options={"noise_std_m": 0.0, "fault_type": "none"})
    assert obs.shape == env.observation_space.shape
