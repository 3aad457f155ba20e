"""Lazily simulated episodes (make_episodes_lazy) against the whole-episode simulation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rotorfdi_bench.envs  # noqa: F401  (registers the environments)
from rotorfdi_bench.envs._core import LAZY_FRAMES
from rotorfdi_bench.episodes.assembly import (
    make_episode,
    make_episodes,
    make_episodes_deferred_noise,
)
from rotorfdi_bench.episodes.lazy import make_episodes_lazy

CASES = [
    ("paper-8sensor", None),
    ("quick", {"fault_type": "disc_unbalance", "onset_s": 0.3}),
    ("quick", {"fault_type": "disc_unbalance", "onset_s": 0.01}),  # onset in the first part
    ("quick", {"fault_type": "bearing_stiffness", "onset_s": 0.2}),
]


@pytest.mark.parametrize("name, overrides", CASES)
def test_lazy_episode_equals_the_whole_one_to_rounding(name, overrides):
    seeds = [3, 4, 5]
    lazy = make_episodes_lazy(name, seeds, 400, overrides=overrides)
    whole = make_episodes_deferred_noise(name, seeds, overrides=overrides, fast_truth=True)
    noisy = make_episodes(name, seeds, overrides=overrides, fast_truth=True)
    for (rec, noise, pending), (ref, _), full in zip(lazy, whole, noisy, strict=True):
        assert pending is not None and pending.start == 400
        peak = np.abs(ref.y).max()
        # the first part is its own recursion: rounding differences only
        assert np.abs(rec.y[:400] - ref.y[:400]).max() <= 1e-12 * peak
        pending.fill()
        assert pending.start == ref.n_samples
        # the rest continues from the carried state (measured: <= 8e-14 of the peak)
        assert np.abs(rec.y - ref.y).max() <= 1e-12 * peak
        for attr in ("speed_rad_s", "angle_rad", "u"):
            assert np.array_equal(getattr(rec, attr), getattr(ref, attr)), attr
        assert np.array_equal(rec.truth.fault_active, ref.truth.fault_active)
        assert rec.truth.fault_type == ref.truth.fault_type and rec.meta == ref.meta
        y = rec.y.copy()
        noise.add_to(y, 0)  # the same noise draws as the whole episode's measurement
        assert np.abs(y - full.y).max() <= 1e-12 * peak


def test_split_at_a_fault_piece_boundary_is_bit_for_bit():
    """A split inside a ramp moves to its end, where the exact path starts a new piece
    from the carried state anyway: the same products as unsplit."""
    ov = {"fault_type": "disc_unbalance", "onset_s": 0.002, "ramp_s": 0.05}
    (rec, _, pending), = make_episodes_lazy("quick", [7], 400, overrides=ov)
    assert pending.start == 20 + 500  # onset sample + ramp samples
    pending.fill()
    ref, _ = make_episodes_deferred_noise("quick", [7], overrides=ov, fast_truth=True)[0]
    assert np.array_equal(rec.y, ref.y)


@pytest.mark.parametrize("name, overrides", [
    ("runup", None),  # variable speed
    ("quick", {"fault_type": "sensor_bias", "onset_s": 0.2}),  # acts on the whole signal
])
def test_episodes_without_a_lazy_form_are_simulated_whole(name, overrides):
    (rec, noise, pending), = make_episodes_lazy(name, [3], 400, overrides=overrides)
    ref, _ = make_episodes_deferred_noise(name, [3], overrides=overrides, fast_truth=True)[0]
    assert pending is None
    assert np.array_equal(rec.y, ref.y)


def test_environment_fills_the_rest_when_the_episode_gets_there():
    env = gym.make("RotorFDI-v0", scenario="quick", frame_s=0.01, terminate_on_alarm=False,
                   max_episode_steps=-1)
    obs, _ = env.reset(seed=11)
    batch = env.unwrapped._batch
    k = env.unwrapped.config.frame_samples
    assert batch._pending[0] is not None and batch._rows[0] == LAZY_FRAMES * k
    frames = [obs]
    for _ in range(env.unwrapped.n_frames - 1):
        frames.append(env.step(0)[0])
    assert batch._pending[0] is None
    ref = make_episode("quick", 11, fast_truth=True)
    got = np.concatenate(frames)
    n = got.shape[0]
    assert np.abs(got[:, :4] - ref.y[:n]).max() <= 1e-12 * np.abs(ref.y).max()
    assert np.array_equal(got[:, 4], ref.speed_rad_s[:n])
    # fast_truth=False: the benchmark episode, simulated whole (bit for bit, test_env.py)
    exact = gym.make("RotorFDI-v0", scenario="quick", fast_truth=False)
    exact.reset(seed=11)
    assert exact.unwrapped._batch._pending[0] is None
