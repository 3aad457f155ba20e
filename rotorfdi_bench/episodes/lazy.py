"""Lazily simulated episodes for the environments: the first samples now, the rest later.

An environment episode with ``terminate_on_alarm`` often ends after two or three
frames, yet :func:`~rotorfdi_bench.episodes.assembly.make_episodes_deferred_noise`
simulates all of it at reset. :func:`make_episodes_lazy` simulates the first samples,
keeps the state there, and :meth:`PendingRows.fill` continues the same exact recursion
(same truth system, same discretised matrices) when the episode gets there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.faults import SENSOR_FAULTS
from ..sim.integrators import simulate_batch
from ..sim.measurement import DisplacementNoise
from ..sim.profiles import ConstantSpeed
from ..sim.system import FaultTiming
from .assembly import (
    EpisodeSpec,
    _recording,
    _simulate_specs,
    _single_threaded_blas,
    build_episode_specs,
)
from .recording import Recording
from .sampling import episode_seed_sequence
from .scenario import Scenario, get_scenario

__all__ = ["PendingRows", "make_episodes_lazy"]


@dataclass
class PendingRows:
    """The rows ``start..n-1`` of a lazily simulated episode's noise-free ``y``, not yet
    simulated (:func:`make_episodes_lazy`); :meth:`fill` simulates them into ``y``."""

    spec: EpisodeSpec
    y: np.ndarray  # (n, n_y): rows < start valid
    start: int
    x_start: np.ndarray  # state at sample ``start``
    cache: dict  # discretised matrices of the first part (shared: same system and speed)

    def fill(self) -> None:
        """Simulate samples ``start..n-1`` (continuing from ``x_start``) into ``y``."""
        sp, sc = self.spec, self.spec.scenario
        fs, k0 = sc.sample_rate_hz, self.start
        h = 1.0 / float(fs)
        # the angle at sample k0 as the whole episode's profile gives it
        phase = float(sp.profile.evaluate(np.array([k0 * h]))[0][0])
        on, ramp = sp.timing.onset_index, sp.timing.ramp_samples
        # k0 never lies inside a ramp (make_episodes_lazy): the rest starts before the
        # onset, or at full fault level
        timing = FaultTiming(on - k0, ramp) if on >= k0 else FaultTiming(0, 0)
        with _single_threaded_blas():
            sim = simulate_batch([sp.system], [ConstantSpeed(sp.profile.omega_rad_s, phase)],
                                 sc.n_samples - k0, fs, timings=[timing], x0s=[self.x_start],
                                 grid_step_rad_s=sc.grid_step_rad_s,
                                 bearing_ramp_stages=sc.bearing_ramp_stages, cache=self.cache)[0]
        self.y[k0:] = sim.y
        self.start = sc.n_samples


def _lazy_start(spec: EpisodeSpec, first_samples: int) -> int | None:
    """Samples to simulate first for a lazy episode, or None if it is simulated whole:
    a linear constant-speed episode whose noise can be deferred and that has no sensor
    fault (which acts on the whole signal). The split never falls inside a fault ramp."""
    sc = spec.scenario
    n = sc.n_samples
    if not (isinstance(spec.profile, ConstantSpeed) and spec.physics_force is None
            and spec.fault.fault_type not in SENSOR_FAULTS
            and sc.measurement_chain.can_defer_noise(None)):
        return None
    k0 = max(1, int(first_samples))
    on, ramp = spec.timing.onset_index, spec.timing.ramp_samples
    if on < k0 < on + ramp:
        k0 = on + ramp
    return k0 if k0 < n else None


def _lazy_episodes(specs: list[EpisodeSpec], k0: int) -> list:
    """``(Recording, DisplacementNoise, PendingRows)`` per spec with ``y``'s first k0 rows
    simulated: one :func:`simulate_batch` call for all (identical to one call per episode;
    the PendingRows share its memo of discretised matrices, keyed by system)."""
    sc = specs[0].scenario
    fs, n = sc.sample_rate_hz, sc.n_samples
    cache: dict = {}
    sims = simulate_batch([sp.system for sp in specs], [sp.profile for sp in specs], k0, fs,
                          timings=[sp.timing for sp in specs],
                          grid_step_rad_s=sc.grid_step_rad_s,
                          bearing_ramp_stages=sc.bearing_ramp_stages, cache=cache)
    t = np.arange(n) * (1.0 / float(fs))  # the sample times of the whole episode
    out = []
    for spec, sim in zip(specs, sims, strict=True):
        y = np.empty((n, spec.system.n_outputs))
        y[:k0] = sim.y
        # speed and angle of the whole episode, as simulate_batch samples them
        angle, speed, _ = spec.profile.evaluate(t)
        noise = DisplacementNoise(spec.noise_rng, spec.scenario.measurement_chain.noise_std_m,
                                  y.shape)
        rec = _recording(spec, y, np.array(speed, dtype=float), np.array(angle, dtype=float))
        out.append((rec, noise, PendingRows(spec, y, k0, sim.x_final.copy(), cache)))
    return out


def make_episodes_lazy(
    scenario: Scenario | str | dict,
    seeds,
    first_samples: int,
    overrides: dict | None = None,
    fast_truth: bool = True,
) -> list[tuple[Recording, DisplacementNoise | None, PendingRows | None]]:
    """:func:`make_episodes_deferred_noise` that simulates only the first samples now.

    Returns ``(recording, noise, pending)`` per seed. Where the episode allows it
    (constant speed, linear, no sensor fault, deferred noise), ``recording.y`` holds the
    noise-free signal of the first ``first_samples`` samples (or up to the end of a
    fault ramp that they reach into), and ``pending.fill()`` simulates the rest from the
    state there, continuing the same exact recursion with the same matrices; else
    ``pending`` is None and the pair is :func:`make_episodes_deferred_noise`'s.

    The split changes only the rounding of the lifted recursion's products (the state at
    the split is carried, not recomputed): the signals equal the unsplit ones to
    about 1e-13 of their peak (``tests/test_env_lazy.py``), not bit for bit, so
    ``fast_truth=False`` (the benchmark's episode bit for bit) never splits. Labels,
    speed, angle and the noise draws are the same bit for bit. An environment episode
    that ends after a few frames (``terminate_on_alarm``) then simulates a few frames.
    """
    scenario = get_scenario(scenario)
    out: list = []
    with _single_threaded_blas():
        specs = build_episode_specs(
            scenario, [(episode_seed_sequence(s), int(s), overrides) for s in seeds], fast_truth)
        starts = [_lazy_start(sp, first_samples) if fast_truth else None for sp in specs]
        whole = [sp for sp, k0 in zip(specs, starts, strict=True) if k0 is None]
        done = iter(_simulate_specs(whole, defer_noise=True))
        # the lazy ones with the same first part simulated together
        by_start: dict[int, list[int]] = {}
        for i, k0 in enumerate(starts):
            if k0 is not None:
                by_start.setdefault(k0, []).append(i)
        lazy: dict[int, tuple] = {}
        for k0, idx in by_start.items():
            triples = _lazy_episodes([specs[i] for i in idx], k0)
            lazy.update(zip(idx, triples, strict=True))
        for i, k0 in enumerate(starts):
            out.append((*next(done), None) if k0 is None else lazy[i])
    return out
