"""RL-ready spaces of RotorFDI-v0: compact repr, flat / float32 / normalised observations,
registered horizon, rgb_array rendering, stable-baselines3's checker."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import rotorfdi_bench  # noqa: F401  (registers the environments)
from rotorfdi_bench.envs import RotorFDIEnv, RotorFDIVectorEnv
from rotorfdi_bench.envs.render import HEIGHT, WIDTH, orbit_pair
from rotorfdi_bench.envs.spaces import DISPLACEMENT_SCALE_M, SPEED_SCALE_RAD_S, FrameBox
from rotorfdi_bench.physics.rig import paper_rig_config

FAST = {"scenario": "quick", "frame_s": 0.05}
RL = {"flat_observation": True, "dtype": "float32", "normalize": True}


def test_observation_space_repr_is_one_short_line():
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST, include_angle=True)
    text = str(env.observation_space)
    assert "\n" not in text and len(text) < 160, text
    assert text == ("FrameBox(shape=(500, 6), float64, columns: s1..s4 in [-1, 1], "
                    "speed in [-1e+04, 1e+04], angle in [0, 6.283])")
    venv = RotorFDIVectorEnv(num_envs=64, **FAST, **RL)
    assert "\n" not in str(venv.observation_space)
    assert venv.observation_space.shape == (64, 500 * 5)


def test_frame_box_is_the_plain_box():
    env = RotorFDIEnv(**FAST)
    space = env.observation_space
    plain = gym.spaces.Box(space.low, space.high, dtype=space.dtype)
    assert isinstance(space, FrameBox) and space == plain and plain == space
    flat = gym.spaces.flatten_space(space)
    assert flat.shape == (500 * 5,)
    np.testing.assert_array_equal(flat.low, space.low.ravel())


def test_flat_float32_normalised_observations_are_the_frame_transformed():
    ref = RotorFDIEnv(**FAST)
    env = RotorFDIEnv(**FAST, **RL)
    scales = np.array([DISPLACEMENT_SCALE_M] * 4 + [SPEED_SCALE_RAD_S])
    o_ref, _ = ref.reset(seed=8)
    o, _ = env.reset(seed=8)
    for _ in range(3):
        assert o.shape == (2500,) and o.dtype == np.float32
        assert env.observation_space.contains(o)
        np.testing.assert_array_equal(o, (o_ref / scales).astype(np.float32).ravel())
        # O(1..10) instead of 1e-5 m next to 1e2 rad/s: what RL libraries need
        assert 0.05 < np.abs(o.reshape(500, 5)[:, :4]).max() < 100.0
        assert 0.0 < o.reshape(500, 5)[0, 4] <= 1.0
        o_ref, *_ = ref.step(0)
        o, *_ = env.step(0)
    flat64 = RotorFDIEnv(**FAST, flat_observation=True)
    o_flat, _ = flat64.reset(seed=8)
    o_ref, _ = ref.reset(seed=8)
    np.testing.assert_array_equal(o_flat.reshape(500, 5), o_ref)  # sample-major
    np.testing.assert_array_equal(flat64.observation_space.low.reshape(500, 5),
                                  ref.observation_space.low)
    lo = env.observation_space.low.reshape(500, 5)[0]
    np.testing.assert_allclose(lo, [-1e5] * 4 + [-10.0])


def test_bad_space_options():
    with pytest.raises(ValueError, match="dtype must be one of"):
        RotorFDIEnv(**FAST, dtype="int8")
    with pytest.raises(ValueError, match="flat_observation must be True or False"):
        RotorFDIEnv(**FAST, flat_observation="yes")
    with pytest.raises(ValueError, match="normalize must be True or False"):
        RotorFDIEnv(**FAST, normalize=1)
    with pytest.raises(RuntimeError, match="reset"):
        RotorFDIEnv(**FAST, render_mode="rgb_array").render()


def test_registered_horizon_is_the_default_episode():
    n_frames = RotorFDIEnv().n_frames  # default scenario and frame length
    assert n_frames == 100
    for env_id in ("RotorFDI-v0", "RotorFDIIsolation-v0"):
        assert gym.spec(env_id).max_episode_steps == n_frames
    env = gym.make("rotorfdi_bench:RotorFDI-v0", scenario="quick")
    assert env.spec.max_episode_steps == 100
    assert isinstance(env, gym.wrappers.TimeLimit)


@pytest.mark.parametrize("kwargs", [RL, {"flat_observation": True}])
def test_stable_baselines3_checker_has_no_warning(kwargs):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = RotorFDIEnv(**FAST, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env)
    with pytest.warns(UserWarning, match="unconventional shape"):  # the 2-D default does warn
        sb3_checker.check_env(RotorFDIEnv(**FAST))


def test_orbit_pair_of_the_paper_rig():
    assert orbit_pair(paper_rig_config(8).sensors) == (0, 1)
    assert orbit_pair(paper_rig_config(4).sensors) == (0, 1)


def test_rgb_array_render_draws_traces_and_changes_per_frame():
    env = RotorFDIEnv(**FAST, render_mode="rgb_array")
    env.reset(seed=3)
    a = env.render()
    assert a.shape == (HEIGHT, WIDTH, 3) and a.dtype == np.uint8
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 20  # lines in several colours
    env.step(0)
    b = env.render()
    assert b.shape == a.shape and np.mean(a != b) > 0.01  # a new frame is a new picture
    env.close()
    assert RotorFDIEnv(**FAST, render_mode="ansi").reset(seed=3) is not None


def test_render_collection_and_record_video(tmp_path):
    env = gym.wrappers.RenderCollection(
        gym.make("rotorfdi_bench:RotorFDI-v0", **FAST, render_mode="rgb_array"))
    env.reset(seed=1)
    env.step(0)
    frames = env.render()
    assert len(frames) == 2 and frames[0].shape == (HEIGHT, WIDTH, 3)
    pytest.importorskip("moviepy")
    env = gym.make("rotorfdi_bench:RotorFDI-v0", **FAST, render_mode="rgb_array",
                   terminate_on_alarm=False)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "video"), episode_trigger=lambda i: True,
                                   disable_logger=True)
    env.reset(seed=1)
    for _ in range(3):
        env.step(0)
    env.close()
    videos = list((tmp_path / "video").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
