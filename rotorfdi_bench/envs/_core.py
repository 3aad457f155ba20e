"""Shared episode bookkeeping of the single and the vector environment (numpy-batched).

Both environments keep their episodes in one :class:`EpisodeBatch` (the single
environment is a batch of one), so they give identical observations, rewards
and flags step by step by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from ..episodes.assembly import make_episodes_deferred_noise
from ..episodes.lazy import make_episodes_lazy
from ..episodes.recording import Recording
from ..episodes.scenario import Scenario, get_scenario
from ..sim.faults import isolation_class, scenario_isolation_classes
from ..utils.memory import retain_freed_memory
from ..utils.validation import check_bool
from .spaces import OBSERVATION_DTYPES, FrameBox, column_bounds, column_scales

__all__ = [
    "EnvConfig",
    "EpisodeBatch",
    "env_parts",
    "episode_observations",
    "observation_bounds",
    "observation_space",
]


@dataclass(frozen=True)
class EnvConfig:
    """Validated environment options (see :class:`~rotorfdi_bench.envs.rotor_fdi.RotorFDIEnv`)."""

    scenario: Scenario
    frame_samples: int
    isolation: bool
    terminate_on_alarm: bool
    include_angle: bool
    warmup_s: float
    tp_weight: float
    fp_weight: float
    fn_weight: float
    delay_half_life_s: float
    wrong_class_factor: float
    flat_observation: bool = False
    dtype: str = "float64"
    normalize: bool = False
    fast_truth: bool = True

    @classmethod
    def build(
        cls,
        scenario="paper-8sensor",
        rig_seed=None,
        frame_s=0.01,
        frame_samples=None,
        isolation=False,
        terminate_on_alarm=True,
        include_angle=False,
        warmup_s=0.0,
        tp_weight=1.0,
        fp_weight=0.11,
        fn_weight=1.0,
        delay_half_life_s=0.1,
        wrong_class_factor=0.5,
        scenario_overrides=None,
        flat_observation=False,
        dtype="float64",
        normalize=False,
        fast_truth=True,
    ) -> "EnvConfig":
        sc = get_scenario(scenario)
        changes = dict(scenario_overrides or {})
        if rig_seed is not None:
            changes["rig_seed"] = rig_seed
        if changes:
            sc = Scenario.from_dict({**sc.to_dict(), **changes})
        n = sc.n_samples
        if frame_samples is None:
            if not np.isfinite(frame_s) or frame_s <= 0:
                raise ValueError(f"frame_s must be a duration > 0 s, got {frame_s!r}")
            frame_samples = max(1, int(round(frame_s * sc.sample_rate_hz)))
            if frame_samples > n:
                raise ValueError(
                    f"frame_s={frame_s} s must not exceed the episode duration_s="
                    f"{sc.duration_s} s ({n} samples)"
                )
        if int(frame_samples) != frame_samples or not 1 <= frame_samples <= n:
            raise ValueError(
                f"frame_samples must be an integer in [1, {n}] (episode length), "
                f"got {frame_samples!r}"
            )
        for name, v in (
            ("warmup_s", warmup_s),
            ("tp_weight", tp_weight),
            ("fp_weight", fp_weight),
            ("fn_weight", fn_weight),
        ):
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not delay_half_life_s > 0:
            raise ValueError(f"delay_half_life_s must be > 0 s, got {delay_half_life_s!r}")
        if not 0.0 <= wrong_class_factor <= 1.0:
            raise ValueError(f"wrong_class_factor must lie in [0, 1], got {wrong_class_factor!r}")
        dtype_name = _dtype_name(dtype)
        for name, v in (("flat_observation", flat_observation), ("normalize", normalize),
                        ("fast_truth", fast_truth)):
            check_bool(name, v)
        return cls(
            sc,
            int(frame_samples),
            bool(isolation),
            bool(terminate_on_alarm),
            bool(include_angle),
            float(warmup_s),
            float(tp_weight),
            float(fp_weight),
            float(fn_weight),
            float(delay_half_life_s),
            float(wrong_class_factor),
            bool(flat_observation),
            dtype_name,
            bool(normalize),
            bool(fast_truth),
        )

    @property
    def n_frames(self) -> int:
        return self.scenario.n_samples // self.frame_samples

    @property
    def n_columns(self) -> int:
        return self.scenario.n_sensors + 1 + int(self.include_angle)

    @property
    def fault_classes(self) -> tuple[str, ...]:
        """Isolation classes (action i + 1 <-> class i): the scenario's classes in
        :data:`~rotorfdi_bench.sim.faults.ISOLATION_CLASSES` order."""
        return scenario_isolation_classes(self.scenario.fault_types, self.scenario.n_sensors)

    @property
    def n_actions(self) -> int:
        return 1 + len(self.fault_classes) if self.isolation else 2


def _dtype_name(dtype) -> str:
    try:
        name = np.dtype(dtype).name
    except TypeError:
        name = None
    if name not in OBSERVATION_DTYPES:
        raise ValueError(f"dtype must be one of {OBSERVATION_DTYPES}, got {dtype!r}")
    return name


def _column_names(cfg: EnvConfig) -> list[str]:
    names = [f"s{i + 1}" for i in range(cfg.scenario.n_sensors)] + ["speed"]
    return names + (["angle"] if cfg.include_angle else [])


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of one observation as the agent sees it.

    Shape (frame_samples, n_columns), or (frame_samples * n_columns,) sample-major
    with ``flat_observation``; divided by the normalisation scales with ``normalize``.
    """
    low, high = column_bounds(cfg.scenario.n_sensors, cfg.include_angle)
    scales = column_scales(cfg.scenario.n_sensors, cfg.include_angle, cfg.normalize)
    shape = _observation_shape(cfg)
    k = cfg.frame_samples
    return (np.tile(low / scales, (k, 1)).reshape(shape),
            np.tile(high / scales, (k, 1)).reshape(shape))


