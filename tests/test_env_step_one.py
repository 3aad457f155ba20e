"""The single environment's scalar step against the batched step it restates, bit for bit."""

from __future__ import annotations

import struct

import gymnasium as gym
import numpy as np
import pytest

import rotorfdi_bench  # noqa: F401

KW = {
    "scenario": "quick",
    "frame_s": 0.05,
    "scenario_overrides": {"duration_s": 0.3, "onset_min_s": 0.05, "onset_max_s": 0.25},
}
WEIGHTS = {"tp_weight": 0.7, "fp_weight": 0.3, "fn_weight": 0.9, "delay_half_life_s": 0.03,
           "wrong_class_factor": 0.3, "warmup_s": 0.07}


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)  # -0.0 and 0.0 differ here


@pytest.mark.parametrize(
    "env_id, extra",
    [
        ("rotorfdi_bench:RotorFDI-v0", {}),
        ("rotorfdi_bench:RotorFDI-v0", {"terminate_on_alarm": False, **WEIGHTS}),
        ("rotorfdi_bench:RotorFDIIsolation-v0", {}),
        ("rotorfdi_bench:RotorFDIIsolation-v0", {"terminate_on_alarm": False, **WEIGHTS}),
        ("rotorfdi_bench:RotorFDI-v0",
         {"flat_observation": True, "dtype": "float32", "normalize": True}),
    ],
)
def test_step_one_equals_the_batched_step(env_id, extra):
    single = gym.make(env_id, **KW, **extra).unwrapped  # steps by EpisodeBatch.step_one
    batched = gym.make(env_id, **KW, **extra).unwrapped  # driven by EpisodeBatch.step
    b = batched._batch
    rng = np.random.default_rng(1)
    outcomes = set()
    for episode in range(24):
        obs, info = single.reset(seed=100 + episode)
        b.load([0], [100 + episode])
        np.testing.assert_array_equal(obs, b.observation()[0])
        assert info == b.info(0)
        p_alarm = rng.choice([0.05, 0.3, 0.9])
        while True:
            action = int(rng.integers(1, single.action_space.n)) if rng.random() < p_alarm else 0
            obs, reward, term, trunc, info = single.step(action)
            r, te, tr = b.step(np.array([0]), np.array([action]))
            assert _bits(reward) == _bits(float(r[0])) and type(reward) is float
            assert (term, trunc) == (bool(te[0]), bool(tr[0]))
            assert type(term) is bool and type(trunc) is bool
            np.testing.assert_array_equal(obs, b.observation()[0])
            assert obs.dtype == single.observation_space.dtype
            assert not np.shares_memory(obs, single._batch.obs)  # the agent may keep it
            assert info == b.info(0)
            for name in ("frame", "prev_alarm", "detected", "n_false_alarms"):
                np.testing.assert_array_equal(getattr(single._batch, name), getattr(b, name))
            np.testing.assert_array_equal(single._batch.delay_s, b.delay_s)  # NaN where none
            outcomes.add((reward > 0, reward < 0, term, trunc))
            if term or trunc:
                break
    # the comparison saw rewarded and penalised steps, terminations or truncations
    assert any(o[0] for o in outcomes) and any(o[1] for o in outcomes)
    assert any(o[2] or o[3] for o in outcomes)
