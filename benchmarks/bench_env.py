"""Reset and step cost of ``RotorFDI-v0`` (defaults: ``paper-8sensor``, 10 ms frames).

Measured in one run:

* ``single``: ``gymnasium.make("RotorFDI-v0")``; ``reset_ms`` is the median wall time of
  ``reset(seed=s)`` over ``--resets`` different seeds, ``step_ms`` the median wall time of
  ``step(0)`` (no alarm, so no episode ends early); ``reset_cpu_ms`` / ``step_cpu_ms`` are
  the same medians in process CPU time (what a quiet machine would show; this 2-core
  machine is shared). ``env_steps_per_s``: steps per second of a uniformly random policy
  (seeded) including the resets its alarms cause (with ``terminate_on_alarm`` an episode
  lasts about 2 steps), i.e. what an RL library sees.
  ``seedless_reset_mean_ms`` / ``..._cpu_ms``: the mean cost of ``reset()`` without a
  seed (what an RL library calls), over the first 79 such resets after a seeded one; they
  are served from episodes made ahead in batches (``RotorFDIEnv.reset``), so the cost
  comes in bursts and the mean is the figure (the median would hide the bursts).
* ``vector_64``: ``gymnasium.make_vec(..., num_envs=64, vectorization_mode=
  "vector_entry_point")``; ``reset_ms`` of the whole batch, ``step_ms`` per batched step,
  ``env_steps_per_s`` = 64 x batched random-policy steps per second (autoresets included).
* ``ppo_steps_per_s``: stable-baselines3 PPO (``MlpPolicy``, ``n_steps`` 256, batch 64)
  training from scratch for ``--ppo-steps`` steps on the single environment with the
  RL-ready observation options (``flat_observation=True, dtype="float32",
  normalize=True``; defaults otherwise), torch on one thread (intra- and inter-op), when
  the optional extra ``rl`` is installed (``pip install rotorfdi-bench[rl]``); else null
  with the reason. The run is repeated ``--ppo-repeats`` times (3), each with a new
  environment and model seeded 0 - the same episodes, actions and updates, so the runs
  differ only in what the machine did meanwhile - after one untimed warm-up run of one
  rollout and one update (torch's first-call set-up and the process's lazily built
  caches, which a long training pays once). Reported: the median run's rate
  (``ppo_steps_per_s``), every run's (``ppo_steps_per_s_runs``), the same in process CPU
  time (``ppo_cpu_steps_per_s``: one core's worth, independent of other load) and
  ``ppo_wall_over_cpu`` (about 1 on a quiet machine; more when the runs waited for a
  core). Each rate is steps over the whole ``learn()`` call, updates included.
* ``ppo_free_env_steps_per_s``: the same PPO runs (configuration, seeds, repeats, median)
  on :class:`FreeEnv`, an environment with the same spaces and the same termination rule
  (an alarm ends the episode, the last frame truncates it) whose reset and step cost
  nothing (a constant observation): what stable-baselines3 and torch reach on this
  machine by themselves, the ceiling of ``ppo_steps_per_s``, measured in the same run.
  ``ppo_share_of_free_env`` = ``ppo_steps_per_s`` / ``ppo_free_env_steps_per_s``;
  ``ppo_env_ms_per_step`` = 1000 (1 / ``ppo_steps_per_s`` - 1 / the free rate), the
  environment's own cost per training step (its resets included: with a random early
  policy about one every two steps).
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
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

RESET_TARGET_MS = 5.0
STEP_TARGET_MS = 0.2
PPO_TARGET_STEPS_PER_S = 300.0
#: Observation options of the PPO run (what an RL user should pass).
PPO_ENV_KWARGS = {"flat_observation": True, "dtype": "float32", "normalize": True}
#: Seedless resets timed together (after the batches made ahead reached full size:
#: 1 + 2 + 4 + 8 = 15 of them, then 16 per batch).
SEEDLESS_RESETS = 15 + 4 * 16
#: Rollout length of the PPO runs (steps between updates).
PPO_N_STEPS = 256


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
    # resets without a seed (an RL library's): served from episodes made ahead in batches,
    # so their cost comes in bursts; the mean over SEEDLESS_RESETS (whole batches) counts
    env.reset(seed=30_000)
    seedless_wall, seedless_cpu, _ = _timed(
        lambda: [env.reset() for _ in range(SEEDLESS_RESETS)])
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
        "seedless_reset_mean_ms": seedless_wall / SEEDLESS_RESETS * 1e3,
        "seedless_reset_mean_cpu_ms": seedless_cpu / SEEDLESS_RESETS * 1e3,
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


class FreeEnv(gym.Env):
    """The spaces and the termination rule of ``RotorFDI-v0`` with ``PPO_ENV_KWARGS``
    (an alarm, action != 0, terminates; the last of ``n_frames`` frames truncates) at no
    cost: a constant observation, reward 0. The reference of the PPO rate."""

    def __init__(self):
        import rotorfdi_bench.envs  # noqa: F401  (registers the environments)

        real = gym.make("RotorFDI-v0", **PPO_ENV_KWARGS)
        self.observation_space = real.observation_space
        self.action_space = real.action_space
        self.n_frames = int(real.unwrapped.n_frames)
        real.close()
        space = self.observation_space  # zeros, clipped into the space's bounds
        self._obs = np.clip(np.zeros(space.shape, space.dtype), space.low, space.high)
        self._frame = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._frame = 0
        return self._obs, {}

    def step(self, action):
        self._frame += 1
        terminated = int(action) != 0
        truncated = not terminated and self._frame >= self.n_frames
        return self._obs, 0.0, terminated, truncated, {}


def _ppo_run(PPO, total_steps: int, free: bool = False) -> tuple[float, float, int]:
    """(wall s, cpu s, resets) of one PPO training run from scratch: a new environment and
    a new model, both seeded 0, so every run does the same work (same episodes, same
    actions, same updates); ``free``: on :class:`FreeEnv`."""
    import rotorfdi_bench.envs  # noqa: F401  (registers the environments)

    env = _CountResets(FreeEnv() if free else gym.make("RotorFDI-v0", **PPO_ENV_KWARGS))
    model = PPO("MlpPolicy", env, n_steps=PPO_N_STEPS, batch_size=64, seed=0, verbose=0,
                device="cpu")
    wall, cpu, _ = _timed(lambda: model.learn(total_timesteps=total_steps))
    env.close()
    return wall, cpu, env.resets


class _CountResets(gym.Wrapper):
    """Counts the resets of the environment it wraps."""

    def __init__(self, env):
        super().__init__(env)
        self.resets = 0

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)


def ppo_summary(walls, cpus, total_steps: int) -> dict:
    """Rates of repeated PPO runs: the median run's steps per wall second (the headline:
    robust to one run slowed by other processes, no faster than a typical run), the
    best and worst, and the same in process CPU seconds."""
    walls, cpus = np.asarray(walls, dtype=float), np.asarray(cpus, dtype=float)
    if walls.size == 0 or walls.shape != cpus.shape or np.any(walls <= 0) or np.any(cpus <= 0):
        raise ValueError("walls and cpus must be equally long non-empty lists of times > 0 s")
    rates, cpu_rates = total_steps / walls, total_steps / cpus
    return {
        "ppo_steps_per_s": float(np.median(rates)),
        "ppo_steps_per_s_runs": [round(float(r), 1) for r in rates],
        "ppo_cpu_steps_per_s": float(np.median(cpu_rates)),
        "ppo_cpu_steps_per_s_runs": [round(float(r), 1) for r in cpu_rates],
        # > 1: the runs waited for a core (other processes); ~1 on a quiet machine
        "ppo_wall_over_cpu": float(np.median(walls / cpus)),
    }


def free_env_reference(real: dict, free: dict) -> dict:
    """The free-environment figures from two :func:`ppo_summary` results (real, free)."""
    rate, free_rate = real["ppo_steps_per_s"], free["ppo_steps_per_s"]
    return {
        "ppo_free_env_steps_per_s": free_rate,
        "ppo_free_env_steps_per_s_runs": free["ppo_steps_per_s_runs"],
        "ppo_free_env_cpu_steps_per_s": free["ppo_cpu_steps_per_s"],
        "ppo_share_of_free_env": rate / free_rate,
        "ppo_env_ms_per_step": 1e3 * (1.0 / rate - 1.0 / free_rate),
    }


def _ppo(total_steps: int, repeats: int) -> dict:
    try:
        from stable_baselines3 import PPO
    except ImportError:
        return {
            "ppo_steps_per_s": None,
            "ppo_note": "stable-baselines3 not installed (pip install rotorfdi-bench[rl])",
        }
    import torch

    import rotorfdi_bench.envs  # noqa: F401

    torch.set_num_threads(1)  # "one core": the target is per core
    try:
        torch.set_num_interop_threads(1)  # only possible before torch's first parallel work
    except RuntimeError:
        pass
    # warm-up, not timed: one rollout and one update (torch's first-call set-up, the rig
    # family and the lazily built caches of the process; none of it recurs in a run)
    _ppo_run(PPO, PPO_N_STEPS)
    _ppo_run(PPO, PPO_N_STEPS, free=True)
    runs = {False: [], True: []}  # (wall, cpu, resets) of the real and the free runs
    for _ in range(repeats):  # alternating, so that both see the same machine
        for free in runs:
            runs[free].append(_ppo_run(PPO, total_steps, free=free))
    (walls, cpus, resets), (free_walls, free_cpus, free_resets) = (
        zip(*runs[free], strict=True) for free in (False, True))
    out = ppo_summary(walls, cpus, total_steps)
    out.update(free_env_reference(out, ppo_summary(free_walls, free_cpus, total_steps)))
    out["ppo_free_env_resets"] = free_resets[0]
    out.update({
        "ppo_total_steps": total_steps,
        "ppo_repeats": repeats,
        "ppo_resets": resets[0],  # the same in every run (same seeds)
        "ppo_torch_threads": [torch.get_num_threads(), torch.get_num_interop_threads()],
        "ppo_env_kwargs": PPO_ENV_KWARGS,
    })
    return out


def run(n_resets: int = 30, n_steps: int = 300, num_envs: int = 64, ppo_steps: int = 2048,
        ppo_repeats: int = 3):
    out = {"single": _single(n_resets, n_steps), f"vector_{num_envs}": _vector(num_envs, 20)}
    out.update(_ppo(ppo_steps, ppo_repeats))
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
    ap.add_argument("--ppo-steps", type=int, default=2048, help="PPO learning steps per run")
    ap.add_argument("--ppo-repeats", type=int, default=3,
                    help="PPO runs (the median run's rate is reported)")
    args = ap.parse_args(argv)
    for name in ("resets", "steps", "num_envs", "ppo_steps", "ppo_repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    res = run(args.resets, args.steps, args.num_envs, args.ppo_steps, args.ppo_repeats)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:>16}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
