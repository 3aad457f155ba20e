"""Train a stable-baselines3 PPO agent on ``RotorFDI-v0`` and compare it with fixed policies.

Needs the optional extra ``rl`` (``pip install "rotorfdi-bench[rl]"``, which brings
stable-baselines3 and PyTorch). Run from the repository root::

    python examples/train_ppo.py --steps 20000

The agent sees flat, float32, normalised frames (``flat_observation=True,
dtype="float32", normalize=True``: the RL-ready options of the environment) of the
``quick`` scenario with 50 ms frames (10 decisions per 0.5 s episode) and must raise
one alarm as soon as possible after a fault appears (``terminate_on_alarm``). After
training, it is evaluated on ``--eval-episodes`` episodes with seeds disjoint from
the training stream, next to two fixed policies on the same episodes:

* ``never``: never raise an alarm (return -1 per faulty episode, 0 otherwise);
* ``always``: alarm at the first step (a false alarm, or a detection at once if the
  fault is present from the start).

The mean episode return (the NAB-like reward of the environment) and the detection
and false-alarm counts are printed; ``--json`` prints them as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

ENV_KWARGS = {
    "scenario": "quick",
    "frame_s": 0.05,
    "flat_observation": True,
    "dtype": "float32",
    "normalize": True,
}
#: Evaluation seeds start here (the training episodes come from the env's own seed stream).
EVAL_SEED0 = 900_000


def _evaluate(env, policy, n_episodes: int) -> dict:
    """Mean return, detections, missed faults and false alarms of ``policy(obs) -> action``."""
    returns, detected, missed, false_alarms = [], 0, 0, 0
    for i in range(n_episodes):
        obs, info = env.reset(seed=EVAL_SEED0 + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += reward
            done = terminated or truncated
        returns.append(total)
        faulty = info["fault_type"] != "none"
        detected += int(info["detected"])
        missed += int(faulty and not info["detected"])
        false_alarms += info["n_false_alarms"]
    return {
        "mean_return": float(np.mean(returns)),
        "detected": detected,
        "missed": missed,
        "false_alarms": false_alarms,
        "episodes": n_episodes,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="PPO training steps")
    ap.add_argument("--eval-episodes", type=int, default=200, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0, help="seed of PPO and the training env")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.eval_episodes < 1:
        ap.error("--steps and --eval-episodes must be >= 1")
    try:
        from stable_baselines3 import PPO
    except ImportError as exc:  # optional extra
        raise SystemExit(
            "this example needs stable-baselines3: pip install 'rotorfdi-bench[rl]'"
        ) from exc
    import gymnasium as gym

    import rotorfdi_bench  # noqa: F401  (registers RotorFDI-v0)

    env = gym.make("rotorfdi_bench:RotorFDI-v0", **ENV_KWARGS)
    env.reset(seed=args.seed)
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, learning_rate=3e-4,
                seed=args.seed, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    train_s = time.perf_counter() - t0

    eval_env = gym.make("rotorfdi_bench:RotorFDI-v0", **ENV_KWARGS)
    results = {
        "ppo": _evaluate(eval_env, lambda o: int(model.predict(o, deterministic=True)[0]),
                         args.eval_episodes),
        "never": _evaluate(eval_env, lambda o: 0, args.eval_episodes),
        "always": _evaluate(eval_env, lambda o: 1, args.eval_episodes),
        "train_steps": args.steps,
        "train_s": train_s,
        "train_steps_per_s": args.steps / train_s,
    }
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"PPO: {args.steps} steps in {train_s:.1f} s ({args.steps / train_s:.0f} steps/s)")
        for name in ("ppo", "never", "always"):
            r = results[name]
            print(f"{name:>6}: mean return {r['mean_return']:+.3f}  detected {r['detected']}  "
                  f"missed {r['missed']}  false alarms {r['false_alarms']}  "
                  f"({r['episodes']} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
