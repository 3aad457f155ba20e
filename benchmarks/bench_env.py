"""Reset and step cost of ``RotorFDI-v0`` (defaults: ``paper-8sensor``, 10 ms frames).

Measured in one run:

* ``single``: ``gymnasium.make("RotorFDI-v0")``; ``reset_ms`` is the median wall time of
  ``reset(seed=s)`` over ``--resets`` different seeds, ``step_ms`` the median wall time of
  ``step(0)`` (no alarm, so no episode ends early); ``reset_cpu_ms`` / ``step_cpu_ms`` are
  the same medians in process CPU time (what a quiet machine would show; this 2-core
  machine is shared). ``env_steps_per_s``: steps per second of a uniformly random policy
  (seeded) including the resets its alarms cause (with ``terminate_on_alarm`` an episode
  lasts about 2 steps), i.e. what an RL library sees.
* ``vector_64``: ``gymnasium.make_vec(..., num_envs=64, vectorization_mode=
  "vector_entry_point")``; ``reset_ms`` of the whole batch, ``step_ms`` per batched step,
  ``env_steps_per_s`` = 64 x batched random-policy steps per second (autoresets included).
* ``ppo_steps_per_s``: stable-baselines3 PPO (``MlpPolicy``, ``n_steps`` 256) learning
  ``--ppo-steps`` steps on the single environment with the RL-ready observation options
  (``flat_observation=True, dtype="float32", normalize=True``; defaults otherwise), torch
  on one thread, when the optional extra ``rl`` is installed (``pip install
  rotorfdi-bench[rl]``); else null with the reason. ``ppo_cpu_steps_per_s`` is the same
  rate in process CPU time (one core's worth, independent of other load).
* ``exact_reset_ms`` / ``exact_reset_cpu_ms``: the reset medians with ``fast_truth=False``
  (the benchmark's exact truth model, bit for bit ``make_episode``), the reference of the
  default fast truth model measured in the same run.

Targets (issue 14): reset <= 5 ms median, step <= 0.2 ms median, >= 300 PPO steps/s.
BLAS runs single-threaded (set before numpy is imported).

Usage::

    python benchmarks/bench_env.py --json
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import _timing  # noqa: F401,I001  (pins BLAS to one thread before numpy loads)
import numpy as np  # noqa: E402

RESET_TARGET_MS = 5.0
STEP_TARGET_MS = 0.2
PPO_TARGET_STEPS_PER_S = 300.0
#: Observation options of the PPO run (what an RL user should pass).
PPO_ENV_KWARGS = {"flat_observation": True, "dtype": "float32", "normalize": True}


def _timed(fn):
    """(wall s, cpu s, result) of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w0, time.process_time() - c0, out


def _reset_medians(env, n_resets: int) -> np.ndarray:
    env.reset(seed=0)  # warm caches (imports, nominal model, rig family)
    resets = [_timed(lambda s=s: env.reset(seed=s))[:2] for s in range(1, n_resets + 1)]
    return np.median(np.array(resets), axis=0)


def _single(n_resets: int, n_steps: int) -> dict:
    import gymnasium as gym

    import rotorfdi_bench.envs  # noqa: F401  (registers the environments)

    exact = _reset_medians(gym.make("RotorFDI-v0", fast_truth=False), n_resets)
    env = gym.make("RotorFDI-v0")
    reset_wall, reset_cpu = _reset_medians(env, n_resets)
    env.reset(seed=10_000)
    steps = []
    for _ in range(n_steps):
        wall, cpu, (_, _, term, trunc, _) = _timed(lambda: env.step(0))
        steps.append((wall, cpu))
        if term or trunc:
            env.reset()
    rng = np.random.default_rng(0)
    env.reset(seed=20_000)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(2)))
        if term or trunc:
            env.reset()
    rate = n_steps / (time.perf_counter() - t0)
    env.close()
    s = np.array(steps)
    return {
        "reset_ms": float(reset_wall * 1e3),
        "reset_cpu_ms": float(reset_cpu * 1e3),
        "exact_reset_ms": float(exact[0] * 1e3),
        "exact_reset_cpu_ms": float(exact[1] * 1e3),
        "step_ms": float(np.median(s[:, 0]) * 1e3),
        "step_cpu_ms": float(np.median(s[:, 1]) * 1e3),
        "env_steps_per_s": rate,
        "meets_target": bool(
            reset_wall * 1e3 <= RESET_TARGET_MS and np.median(s[:, 0]) * 1e3 <= STEP_TARGET_MS
        ),
    }


def _vector(num_envs: int, n_steps: int) -> dict:
    import gymnasium as gym

    import rotorfdi_bench.envs  # noqa: F401

    env = gym.make_vec("RotorFDI-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    t_reset, c_reset, _ = _timed(lambda: env.reset(seed=0))
    rng = np.random.default_rng(1)
    walls = []
    t0 = time.perf_counter()
    for _ in range(n_steps):
        a = rng.integers(2, size=num_envs)
        walls.append(_timed(lambda a=a: env.step(a))[0])
    rate = num_envs * n_steps / (time.perf_counter() - t0)
    env.close()
    return {
        "num_envs": num_envs,
        "reset_ms": t_reset * 1e3,
        "reset_cpu_ms": c_reset * 1e3,
        "step_ms": float(np.median(walls) * 1e3),
        "env_steps_per_s": rate,
    }


def _ppo(total_steps: int) -> dict:
    try:
        from stable_baselines3 import PPO
    except ImportError:
        return {
            "ppo_steps_per_s": None,
            "ppo_note": "stable-baselines3 not installed (pip install rotorfdi-bench[rl])",
        }
    import gymnasium as gym
    import torch

    import rotorfdi_bench.envs  # noqa: F401

    torch.set_num_threads(1)  # "one core": the target is per core
    env = gym.make("RotorFDI-v0", **PPO_ENV_KWARGS)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, verbose=0, device="cpu")
    wall, cpu, _ = _timed(lambda: model.learn(total_timesteps=total_steps))
    env.close()
    return {
        "ppo_steps_per_s": total_steps / wall,
        "ppo_cpu_steps_per_s": total_steps / cpu,
        "ppo_total_steps": total_steps,
        "ppo_env_kwargs": PPO_ENV_KWARGS,
    }


def run(n_resets: int = 30, n_steps: int = 300, num_envs: int = 64, ppo_steps: int = 2048):
    out = {"single": _single(n_resets, n_steps), f"vector_{num_envs}": _vector(num_envs, 20)}
    out.update(_ppo(ppo_steps))
    from rotorfdi_bench.utils.memory import retain_freed_memory

    out["retain_freed_memory"] = retain_freed_memory()  # set by the environments (utils/memory)
    out["load_average_1min"] = os.getloadavg()[0]
    out["targets"] = {
        "reset_ms": RESET_TARGET_MS,
        "step_ms": STEP_TARGET_MS,
        "ppo_steps_per_s": PPO_TARGET_STEPS_PER_S,
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--resets", type=int, default=30, help="timed resets (median counts)")
    ap.add_argument("--steps", type=int, default=300, help="timed steps (median counts)")
    ap.add_argument("--num-envs", type=int, default=64, help="vector environment size")
    ap.add_argument("--ppo-steps", type=int, default=2048, help="PPO learning steps")
    args = ap.parse_args(argv)
    for name in ("resets", "steps", "num_envs", "ppo_steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    res = run(args.resets, args.steps, args.num_envs, args.ppo_steps)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:>16}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
