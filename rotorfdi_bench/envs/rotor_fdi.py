"""Gymnasium environment ``RotorFDI-v0``: raise an alarm when the rotor develops a fault."""

from __future__ import annotations

import copy
from collections import deque
from typing import Any

import numpy as np
from gymnasium import Env

from ._core import env_parts

__all__ = ["RotorFDIEnv"]

_SEED_LIMIT = 2**63 - 1

#: Most episodes made ahead at once for resets without a seed (see ``RotorFDIEnv.reset``).
PREFETCH = 16


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as int if it is an integer in ``[0, 2**63 - 1]``, else a ValueError.

    Episode seeds are drawn in that range and stored as 64-bit integers (numpy
    ``int64``), so a larger seed would overflow later with an unclear error.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (
            0 <= int(seed) <= _SEED_LIMIT):
        raise ValueError(f"{name} must be an integer in [0, 2**63 - 1], got {seed!r}")
    return int(seed)


class RotorFDIEnv(Env):
    """
    ## Description

    A flexible rotor with two discs (the test rig of Wang, Wahrburg &
    Rinderknecht 2012) spins at a given speed profile and is excited by its
    initial unbalance. At a random time a fault may appear -- an added
    unbalance on a disc (the paper's case), an unbalance elsewhere on the
    shaft, a sensor fault or a loss of bearing stiffness. The agent watches
    the displacement sensors and the tachometer frame by frame and decides
    at every step whether to raise an alarm: as early as possible after the
    onset, never before it, and never in a fault-free episode.

    Episodes come from a :class:`~rotorfdi_bench.episodes.scenario.Scenario`
    (``make_episode(scenario, seed)``); ``reset(seed=s)`` plays the episode
    ``make_episode(scenario, s)``: with the default
    ``fast_truth=True`` its truth model comes from the fast perturbation form
    (:mod:`rotorfdi_bench.episodes.perturbed`, resets about 2x cheaper), so the
    fault, onset, speed, noise and labels are the same and the displacements agree
    to about 1e-8 of their peak (1e-4 of the noise level). It is also simulated as far
    as it is played (:func:`~rotorfdi_bench.episodes.lazy.make_episodes_lazy`: the
    first four frames at reset, the rest when the episode gets there; constant-speed
    linear episodes without sensor fault), which changes only the rounding: equal to
    ``make_episode(scenario, s, fast_truth=True)`` - the episode the benchmark runner
    scores - to 1e-12 of the peak (speed, angle, noise and labels bit for bit).
    ``fast_truth=False`` plays the exact truth model's episode bit for bit (simulated
    whole).

    ## Action Space

    ``Discrete(2)``: 0 = no alarm, 1 = alarm. The isolation variant
    (``RotorFDIIsolation-v0`` or ``isolation=True``) has ``Discrete(1 + C)``:
    0 = no alarm, i = alarm of isolation class i - 1, the classes being those the
    scenario's ``fault_types`` can produce (on its ``n_sensors`` sensors) in
    :data:`rotorfdi_bench.sim.faults.ISOLATION_CLASSES` order
    (``env.unwrapped.fault_classes``; see
    :func:`~rotorfdi_bench.sim.faults.scenario_isolation_classes`): location-level
    classes such as ``unbalance_left_disc``, ``sensor_3``, ``bearing_passive``. The
    class of an episode's fault is
    :func:`~rotorfdi_bench.sim.faults.isolation_class` of its ground truth, the same
    that the benchmark's isolation scoring uses.

    ## Observation Space

    ``FrameBox(shape=(frame_samples, n_sensors + 1), float64, ...)``, a
    :class:`gymnasium.spaces.Box` (subclass with a compact repr, see
    :mod:`rotorfdi_bench.envs.spaces`) with bounds |displacement| <= 1 m,
    |speed| <= 1e4 rad/s, angle in [0, 2 pi]: one frame of consecutive samples
    (default 10 ms = 100 samples at 10 kHz; down to one sample with
    ``frame_samples=1``):

    | Column        | Observation                               | Unit  |
    |---------------|-------------------------------------------|-------|
    | 0..n_s-1      | displacement sensors s1..s<n_s> (noisy)   | m     |
    | n_s           | tachometer speed                          | rad/s |
    | n_s+1 (opt.)  | rotation angle mod 2 pi (``include_angle``) | rad |

    Options for RL libraries (defaults keep the physical frame):

    * ``flat_observation=True``: shape ``(frame_samples * n_columns,)``, sample-major
      (``obs.reshape(frame_samples, n_columns)`` gives the frame back), the 1-D
      vector that stable-baselines3 expects (its ``check_env`` passes without warnings);
    * ``dtype="float32"``: observations (and the space) in float32;
    * ``normalize=True``: columns divided by fixed scales -- displacement by
      10 um (:data:`~rotorfdi_bench.envs.spaces.DISPLACEMENT_SCALE_M`), speed by
      1000 rad/s (:data:`~rotorfdi_bench.envs.spaces.SPEED_SCALE_RAD_S`), angle by
      2 pi -- so that all inputs are of order one; the bounds are divided alike.

    ## Rewards

    Consistent with the NAB-like score of :mod:`rotorfdi_bench.harness.scoring`. Let
    t be the time of the last sample of the frame the action decides on,
    t_on the onset, and the weights ``tp_weight`` A_tp (1.0), ``fp_weight``
    A_fp (0.11), ``fn_weight`` A_fn (1.0), ``delay_half_life_s`` t_half (0.1 s):

    * false alarm (alarm switched on while t < t_on, or in a fault-free
      episode; one per alarm event, i.e. on 0 -> 1 changes): ``-A_fp``;
    * first alarm with t >= t_on: ``A_tp * 2^(-(t - t_on) / t_half)``, times
      ``wrong_class_factor`` (0.5) in the isolation variant when the class is wrong;
    * fault never detected when the episode ends (truncation, or termination
      on a false alarm): ``-A_fn``;
    * otherwise 0. Actions with t < ``warmup_s`` are ignored.

    So the episode return is
    ``-A_fp n_fa + [detected] A_tp 2^(-delay / t_half) - [missed] A_fn``, this
    episode's term of the raw NAB score S in :mod:`rotorfdi_bench.harness.scoring`
    (default profile weights) with alarms evaluated at frame ends. One
    difference by design: with ``terminate_on_alarm`` a false alarm ends the
    episode, so a fault that was still to come counts as missed (the harness
    would count an alarm held on through the onset as a detection too).

    ## Starting State

    The rotor runs in its (quasi-)steady unbalance response at the first
    speed of the profile; the first frame is returned by ``reset``.

    ## Episode End

    * Termination: on the first alarm when ``terminate_on_alarm`` (default True).
    * Truncation: after the decision on the last complete frame of the
      episode (``duration_s`` of the scenario; a trailing partial frame is dropped).

    The registered ``max_episode_steps`` (so :class:`gymnasium.wrappers.TimeLimit` and
    ``env.spec`` show the horizon) is 100, the number of frames with the defaults
    (1 s episodes of ``paper-8sensor``, 10 ms frames). With a longer horizon (other
    scenario, ``frame_s`` or ``frame_samples``) pass
    ``max_episode_steps=env.unwrapped.n_frames`` (or -1 for none) to
    ``gymnasium.make``: the environment truncates by itself at its last frame, a
    TimeLimit of 100 would cut longer episodes short.

    ## Arguments

    ``gymnasium.make("rotorfdi_bench:RotorFDI-v0", scenario="paper-8sensor",
    rig_seed=None, frame_s=0.01, frame_samples=None, isolation=False,
    terminate_on_alarm=True, include_angle=False, warmup_s=0.0, tp_weight=1.0,
    fp_weight=0.11, fn_weight=1.0, delay_half_life_s=0.1, wrong_class_factor=0.5,
    scenario_overrides=None, flat_observation=False, dtype="float64", normalize=False,
    fast_truth=True, render_mode=None)``; ``render_mode`` is ``"ansi"`` (a status line) or
    ``"rgb_array"`` (sensor traces of the frame and the orbit of the first sensor
    plane; works with :class:`gymnasium.wrappers.RecordVideo`). ``scenario`` is a
    built-in name, a dict for :meth:`Scenario.from_dict` or a Scenario; ``rig_seed``
    picks another rig (initial unbalance layout). ``reset(options=...)`` takes per-episode
    overrides: Scenario fields and ``fault_type`` (name or ``"none"``),
    ``onset_s``, ``magnitude``, ``ramp_s``, ``fault_params``.

    ``reset(seed=s)`` plays episode s; later resets without a seed draw the
    next episode seed from the environment's generator.

    ## Info

    ``t_s``, ``episode_seed``, ``fault_active``, ``fault_type``, ``onset_s``,
    ``magnitude``, ``n_false_alarms``, ``detected``, ``detection_delay_s``:
    ground truth for scoring and wrappers (``onset_s`` and ``detection_delay_s``
    are +inf for "never"). **Detectors and agents must not use
    it** -- it is the answer.

    ## Vectorized environment

    ``gymnasium.make_vec("rotorfdi_bench:RotorFDI-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` gives
    :class:`~rotorfdi_bench.envs.vector.RotorFDIVectorEnv` (numpy-batched
    episodes, next-step autoreset), step by step identical to N single
    environments seeded ``seed + i``.

    ## Memory policy

    Creating an environment calls
    :func:`~rotorfdi_bench.utils.memory.retain_freed_memory`: glibc keeps freed heap
    memory of this process for reuse (``mallopt``), since every reset allocates a few
    MB of arrays whose fresh pages cost page faults. Process-wide; results do not
    depend on it; ``ROTORFDI_BENCH_KEEP_FREED_MEMORY=0`` turns it off. Resets without a
    seed keep up to :data:`~rotorfdi_bench.envs.rotor_fdi.PREFETCH` - 1 episodes made
    ahead (see :meth:`reset`; about 1 MB each with the defaults).

    ## Version History

    * v0: initial version (rotorfdi-bench 0.1).
    * v0, isolation classes (rotorfdi-bench 0.1, issue 10): the isolation actions of
      ``RotorFDIIsolation-v0`` name location-level classes of
      :data:`~rotorfdi_bench.sim.faults.ISOLATION_CLASSES` (which disc, which sensor,
      which bearing), no longer fault types. An agent trained on the fault-type actions
      must be retrained; ``RotorFDI-v0`` (detection only) is unchanged.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.config, self.action_space, self.observation_space, self._batch = env_parts(kwargs, 1)
        self.fault_classes = self.config.fault_classes
        self._renderer = None
        self._started = False
        self._ended = False  # terminated or truncated: step() raises until reset()
        self._ahead: deque = deque()  # (seed, episode) made ahead for seedless resets
        self._ahead_batch = 1  # episodes the next batch made ahead holds

    @property
    def scenario(self):
        return self.config.scenario

    @property
    def n_frames(self) -> int:
        """Steps of a full episode (complete frames of ``duration_s``)."""
        return self.config.n_frames

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start episode ``make_episode(scenario, seed)``; return ``(observation, info)``.

        Without ``seed`` the episode seed is the next draw of the environment's generator.
        Such resets are served from episodes made ahead: the draws that the next resets
        will make are read from a copy of the generator, and those episodes are made
        together with this one (one batched call: about half the cost per episode of one
        call each, e.g. ``paper-8sensor`` 0.8-0.9 vs 1.7-1.8 ms CPU for batches of 16).
        Each is the same episode as when made alone, bit for bit; the generator itself
        draws one seed per reset as always, and an episode made ahead is used only when
        its seed is the one drawn (a reseeded or otherwise used generator discards them).
        The batch grows 1, 2, 4, ... up to :data:`PREFETCH` over consecutive seedless
        resets, so at most about as many episodes are made in vain as were played. A
        reset with ``seed`` or ``options`` makes its episode alone.
        """
        if seed is not None:
            seed = check_seed(seed)
        super().reset(seed=seed)
        made = None
        if seed is not None:
            episode_seed = seed
            self._ahead.clear()
            self._ahead_batch = 1
        else:
            episode_seed = int(self.np_random.integers(0, _SEED_LIMIT))
            made = self._made_ahead(episode_seed, options)
        self._batch.load([0], [episode_seed], options, made)
        self._started = True
        self._ended = False
        return self._batch.observation_one(0), self._batch.info(0)

    def _made_ahead(self, episode_seed: int, options: dict | None) -> list | None:
        """``[episode]`` for a seedless reset that drew ``episode_seed``, from the episodes
        made ahead (making the next batch if none is left); None: make it with ``options``."""
        if self._ahead and self._ahead[0][0] != episode_seed:
            self._ahead.clear()  # the generator was reseeded or drawn from elsewhere
            self._ahead_batch = 1
        head = self._ahead.popleft() if self._ahead else None
        if options:
            return None  # this episode alone, with its overrides (the next ones stay valid)
        if head is not None:
            return [head[1]]
        peek = copy.deepcopy(self.np_random)  # the draws of the next seedless resets
        seeds = [episode_seed] + [int(peek.integers(0, _SEED_LIMIT))
                                  for _ in range(self._ahead_batch - 1)]
        self._ahead_batch = min(2 * self._ahead_batch, PREFETCH)
        made = self._batch.make(seeds)
        self._ahead.extend(zip(seeds[1:], made[1:], strict=True))
        return made[:1]

    def step(self, action):
        """Apply ``action``; return ``(observation, reward, terminated, truncated, info)``."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode has ended (terminated or truncated); call reset() "
                               "before step()")
        # a plain integer is checked directly (Discrete.contains converts it to an array)
        if not (0 <= action < self.action_space.n if type(action) is int
                else self.action_space.contains(action)):
            raise ValueError(f"action must be in {self.action_space}, got {action!r}")
        reward, terminated, truncated = self._batch.step_one(0, int(action))
        self._ended = terminated or truncated
        return self._batch.observation_one(0), reward, terminated, truncated, self._batch.info(0)

    def render(self):
        """``ansi``: one status line; ``rgb_array``: (360, 800, 3) uint8 picture of the sensor
        traces of the current frame and the orbit of the first sensor plane
        (:mod:`rotorfdi_bench.envs.render`); None without a render mode."""
        if self.render_mode is None:
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        info = self._batch.info(0)
        status = (f"t={info['t_s']:.4f} s  alarms(false)={info['n_false_alarms']}  "
                  f"detected={info['detected']}")
        if self.render_mode == "ansi":
            return status
        if self._renderer is None:
            from .render import FrameRenderer, orbit_pair

            sensors = self.scenario.nominal_config().sensors
            self._renderer = FrameRenderer(
                [s.name for s in sensors], orbit_pair(sensors), self.scenario.sample_rate_hz
            )
        return self._renderer.draw(self._batch.raw_frames(0), info["t_s"], status)

    def close(self):
        """Release the renderer (if any)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
