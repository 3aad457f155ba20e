"""benchmarks/bench_env.py: the summary of repeated PPO runs (the headline figure)."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench_env():
    # the benchmark imports _timing, which sets the BLAS thread variables for its process:
    # restored here so that later tests' subprocesses see the environment they had
    names = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location("bench_env", BENCH / "bench_env.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v
    return module


def test_ppo_summary_median_run_and_cpu_rates(bench_env):
    # three runs of 2048 steps: 4 s, 8 s (slowed by other processes), 5 s of wall time
    out = bench_env.ppo_summary([4.0, 8.0, 5.0], [4.0, 4.1, 4.2], 2048)
    assert out["ppo_steps_per_s"] == pytest.approx(2048 / 5.0)  # the median run, not the best
    assert out["ppo_steps_per_s_runs"] == [512.0, 256.0, 409.6]
    assert out["ppo_cpu_steps_per_s"] == pytest.approx(2048 / 4.1)
    assert out["ppo_wall_over_cpu"] == pytest.approx(5.0 / 4.2)


@pytest.mark.parametrize("walls,cpus", [([], []), ([1.0], [1.0, 2.0]), ([0.0], [1.0]),
                                        ([1.0], [-1.0])])
def test_ppo_summary_rejects_bad_times(bench_env, walls, cpus):
    with pytest.raises(ValueError, match="walls and cpus"):
        bench_env.ppo_summary(walls, cpus, 2048)


def test_free_env_reference_share_and_env_cost(bench_env):
    real = bench_env.ppo_summary([8.0], [8.0], 2048)  # 256 steps/s
    free = bench_env.ppo_summary([4.0], [4.0], 2048)  # 512 steps/s
    out = bench_env.free_env_reference(real, free)
    assert out["ppo_free_env_steps_per_s"] == pytest.approx(512.0)
    assert out["ppo_share_of_free_env"] == pytest.approx(0.5)
    assert out["ppo_env_ms_per_step"] == pytest.approx(1e3 * (1 / 256 - 1 / 512))


def test_free_env_has_the_spaces_and_the_termination_rule_of_the_real_one(bench_env):
    import gymnasium as gym

    free = bench_env.FreeEnv()
    real = gym.make("RotorFDI-v0", **bench_env.PPO_ENV_KWARGS)
    assert free.observation_space == real.observation_space
    assert free.action_space == real.action_space
    obs, _ = free.reset(seed=0)
    assert free.observation_space.contains(obs)
    real.reset(seed=0)
    _, _, term_free, trunc_free, _ = free.step(1)
    _, _, term_real, trunc_real, _ = real.step(1)
    assert (term_free, trunc_free) == (term_real, trunc_real) == (True, False)
    free.reset()
    real.reset(seed=1)
    ends_free = [free.step(0)[2:4] for _ in range(free.n_frames)]
    ends_real = [real.step(0)[2:4] for _ in range(free.n_frames)]
    assert ends_free == ends_real
    assert ends_free[-1] == (False, True) and not any(any(e) for e in ends_free[:-1])
    real.close()
