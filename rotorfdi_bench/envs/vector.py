"""Numpy-batched vector environment of ``RotorFDI-v0`` (``vector_entry_point``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._core import env_parts, observation_space
from .rotor_fdi import _SEED_LIMIT, check_seed

__all__ = ["RotorFDIVectorEnv"]


class RotorFDIVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~rotorfdi_bench.envs.rotor_fdi.RotorFDIEnv`, batched in numpy.

    Same arguments as the single environment plus ``num_envs``. Episodes of
    all sub-environments that (re)start together are simulated in one
    :func:`~rotorfdi_bench.episodes.assembly.make_episodes` call; frames, rewards and
    flags are array operations. Sub-environment i behaves exactly like a
    single environment reset with ``seed + i`` (and, after each episode,
    drawing its next episode seed from its own generator), with the
    next-step autoreset of Gymnasium: after a sub-environment terminates or
    truncates, the next ``step`` resets it, ignores its action and returns
    its first frame with reward 0.

    ``infos`` holds one array per key of the single environment's info (with
    the usual ``_key`` masks).

    See Also
    --------
    rotorfdi_bench.envs.rotor_fdi.RotorFDIEnv : The single environment (arguments, spaces,
        reward).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(
                f"render_mode must be None for the vector environment, got {render_mode!r}"
            )
        kwargs.pop("max_episode_steps", None)
        self.num_envs = int(num_envs)
        self.render_mode = None
        (self.config, self.single_action_space, self.single_observation_space,
         self._batch) = env_parts(kwargs, self.num_envs)
        self.fault_classes = self.config.fault_classes
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = observation_space(self.config, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Start an episode in every copy (``seed``: one int or one per copy)."""
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            check_seed(int(seed) + self.num_envs - 1, f"seed + num_envs - 1 (seed={seed!r})")
            seeds = [check_seed(int(seed) + i) for i in range(self.num_envs)]
        else:
            if not isinstance(seed, (list, tuple)):
                raise ValueError(f"seed must be None, an integer in [0, 2**63 - 1] or a list of "
                                 f"num_envs={self.num_envs} of them, got {seed!r}")
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(
                    f"seed list must have num_envs={self.num_envs} entries, got {len(seeds)}"
                )
        episode_seeds = []
        for i, s in enumerate(seeds):
            if s is not None:
                s = check_seed(s, f"seed[{i}]")
                self._rngs[i] = seeding.np_random(s)[0]
                episode_seeds.append(int(s))
            else:
                episode_seeds.append(int(self._rngs[i].integers(0, _SEED_LIMIT)))
        self._batch.load(range(self.num_envs), episode_seeds, options)
        self._needs_reset[:] = False
        self._started = True
        return self._batch.observation().copy(), self._infos(np.arange(self.num_envs))

    def step(self, actions):
        """Step every copy; finished copies restart on their next step (autoreset)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        raw = np.asarray(actions)
        if raw.dtype == np.bool_ or not np.issubdtype(raw.dtype, np.integer):
            raise ValueError(f"actions must be integers in [0, {self.single_action_space.n - 1}] "
                             f"(dtype {raw.dtype} is not cast: 0.5 is not action 0), "
                             f"got {actions!r}")
        if raw.size != self.num_envs:
            raise ValueError(f"actions must have num_envs={self.num_envs} entries, got "
                             f"{raw.size}")
        actions = raw.astype(np.int64).reshape(self.num_envs)
        if np.any(actions < 0) or np.any(actions >= self.single_action_space.n):
            raise ValueError(
                f"actions must lie in [0, {self.single_action_space.n - 1}], got {actions}"
            )
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        resetting = np.flatnonzero(self._needs_reset)
        running = np.flatnonzero(~self._needs_reset)
        if resetting.size:
            seeds = [int(self._rngs[i].integers(0, _SEED_LIMIT)) for i in resetting]
            self._batch.load(resetting, seeds)
        if running.size:
            r, te, tr = self._batch.step(running, actions[running])
            rewards[running] = r
            terminated[running] = te
            truncated[running] = tr
        self._needs_reset[:] = terminated | truncated
        obs = self._batch.observation().copy()
        return obs, rewards, terminated, truncated, self._infos(np.arange(self.num_envs))

    def _infos(self, idx: np.ndarray) -> dict:
        per = [self._batch.info(int(i)) for i in idx]
        out: dict[str, Any] = {}
        for key in per[0]:
            vals = [p[key] for p in per]
            if isinstance(vals[0], str):
                arr = np.array(vals, dtype=object)
            else:
                arr = np.array(vals)
            out[key] = arr
            out["_" + key] = np.ones(self.num_envs, dtype=bool)
        return out

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release (no subprocesses, no renderer)."""
        return None

