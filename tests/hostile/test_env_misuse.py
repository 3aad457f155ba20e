"""Environment misuse: stepping an ended episode, bad seeds, non-integer actions.

Part of the hostile-input probes of issue 12 (docs/RELIABILITY.md tabulates them).
"""

from __future__ import annotations

import numpy as np
import pytest

ENV_FAST = {"scenario": "quick", "frame_s": 0.05}


def test_step_after_termination_raises_until_reset():
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(**ENV_FAST)
    env.reset(seed=100)
    _, reward, terminated, truncated, _ = env.step(1)  # an alarm ends the episode
    assert terminated or truncated
    with pytest.raises(RuntimeError, match=r"episode has ended.*call reset\(\)"):
        env.step(1)
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(0)
    env.reset(seed=100)
    env.step(0)  # fine again


def test_step_after_truncation_raises():
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(terminate_on_alarm=False, **ENV_FAST)
    env.reset(seed=100)
    for _ in range(1000):
        *_, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            break
    assert truncated
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(0)


@pytest.mark.parametrize("seed", [2**63, -1, 1.5, "7", True])
def test_reset_with_a_bad_seed_is_a_clear_error(seed):
    from rotorfdi_bench.envs import RotorFDIEnv

    env = RotorFDIEnv(**ENV_FAST)
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        env.reset(seed=seed)
    env.reset(seed=2**63 - 1)  # the largest seed works


@pytest.mark.parametrize("actions,message", [
    ([0.5, 0], "actions must be integers"),
    (np.array([1.0, 0.0]), "dtype float64 is not cast"),
    ([True, False], "actions must be integers"),
    ([0], "num_envs=2 entries"),
])
def test_vector_env_rejects_non_integer_actions(actions, message):
    from rotorfdi_bench.envs.vector import RotorFDIVectorEnv

    env = RotorFDIVectorEnv(num_envs=2, **ENV_FAST)
    env.reset(seed=100)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    with pytest.raises(ValueError, match=r"seed \+ num_envs - 1"):
        env.reset(seed=2**63 - 1)
    env.step(np.array([0, 0]))
