"""Numpy-batched vector env against N single environments, step by step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rotorfdi_bench  # noqa: F401
from rotorfdi_bench.envs import RotorFDIVectorEnv

KW = {
    "scenario": "quick",
    "frame_s": 0.05,
    "scenario_overrides": {"duration_s": 0.3, "onset_min_s": 0.05, "onset_max_s": 0.25},
}


@pytest.mark.parametrize(
    "env_id, extra",
    [
        ("rotorfdi_bench:RotorFDI-v0", {}),
        ("rotorfdi_bench:RotorFDIIsolation-v0", {}),
        ("rotorfdi_bench:RotorFDI-v0", {"terminate_on_alarm": False}),
        ("rotorfdi_bench:RotorFDI-v0",
         {"flat_observation": True, "dtype": "float32", "normalize": True}),
    ],
)
def test_vector_env_matches_single_envs(env_id, extra):
    n = 4
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **KW, **extra)
    assert isinstance(venv, RotorFDIVectorEnv)
    singles = [gym.make(env_id, **KW, **extra) for _ in range(n)]
    assert venv.single_observation_space == singles[0].observation_space
    assert venv.single_action_space == singles[0].action_space
    obs, infos = venv.reset(seed=40)
    for i, env in enumerate(singles):
        o, info = env.reset(seed=40 + i)
        np.testing.assert_array_equal(obs[i], o)
        assert infos["episode_seed"][i] == info["episode_seed"] == 40 + i
    rng = np.random.default_rng(0)
    needs_reset = np.zeros(n, dtype=bool)
    n_episodes_done = 0
    for _ in range(25):  # several episodes per sub-env, including autoresets
        actions = (rng.random(n) < 0.15) * rng.integers(1, venv.single_action_space.n, n)
        obs, rew, term, trunc, infos = venv.step(actions)
        for i, env in enumerate(singles):
            if needs_reset[i]:  # next-step autoreset: the single env draws its next episode
                o, info = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, info = env.step(int(actions[i]))
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == pytest.approx(r, abs=0.0)
            assert (term[i], trunc[i]) == (te, tr)
            for key, value in info.items():
                assert infos[key][i] == value, key
        needs_reset = term | trunc
        n_episodes_done += int(needs_reset.sum())
    assert n_episodes_done >= n  # the comparison crossed episode boundaries
    frame = (500 * 5,) if extra.get("flat_observation") else (500, 5)
    assert venv.observation_space.shape == (n, *frame)
    assert obs.dtype == venv.single_observation_space.dtype == np.dtype(extra.get("dtype", "f8"))


def test_vector_reset_seed_list_and_errors():
    venv = RotorFDIVectorEnv(num_envs=2, **KW)
    obs, infos = venv.reset(seed=[7, 9])
    assert list(infos["episode_seed"]) == [7, 9]
    single = gym.make("rotorfdi_bench:RotorFDI-v0", **KW)
    o, _ = single.reset(seed=9)
    np.testing.assert_array_equal(obs[1], o)
    with pytest.raises(ValueError, match="num_envs"):
        RotorFDIVectorEnv(num_envs=0, **KW)
    with pytest.raises(ValueError, match="seed list"):
        venv.reset(seed=[1])
    with pytest.raises(ValueError, match="actions"):
        venv.step(np.array([0, 3]))
