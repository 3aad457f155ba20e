"""RotorFDI-v0 resets without a seed, served from episodes made ahead in batches.

Every reference here is the episode made alone: ``reset(seed=s)`` of a second environment
with the seed the first one drew (or ``make_episodes_lazy`` with one seed).
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import rotorfdi_bench.envs  # noqa: F401  (registers the environments)
from rotorfdi_bench.envs.rotor_fdi import _SEED_LIMIT, PREFETCH
from rotorfdi_bench.episodes.lazy import make_episodes_lazy

KW = {"scenario": "quick", "frame_s": 0.01}


def _play(env, first_obs, actions):
    """Frames, rewards and flags of one episode under ``actions`` (cycled)."""
    frames, rewards = [first_obs], []
    i = 0
    while True:
        obs, r, te, tr, _ = env.step(actions[i % len(actions)])
        frames.append(obs)
        rewards.append(r)
        i += 1
        if te or tr:
            return np.array(frames), rewards, (te, tr)


def _alone(seed, actions, options=None, **kwargs):
    env = gym.make("RotorFDI-v0", **{**KW, **kwargs})
    obs, info = env.reset(seed=seed, options=options)
    return _play(env, obs, actions), info


def test_lazy_batch_equals_one_by_one_bit_for_bit():
    seeds = [3, 4, 5, 6, 7]
    batch = make_episodes_lazy("paper-8sensor", seeds, 400)
    for s, (rec, _, pending) in zip(seeds, batch, strict=True):
        (ref, _, ref_pending), = make_episodes_lazy("paper-8sensor", [s], 400)
        assert np.array_equal(rec.y[:400], ref.y[:400])
        pending.fill()
        ref_pending.fill()
        assert np.array_equal(rec.y, ref.y)
        assert np.array_equal(rec.speed_rad_s, ref.speed_rad_s)
        assert np.array_equal(rec.angle_rad, ref.angle_rad)


@pytest.mark.parametrize("kwargs", [{}, {"fast_truth": False}])
def test_seedless_resets_play_the_episodes_of_their_drawn_seeds_bit_for_bit(kwargs):
    env = gym.make("RotorFDI-v0", **KW, **kwargs)
    env.reset(seed=1)
    expected_draws = copy.deepcopy(env.unwrapped.np_random)  # the seeds resets must draw
    rng = np.random.default_rng(0)
    for _ in range(2 * PREFETCH + 3):  # past two full batches made ahead
        obs, info = env.reset()
        assert info["episode_seed"] == int(expected_draws.integers(0, _SEED_LIMIT))
        # random alarms: some episodes end at once, some run past the lazily simulated part
        actions = [int(a) for a in (rng.random(12) < 0.15)]
        got = _play(env, obs, actions)
        (ref, ref_info) = _alone(info["episode_seed"], actions, **kwargs)
        assert info == ref_info
        assert np.array_equal(got[0], ref[0])
        assert got[1:] == ref[1:]


def test_batches_grow_to_prefetch_and_a_seed_starts_over(monkeypatch):
    env = gym.make("RotorFDI-v0", **KW)
    batch = env.unwrapped._batch
    sizes = []
    make = batch.make

    def counting(seeds, options=None):
        sizes.append(len(seeds))
        return make(seeds, options)

    monkeypatch.setattr(batch, "make", counting)
    env.reset(seed=5)
    for _ in range(1 + 2 + 4 + 8 + PREFETCH + 1):
        env.reset()
    assert sizes == [1, 1, 2, 4, 8, PREFETCH, PREFETCH]
    sizes.clear()
    env.reset(seed=6)  # a new seed: what was made ahead is dropped
    env.reset()
    env.reset()
    assert sizes == [1, 1, 2]


def test_generator_used_elsewhere_discards_the_episodes_made_ahead():
    env = gym.make("RotorFDI-v0", **KW)
    env.reset(seed=2)
    env.reset()
    env.reset()  # two episodes made ahead now, one still unused
    env.unwrapped.np_random.integers(0, 10)  # someone draws from the generator
    expected = copy.deepcopy(env.unwrapped.np_random).integers(0, _SEED_LIMIT)
    obs, info = env.reset()
    assert info["episode_seed"] == int(expected)
    got = _play(env, obs, [0])
    ref, _ = _alone(info["episode_seed"], [0])
    assert np.array_equal(got[0], ref[0])
    # a new generator assigned by hand alike
    env.unwrapped.np_random = np.random.default_rng(77)
    expected = np.random.default_rng(77).integers(0, _SEED_LIMIT)
    _, info = env.reset()
    assert info["episode_seed"] == int(expected)


@pytest.mark.parametrize("options", [{"fault_type": "disc_unbalance", "onset_s": 0.02},
                                     {"fault_type": "none"}])
def test_reset_options_make_their_episode_alone_and_keep_the_next_ones(options):
    env = gym.make("RotorFDI-v0", **KW)
    env.reset(seed=3)
    seeds = []
    for k in range(6):
        opts = options if k == 3 else None  # within a batch made ahead
        obs, info = env.reset(options=opts)
        seeds.append(info["episode_seed"])
        got = _play(env, obs, [0, 0, 1])
        ref, ref_info = _alone(info["episode_seed"], [0, 0, 1], opts)
        assert info == ref_info
        assert np.array_equal(got[0], ref[0])
    draws = seeding.np_random(3)[0]  # what reset(seed=3) seeds the generator with
    assert seeds == [int(draws.integers(0, _SEED_LIMIT)) for _ in range(6)]