def _observation_shape(cfg: EnvConfig) -> tuple[int, ...]:
    k, c = cfg.frame_samples, cfg.n_columns
    return (k * c,) if cfg.flat_observation else (k, c)


def observation_space(cfg: EnvConfig, num: int | None = None) -> FrameBox:
    """The observation space of one environment, or of ``num`` batched ones."""
    low, high = observation_bounds(cfg)
    if num is not None:
        low = np.broadcast_to(low, (num, *low.shape))
        high = np.broadcast_to(high, (num, *high.shape))
    dtype = np.dtype(cfg.dtype)  # bounds cast first: Box warns when it lowers the precision
    return FrameBox(low.astype(dtype), high.astype(dtype), dtype, _column_names(cfg))


def episode_observations(rec: Recording, cfg: EnvConfig, out: np.ndarray | None = None,
                         sensor_rows: int | None = None):
    """(n_frames, frame_samples, n_columns) raw frames: sensors (m), speed (rad/s)[, angle (rad)].

    Always float64 in physical units and not clipped; :meth:`EpisodeBatch.observation`
    clips each frame to the bounds (physically never active) and applies the dtype,
    normalisation and flattening options. ``out``: an array of that shape to fill;
    ``sensor_rows``: fill only the first rows' sensor columns (a lazily simulated episode).
    """
    k = cfg.frame_samples
    n = cfg.n_frames * k
    n_s = cfg.scenario.n_sensors
    if out is None:
        out = np.empty((cfg.n_frames, k, cfg.n_columns))
    flat = out.reshape(n, cfg.n_columns)  # a view: out is contiguous
    m = n if sensor_rows is None else min(n, sensor_rows)
    flat[:m, :n_s] = rec.y[:m]
    flat[:, n_s] = rec.speed_rad_s[:n]
    if cfg.include_angle:
        np.mod(rec.angle_rad[:n], 2.0 * np.pi, out=flat[:, -1])
    return out


#: Frames simulated at reset with ``fast_truth`` (the rest when the episode gets there):
#: with ``terminate_on_alarm`` a random policy's episodes end after 2-3 frames.
LAZY_FRAMES = 4

#: Scenario fields that fix the spaces: not allowed as per-episode reset options.
_SHAPE_KEYS = frozenset({"duration_s", "sample_rate_hz", "n_sensors", "fault_types"})


