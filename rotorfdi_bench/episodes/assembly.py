"""Episode assembly: truth model, truth system and simulation of ``(scenario, seed)`` episodes.

:func:`make_episode` turns ``(scenario, seed)`` into a
:class:`~rotorfdi_bench.episodes.recording.Recording` with its
:class:`~rotorfdi_bench.episodes.recording.GroundTruth`:

1. :func:`build_episode_spec` draws the random components
   (:mod:`rotorfdi_bench.episodes.sampling`), builds the episode's perturbed
   truth model (:func:`truth_state_space`, cached per rig config) and the
   :class:`~rotorfdi_bench.sim.system.TruthSystem` with the unbalance and
   fault inputs; :func:`build_episode_specs` does so for a batch, with the fast truth
   models of its episodes computed as one stack
   (:func:`~rotorfdi_bench.episodes.perturbed.fast_truth_state_spaces`; every spec the
   same bits as alone);
2. the specs are simulated together (:func:`~rotorfdi_bench.sim.integrators.simulate_batch`,
   identical to one by one) and passed through the scenario's measurement chain.

Nonlinear branch: an episode with a physics fault (crack, misalignment, rub;
:data:`~rotorfdi_bench.sim.faults.PHYSICS_FAULTS`) is simulated on the exact truth model
in the deviation form of :func:`~rotorfdi_bench.sim.nonlinear.simulate_deviation`: its
linear part (healthy rotor, unbalance forcing) goes through the same linear batch as every
other episode, the states of that linear response on a fine grid (``2 nonlinear_substeps``
points per sample, a second linear run with all states as outputs) drive the fault
forces, and RK4 integrates the fault's deviation from the onset on. Episodes without a
physics fault never enter this branch, so the linear fast path is unchanged.

:func:`make_episodes` batches many test seeds, :func:`make_branch_episodes`
serves the design kit's SeedSequence branches.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..physics.rotor import RotorConfig
from ..physics.statespace import RotorStateSpace
from ..sim.faults import (
    MODEL_FAULTS,
    PHYSICS_FAULTS,
    SENSOR_FAULTS,
    UNBALANCE_FAULTS,
    Fault,
    bearing_stiffness_change,
    fault_unbalance_input,
)
from ..sim.integrators import simulate_batch
from ..sim.measurement import DisplacementNoise
from ..sim.nonlinear import simulate_deviation
from ..sim.physics_faults import physics_fault_force, physics_fault_params
from ..sim.profiles import SpeedProfile
from ..sim.system import FaultTiming, TruthSystem
from .perturbed import VariedRotorModel, fast_truth_state_spaces, fast_truth_supported
from .recording import GroundTruth, Recording
from .sampling import (
    component_generator,
    draw_fault,
    draw_rig_variation,
    draw_speed,
    episode_seed_sequence,
    rig_unbalances,
    varied_rig_config,
)
from .scenario import Scenario, build_truth_model, get_scenario
from .seeding import component_generators_of
from .threads import single_threaded_blas as _single_threaded_blas

__all__ = [
    "truth_state_space",
    "EpisodeSpec",
    "build_episode_spec",
    "build_episode_specs",
    "make_episode",
    "make_episodes",
    "make_episodes_deferred_noise",
    "make_branch_episodes",
    "make_design_episodes",
]


@functools.lru_cache(maxsize=64)
def truth_state_space(config: RotorConfig, truth_model: str) -> RotorStateSpace:
    """Truth model of a (perturbed) rig config; cached, since configs are hashable.

    ``truth_model`` is ``"full"`` (all FE DOF) or ``"modal<k>"`` (k modal DOF). The model
    is shared by every episode of the rig config, so its arrays are read-only.
    """
    return build_truth_model(config.build(), truth_model).make_read_only()


@dataclass
class EpisodeSpec:
    """Everything needed to simulate and measure one episode (internal, exposed for tests)."""

    scenario: Scenario
    seed: int
    system: TruthSystem
    truth_model: RotorStateSpace
    profile: SpeedProfile
    fault: Fault
    timing: FaultTiming
    noise_rng: np.random.Generator
    #: the fault-noise generator (sensor faults only, None for every other episode)
    fault_rng: np.random.Generator | None
    unbalances: list
    meta: dict
    #: state-space force of a physics fault (None for every other episode)
    physics_force: object = None


_OVERRIDE_KEYS = ("fault_type", "onset_s", "magnitude", "ramp_s", "fault_params")


def build_episode_spec(
    scenario: Scenario,
    seed_seq: np.random.SeedSequence,
    seed_label: Any,
    overrides: dict | None = None,
    fast_truth: bool = False,
) -> EpisodeSpec:
    """Draw the random components of one episode (no simulation yet).

    ``overrides`` may hold Scenario fields and the episode keys ``fault_type``
    (a name or ``"none"``), ``onset_s``, ``magnitude``, ``ramp_s``, ``fault_params``.
    ``fast_truth`` takes the truth model from
    :func:`~rotorfdi_bench.episodes.perturbed.fast_truth_state_space` where the rig
    family has a fast form (the exact one otherwise).
    """
    return build_episode_specs(scenario, [(seed_seq, seed_label, overrides)], fast_truth)[0]


@dataclass
class _Draws:
    """The random components of one episode before its truth model is built."""

    scenario: Scenario
    rngs: list
    variation: np.ndarray
    speed_kind: str
    profile: SpeedProfile
    fault: Fault


def build_episode_specs(scenario: Scenario, items, fast_truth: bool = False
                        ) -> list[EpisodeSpec]:
    """:func:`build_episode_spec` of many ``(seed_seq, seed_label, overrides)`` items.

    Each episode draws from its own generators, in the same order as alone; the fast
    truth models of the episodes of one scenario are computed as one stack
    (:func:`~rotorfdi_bench.episodes.perturbed.fast_truth_state_spaces`: each model the
    same bits as alone), so every spec equals :func:`build_episode_spec` of its item.
    """
    scenarios: dict[str, Scenario] = {}  # one overridden Scenario per distinct override
    # generators 0-3 of all episodes at once (the same states as component_generator)
    gens = component_generators_of([seq for seq, _, _ in items], range(4))
    drawn = [_draw(scenario, seq, overrides, scenarios, g)
             for (seq, _, overrides), g in zip(items, gens, strict=True)]
    models: list = [None] * len(drawn)
    stacks: dict[int, list[int]] = {}  # episodes with a fast truth model, per scenario
    for j, d in enumerate(drawn):
        # the fault-physics models need the FE rotor of the exact truth model
        if (fast_truth and d.fault.fault_type not in PHYSICS_FAULTS
                and fast_truth_supported(d.scenario)):
            stacks.setdefault(id(d.scenario), []).append(j)
        else:
            models[j] = truth_state_space(varied_rig_config(d.scenario, d.variation),
                                          d.scenario.truth_model)
    for js in stacks.values():
        sc = drawn[js[0]].scenario
        for j, model in zip(js, fast_truth_state_spaces(sc, [drawn[j].variation for j in js]),
                            strict=True):
            models[j] = model
    # rig_unbalances once per scenario (its cache key hashes the nominal RotorConfig)
    layouts = {id(d.scenario): d.scenario for d in drawn}
    layouts = {k: rig_unbalances(sc) for k, sc in layouts.items()}
    return [_episode_spec(d, model, label, list(layouts[id(d.scenario)]))
            for d, model, (_, label, _) in zip(drawn, models, items, strict=True)]


def _draw(scenario: Scenario, seed_seq: np.random.SeedSequence, overrides: dict | None,
          scenarios: dict, generators: list) -> _Draws:
    """Rig variation, speed profile and fault of one episode (its generators in order;
    ``generators``: ``component_generator(seed_seq, i)`` for i < 4, made for the batch)."""
    overrides = dict(overrides or {})
    episode_keys = {k: overrides.pop(k) for k in list(overrides) if k in _OVERRIDE_KEYS}
    if overrides:
        key = repr(sorted(overrides.items()))
        if key not in scenarios:
            scenarios[key] = Scenario.from_dict({**scenario.to_dict(), **overrides})
        scenario = scenarios[key]
    var_rng, speed_rng, noise_rng, fault_rng = generators
    variation = draw_rig_variation(var_rng)
    speed_kind, profile = draw_speed(scenario, speed_rng)
    fault = draw_fault(scenario, fault_rng, episode_keys)
    # the fault-noise generator draws for sensor faults only: made only for them
    fault_noise_rng = (component_generator(seed_seq, 4)
                       if fault.fault_type in SENSOR_FAULTS else None)
    rngs = [var_rng, speed_rng, noise_rng, fault_rng, fault_noise_rng]
    return _Draws(scenario, rngs, variation, speed_kind, profile, fault)


def _episode_spec(d: _Draws, model: RotorStateSpace, seed_label: Any, unbalances: list
                  ) -> EpisodeSpec:
    """The spec of drawn episode ``d`` on its truth model (``unbalances``: a list of its own
    of ``rig_unbalances(d.scenario)``): inputs, timing and metadata."""
    scenario, fault, profile = d.scenario, d.fault, d.profile
    physics = fault.fault_type in PHYSICS_FAULTS
    if isinstance(model.rotor, VariedRotorModel):  # one model per episode: nothing to share
        E_D = model.unbalance_input(unbalances)
    else:
        E_D = _unbalance_input_cached(model, tuple(unbalances))
    E_F = dA = None
    if fault.fault_type in UNBALANCE_FAULTS:
        E_F = fault_unbalance_input(model, fault, unbalances)
    elif fault.fault_type in MODEL_FAULTS:
        dA = bearing_stiffness_change(model, fault.params["bearing"], fault.magnitude)
    system = TruthSystem(model.A0, model.Ag, model.B, model.C, E_D, E_F, dA)
    fs = scenario.sample_rate_hz
    physics_force = None
    if physics:
        physics_force = physics_fault_force(
            model, fault.fault_type, fault.magnitude,
            physics_fault_params(fault.fault_type, fault.params), fault.onset_s, fault.ramp_s)
    if fault.is_faulty and fault.fault_type not in SENSOR_FAULTS + PHYSICS_FAULTS:
        timing = FaultTiming(int(round(fault.onset_s * fs)), int(round(fault.ramp_s * fs)))
    else:
        timing = FaultTiming()
    meta = {
        "scenario": scenario.name,
        "seed": seed_label,
        "rig_seed": scenario.rig_seed,
        "n_sensors": scenario.n_sensors,
        "truth_model": scenario.truth_model,
        "speed_profile": d.speed_kind,  # the kind drawn (the scenario's, if it has one)
        "speed_profile_params": profile.to_dict(),
        "noise_std_m": scenario.noise_std_m,
        "lowpass_hz": scenario.lowpass_hz,
    }
    _, _, noise_rng, _, fault_noise_rng = d.rngs
    return EpisodeSpec(scenario, seed_label, system, model, profile, fault, timing, noise_rng,
                       fault_noise_rng, unbalances, meta, physics_force)


_E_CACHE: dict = {}


def _unbalance_input_cached(model: RotorStateSpace, unbalances: tuple) -> np.ndarray:
    # keep the same array object for the same (model, layout) so simulate_batch can share matrices
    key = (id(model), unbalances)
    hit = _E_CACHE.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    if len(_E_CACHE) > 128:
        _E_CACHE.clear()
    E = model.force_input(_unbalance_distribution(model.rotor, unbalances))
    E.flags.writeable = False  # shared by the episodes of this model and layout
    _E_CACHE[key] = (model, E)
    return E


_EQ_CACHE: dict = {}


def _unbalance_distribution(rotor, unbalances: tuple) -> np.ndarray:
    """``rotor.unbalance_distribution(unbalances)``, memoised across rigs with one mesh.

    The FE force distribution of a layout depends on the mesh alone (node positions,
    DOF count, shaft length), which every varied rig of a scenario shares; each exact
    truth model is new, so a per-model memo would never hit. Same function, same
    inputs: the same array bit for bit. Read-only (shared).
    """
    key = (rotor.nodes_m.tobytes(), rotor.n_dof, rotor.config.length_m, unbalances)
    hit = _EQ_CACHE.get(key)
    if hit is None:
        if len(_EQ_CACHE) > 128:
            _EQ_CACHE.clear()
        hit = rotor.unbalance_distribution(list(unbalances))
        hit.flags.writeable = False
        _EQ_CACHE[key] = hit
    return hit


def _finish(spec: EpisodeSpec, sim, defer_noise: bool = False):
    """Measured Recording of a simulated spec; with ``defer_noise`` (where the chain allows
    it) ``(Recording of the noise-free signals, DisplacementNoise)``, else ``(Recording,
    None)``."""
    sc = spec.scenario
    fs = sc.sample_rate_hz
    chain = sc.measurement_chain  # built once per scenario object (a batch's episodes share it)
    fault = spec.fault if spec.fault.fault_type in SENSOR_FAULTS else None
    args = (sim.y, sim.speed_rad_s, sim.angle_rad, fs, spec.noise_rng)
    noise = None
    if defer_noise and chain.can_defer_noise(fault):
        y, speed, angle, noise = chain.measure_deferred(*args, fault, spec.fault_rng)
    else:
        # sim.y is this episode's own noise-free signal (a view into the batch's stack):
        # the noisy signal takes its memory, and so do noise-free tachometer channels
        # (the episode's rows of the batch's speed and angle arrays)
        y, speed, angle = chain.measure(*args, fault=fault, fault_rng=spec.fault_rng,
                                        overwrite_y_true=True, reuse_tach_inputs=True)
    rec = _recording(spec, y, speed, angle)
    return (rec, noise) if defer_noise else rec


def _recording(spec: EpisodeSpec, y, speed, angle) -> Recording:
    fs = spec.scenario.sample_rate_hz
    n = y.shape[0]
    active = np.zeros(n, dtype=bool)
    if spec.fault.is_faulty:
        active[int(round(spec.fault.onset_s * fs)) :] = True
    params = dict(spec.fault.params)
    truth = GroundTruth(
        active, spec.fault.fault_type, spec.fault.onset_s, spec.fault.magnitude, params
    )
    u = np.zeros((n, spec.system.n_inputs))
    return Recording(
        fs, y, speed, angle, u, tuple(spec.truth_model.sensor_names), truth, dict(spec.meta)
    )


def _physics_deviation(spec: EpisodeSpec, n: int, fs: float, grid_step_rad_s: float,
                       stages: int) -> np.ndarray:
    """Output deviation (n, n_y) of a physics fault (module docstring, nonlinear branch)."""
    substeps = spec.scenario.nonlinear_substeps
    per = 2 * substeps
    sysm = spec.system
    full = TruthSystem(sysm.A0, sysm.Ag, sysm.B, np.eye(sysm.n_states), sysm.E_unbalance)
    fine = simulate_batch([full], [spec.profile], per * (n - 1) + 1, per * fs,
                          grid_step_rad_s=grid_step_rad_s, bearing_ramp_stages=stages)[0]
    k0 = int(round(spec.fault.onset_s * fs))
    return simulate_deviation(spec.truth_model, [spec.physics_force], fine.y, fine.angle_rad,
                              fine.speed_rad_s, 1.0 / (per * fs), substeps, k0)


def _simulate_specs(specs: list[EpisodeSpec], defer_noise: bool = False) -> list:
    """Recordings of the specs (one simulate_batch call per numerics group); with
    ``defer_noise`` pairs ``(Recording, DisplacementNoise or None)`` (see :func:`_finish`)."""
    if not specs:
        return []
    out: list = [None] * len(specs)
    # group by (n_samples, fs, numerics) so that one simulate_batch call shares its cache
    groups: dict[tuple, list[int]] = {}
    for i, sp in enumerate(specs):
        sc = sp.scenario
        groups.setdefault(
            (sc.n_samples, sc.sample_rate_hz, sc.grid_step_rad_s, sc.bearing_ramp_stages), []
        ).append(i)
    for (n, fs, gs, st), idx in groups.items():
        sims = simulate_batch(
            [specs[i].system for i in idx],
            [specs[i].profile for i in idx],
            n,
            fs,
            timings=[specs[i].timing for i in idx],
            grid_step_rad_s=gs,
            bearing_ramp_stages=st,
        )
        for i, sim in zip(idx, sims, strict=True):
            if specs[i].physics_force is not None:
                sim.y = sim.y + _physics_deviation(specs[i], n, fs, gs, st)
            out[i] = _finish(specs[i], sim, defer_noise)
    return out


def make_episode(
    scenario: Scenario | str | dict,
    seed: int,
    overrides: dict | None = None,
    fast_truth: bool = False,
) -> Recording:
    """One episode as a :class:`Recording` with ground truth, reproducible from (scenario, seed).

    Parameters
    ----------
    scenario : Scenario, built-in name or dict
        What the episode is drawn from (see :func:`~.scenario.get_scenario`).
    seed : int
        Episode seed (>= 0); the root of all its random components.
    overrides : dict, optional
        Scenario fields and/or episode keys (``fault_type``, ``onset_s``,
        ``magnitude``, ``ramp_s``, ``fault_params``) for this episode only.
    fast_truth : bool
        False (default): the exact truth model of the episode's rig (the reference).
        True: the fast perturbation form (:mod:`rotorfdi_bench.episodes.perturbed`;
        about 2x cheaper per episode); the same random draws, fault, onset, noise and
        labels, signals equal to about 1e-8 of their peak (``tests/test_perturbed.py``).
        The benchmark runner (its test episodes and design kits) and the environments
        use it.

    Returns
    -------
    Recording
        Sampled signals (displacements in m, speed in rad/s, angle in rad, voltages
        in V) with its ``truth`` and ``meta`` (scenario, seed, drawn profile).
    """
    scenario = get_scenario(scenario)
    with _single_threaded_blas():
        spec = build_episode_spec(
            scenario, episode_seed_sequence(seed), int(seed), overrides, fast_truth
        )
        return _simulate_specs([spec])[0]


def make_episodes(
    scenario: Scenario | str | dict,
    seeds,
    overrides: dict | None = None,
    fast_truth: bool = False,
) -> list[Recording]:
    """Episodes for many seeds (batched; identical to :func:`make_episode` one by one).

    Parameters
    ----------
    scenario : Scenario, built-in name or dict
        What the episodes are drawn from.
    seeds : iterable of int
        Episode seeds (>= 0).
    overrides : dict, optional
        As in :func:`make_episode`, for every episode.
    fast_truth : bool
        As in :func:`make_episode`.

    Returns
    -------
    list of Recording
        One labelled recording per seed, in the order of ``seeds``.
    """
    scenario = get_scenario(scenario)
    with _single_threaded_blas():
        specs = build_episode_specs(
            scenario, [(episode_seed_sequence(s), int(s), overrides) for s in seeds], fast_truth)
        return _simulate_specs(specs)


def make_episodes_deferred_noise(
    scenario: Scenario | str | dict,
    seeds,
    overrides: dict | None = None,
    fast_truth: bool = False,
) -> list[tuple[Recording, DisplacementNoise | None]]:
    """:func:`make_episodes` with the displacement noise left to draw (for the environments).

    Returns one pair ``(recording, noise)`` per seed. Where the measurement chain allows
    it (:meth:`~rotorfdi_bench.sim.measurement.MeasurementChain.can_defer_noise`),
    ``recording.y`` is the noise-free sensed signal and ``noise`` a
    :class:`~rotorfdi_bench.sim.measurement.DisplacementNoise` whose rows, added in
    sample order, give :func:`make_episodes`' ``y`` bit for bit; otherwise ``noise`` is
    None and the recording is :func:`make_episodes`' own. An environment episode that
    ends after a few frames then draws a few frames' noise (10 ms of 1 s: the
    100 000 normal draws of a 1 s 8-sensor episode cost about 1 ms).
    """
    scenario = get_scenario(scenario)
    with _single_threaded_blas():
        specs = build_episode_specs(
            scenario, [(episode_seed_sequence(s), int(s), overrides) for s in seeds], fast_truth)
        return _simulate_specs(specs, defer_noise=True)


def make_branch_episodes(
    scenario: Scenario, seed: int, branch: int, indices, overrides=None,
    fast_truth: bool = False,
) -> list[Recording]:
    """Episodes from a design-kit SeedSequence branch (disjoint from test seeds);
    ``fast_truth`` as in :func:`make_episode`."""
    return make_design_episodes(scenario, branch, [(seed, i, overrides) for i in indices],
                                fast_truth)


def make_design_episodes(scenario: Scenario, branch: int, items, fast_truth: bool = False
                         ) -> list[Recording]:
    """Episodes of design-kit branch ``items`` ``(seed, index, overrides)``, simulated
    together (each identical to :func:`make_branch_episodes` of its own item)."""
    with _single_threaded_blas():
        specs = build_episode_specs(
            scenario,
            [(episode_seed_sequence(seed, branch, i), f"{branch:x}:{seed}:{i}", overrides)
             for seed, i, overrides in items],
            fast_truth,
        )
        return _simulate_specs(specs)