class EpisodeBatch:
    """State of ``num`` parallel episodes: frames, labels and reward bookkeeping."""

    def __init__(self, cfg: EnvConfig, num: int):
        self.cfg = cfg
        self.num = num
        F, k, c = cfg.n_frames, cfg.frame_samples, cfg.n_columns
        self.obs = np.zeros((num, F, k, c))
        self.onset_s = np.full(num, np.nan)
        self.faulty = np.zeros(num, dtype=bool)
        self.fault_type = np.array(["none"] * num, dtype=object)
        self.magnitude = np.zeros(num)
        self.fault_class = np.full(num, -1, dtype=np.int64)
        self.seed = np.zeros(num, dtype=np.int64)
        self.frame = np.zeros(num, dtype=np.int64)  # index of the frame last returned
        self.prev_alarm = np.zeros(num, dtype=bool)
        self.detected = np.zeros(num, dtype=bool)
        self.delay_s = np.full(num, np.nan)
        self.n_false_alarms = np.zeros(num, dtype=np.int64)
        self._noise: list = [None] * num  # DisplacementNoise still to add, per slot
        self._pending: list = [None] * num  # PendingRows of a lazily simulated episode
        self._rows = np.zeros(num, dtype=np.int64)  # rows with their sensor columns filled
        self._noisy_frames = np.zeros(num, dtype=np.int64)  # frames with their noise added
        self._scales = column_scales(cfg.scenario.n_sensors, cfg.include_angle, True)
        self._low, self._high = column_bounds(cfg.scenario.n_sensors, cfg.include_angle)
        self._last_frame = cfg.n_frames - 1  # a property of the config: read once
        self._classes = cfg.fault_classes  # alike (derived from the scenario on every read)

    # -- episodes -------------------------------------------------------------------
    def make(self, seeds, options: dict | None = None) -> list[tuple]:
        """The episodes of ``seeds`` (one batched call), to :meth:`load` now or later:
        ``(Recording, DisplacementNoise or None, PendingRows or None)`` per seed."""
        fixed = sorted(set(options or {}) & _SHAPE_KEYS)
        if fixed:
            raise ValueError(
                f"reset options {fixed} would change the observation shape; pass them when "
                "making the environment (scenario or scenario_overrides)"
            )
        # the displacement noise is drawn frame by frame as the episode is played
        # (_add_noise): the same numbers, but an episode that ends after a few frames
        # draws only those frames' (most of a reset's cost otherwise)
        seeds_int = [int(s) for s in seeds]
        if self.cfg.fast_truth:
            # and the signal simulated as far as it is played (make_episodes_lazy): the
            # first frames now, the rest when the episode reaches it
            return make_episodes_lazy(self.cfg.scenario, seeds_int,
                                      LAZY_FRAMES * self.cfg.frame_samples, overrides=options)
        # the benchmark's episode bit for bit: simulated whole
        return [(*pair, None) for pair in make_episodes_deferred_noise(
            self.cfg.scenario, seeds_int, overrides=options, fast_truth=False)]

    def load(self, indices, seeds, options: dict | None = None,
             made: list[tuple] | None = None) -> None:
        """Start the episodes ``seeds`` in slots ``indices``: simulated now (one batched
        call, :meth:`make`), or ``made`` by an earlier :meth:`make` call for these seeds."""
        indices = list(indices)
        if not indices:
            return
        triples = self.make(seeds, options) if made is None else made
        classes = self._classes
        for i, s, (rec, noise, pending) in zip(indices, seeds, triples, strict=True):
            rows = None if pending is None else pending.start
            episode_observations(rec, self.cfg, out=self.obs[i], sensor_rows=rows)
            self._pending[i] = pending
            self._rows[i] = self.obs.shape[1] * self.obs.shape[2] if rows is None else rows
            self._noise[i] = noise
            self._noisy_frames[i] = 0
            tr = rec.truth
            self.onset_s[i] = tr.onset_s
            self.faulty[i] = tr.is_faulty
            self.fault_type[i] = tr.fault_type
            self.magnitude[i] = tr.magnitude
            cls = isolation_class(tr.fault_type, tr.params)
            self.fault_class[i] = classes.index(cls) if cls in classes else -1
            self.seed[i] = int(s)
            self.frame[i] = 0
            self.prev_alarm[i] = False
            self.detected[i] = False
            self.delay_s[i] = np.nan
            self.n_false_alarms[i] = 0

    def observation(self, indices=None) -> np.ndarray:
        """Current frames of the episodes ``indices`` (all by default), as the agent sees
        them: a new array of the configured dtype, normalised and flattened if asked."""
        idx = np.arange(self.num) if indices is None else np.asarray(indices)
        for i in idx.tolist():
            self._add_noise(i, int(self.frame[i]))
        frames = self.obs[idx, self.frame[idx]]  # fancy indexing: a new array
        return self._as_seen(frames).reshape(idx.size, *_observation_shape(self.cfg))

    def observation_one(self, i: int) -> np.ndarray:
        """:meth:`observation` of episode ``i`` alone, ``observation([i])[0]``: the same
        values (the same operations on the same frame) without the index arrays."""
        frame = int(self.frame[i])
        self._add_noise(i, frame)
        return self._as_seen(self.obs[i, frame].copy()).reshape(_observation_shape(self.cfg))

    def _as_seen(self, frames: np.ndarray) -> np.ndarray:
        """Physical frames (a new float64 array, changed in place) as the agent sees them:
        kept in the space's bounds, normalised if asked, in the configured dtype."""
        # never active; keeps obs in the space (the ufuncs: np.clip's wrapper costs more
        # than the two comparisons on one frame)
        np.minimum(frames, self._high, out=frames)
        np.maximum(frames, self._low, out=frames)
        if self.cfg.normalize:
            np.divide(frames, self._scales, out=frames)
        return frames.astype(self.cfg.dtype, copy=False)

    def _add_noise(self, i: int, frame: int) -> None:
        """Add the deferred displacement noise of episode i up to frame ``frame``, in order."""
        k, n_s = self.cfg.frame_samples, self.cfg.scenario.n_sensors
        pending = self._pending[i]
        if pending is not None and (frame + 1) * k > self._rows[i]:
            pending.fill()  # the rest of the episode's signal, noise-free
            flat = self.obs[i].reshape(-1, self.cfg.n_columns)
            a = int(self._rows[i])
            flat[a:, :n_s] = pending.y[a : flat.shape[0]]
            self._rows[i] = flat.shape[0]
            self._pending[i] = None
        noise = self._noise[i]
        if noise is None:
            return
        f = int(self._noisy_frames[i])
        if frame >= f:
            # frames f..frame as one block of rows: the same draws as frame by frame
            block = self.obs[i, f : frame + 1].reshape(-1, self.cfg.n_columns)  # a view
            noise.add_to(block[:, :n_s], f * k)
            self._noisy_frames[i] = frame + 1

    def raw_frames(self, i: int) -> np.ndarray:
        """(frames so far, frame_samples, n_columns) physical frames of episode i (rendering)."""
        self._add_noise(i, int(self.frame[i]))
        return self.obs[i, : self.frame[i] + 1]

    def decision_time_s(self, frames: np.ndarray) -> np.ndarray:
        """Time (s) of the last sample of frame ``frames`` (when the agent decides on it)."""
        k = self.cfg.frame_samples
        return ((frames + 1) * k - 1) / self.cfg.scenario.sample_rate_hz

    # -- one step for the episodes ``idx`` ----------------------------------------------
    def step(self, idx: np.ndarray, actions: np.ndarray):
        cfg = self.cfg
        a = np.asarray(actions, dtype=np.int64)
        t = self.decision_time_s(self.frame[idx])
        evaluated = t >= cfg.warmup_s
        alarm = (a != 0) & evaluated
        faulty = self.faulty[idx]
        onset = self.onset_s[idx]
        in_fault = faulty & (t >= np.where(faulty, onset, np.inf))
        reward = np.zeros(idx.size)
        rising = alarm & ~self.prev_alarm[idx]
        false_alarm = alarm & ~in_fault & rising
        reward -= cfg.fp_weight * false_alarm
        self.n_false_alarms[idx] += false_alarm
        true_alarm = alarm & in_fault & ~self.detected[idx]
        # the delay where an alarm is true, else 0 (only true alarms use it)
        delay = np.where(true_alarm, t - np.where(faulty, onset, 0.0), 0.0)
        decay = np.exp2(-delay / cfg.delay_half_life_s)
        if cfg.isolation:
            factor = np.where(a - 1 == self.fault_class[idx], 1.0, cfg.wrong_class_factor)
            gain = cfg.tp_weight * factor * decay
        else:
            gain = cfg.tp_weight * decay
        reward += np.where(true_alarm, gain, 0.0)
        self.detected[idx] |= true_alarm
        self.delay_s[idx] = np.where(true_alarm, delay, self.delay_s[idx])
        self.prev_alarm[idx] = alarm
        terminated = alarm & cfg.terminate_on_alarm
        last = self.frame[idx] >= self._last_frame
        truncated = last & ~terminated
        ended = terminated | truncated
        missed = ended & faulty & ~self.detected[idx]
        reward -= cfg.fn_weight * missed
        self.frame[idx] = np.where(last, self.frame[idx], self.frame[idx] + 1)
        return reward, terminated, truncated

    def step_one(self, i: int, action: int) -> tuple[float, bool, bool]:
        """:meth:`step` of episode ``i`` alone on Python scalars: ``(reward, terminated,
        truncated)``. The same IEEE operations in the same order as :meth:`step` (booleans
        enter the reward as 0.0 / 1.0 factors, the decay is numpy's ``exp2``), so the
        same reward bits (``tests/test_env_step_one.py``); numpy's calls on arrays of one
        element cost the single environment's step about ten times as much."""
        cfg = self.cfg
        frame = int(self.frame[i])
        t = ((frame + 1) * cfg.frame_samples - 1) / cfg.scenario.sample_rate_hz
        alarm = action != 0 and t >= cfg.warmup_s
        faulty, onset = bool(self.faulty[i]), float(self.onset_s[i])
        in_fault = faulty and t >= onset
        reward = 0.0
        false_alarm = alarm and not in_fault and not self.prev_alarm[i]
        reward -= cfg.fp_weight * float(false_alarm)
        self.n_false_alarms[i] += false_alarm
        true_alarm = alarm and in_fault and not self.detected[i]
        if true_alarm:
            delay = t - onset
            decay = float(np.exp2(-delay / cfg.delay_half_life_s))
            if cfg.isolation:
                factor = 1.0 if action - 1 == self.fault_class[i] else cfg.wrong_class_factor
                gain = cfg.tp_weight * factor * decay
            else:
                gain = cfg.tp_weight * decay
            reward += gain
            self.detected[i] = True
            self.delay_s[i] = delay
        self.prev_alarm[i] = alarm
        terminated = alarm and cfg.terminate_on_alarm
        last = frame >= self._last_frame
        truncated = last and not terminated
        missed = (terminated or truncated) and faulty and not self.detected[i]
        reward -= cfg.fn_weight * float(missed)
        if not last:
            self.frame[i] = frame + 1
        return reward, bool(terminated), bool(truncated)

    def info(self, i: int) -> dict:
        """Ground truth of episode i; "never" is +inf (not NaN, so infos compare equal)."""
        t = float(self.decision_time_s(self.frame[i]))
        onset = float(self.onset_s[i]) if self.faulty[i] else float("inf")
        delay = float(self.delay_s[i]) if self.detected[i] else float("inf")
        return {
            "t_s": t,
            "episode_seed": int(self.seed[i]),
            "fault_active": bool(self.faulty[i] and t >= onset),
            "fault_type": str(self.fault_type[i]),
            "onset_s": onset,
            "magnitude": float(self.magnitude[i]),
            "n_false_alarms": int(self.n_false_alarms[i]),
            "detected": bool(self.detected[i]),
            "detection_delay_s": delay,
        }


def env_parts(options: dict[str, Any],
              num: int) -> tuple[EnvConfig, spaces.Discrete, FrameBox, EpisodeBatch]:
    """What both environments build from their keyword ``options``: the config
    (:meth:`EnvConfig.build`), the action space and the observation space of one
    environment, and the episode batch of ``num`` slots.

    Sets the process's allocator to keep freed memory
    (:func:`~rotorfdi_bench.utils.memory.retain_freed_memory`): every reset allocates
    a few MB of episode arrays, whose pages would otherwise be faulted in afresh.
    """
    retain_freed_memory()
    cfg = EnvConfig.build(**options)
    return cfg, spaces.Discrete(cfg.n_actions), observation_space(cfg), EpisodeBatch(cfg, num)
