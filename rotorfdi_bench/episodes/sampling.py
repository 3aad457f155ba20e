"""Random draws of an episode: seed sequences, the rig's unbalance layout, rig variation,
speed profile and fault.

Everything random in an episode comes from generators spawned from its root
:func:`episode_seed_sequence`, one per component, in this order (see
:func:`component_generators`): rig variation, speed profile, measurement noise,
fault draw, fault noise. So an episode is reproducible from the scenario and its
seed alone, and changing e.g. the noise level does not change the fault draw.
Test episodes use ``SeedSequence(seed)``; calibration and design episodes of the
:class:`~rotorfdi_bench.episodes.designkit.DesignKit` use ``SeedSequence(seed,
spawn_key=(branch, i))`` with the branches :data:`BRANCH_CALIBRATION` and
:data:`BRANCH_DESIGN`, streams disjoint from every test seed. The rig's initial
unbalance layout belongs to the rig, not to the episode: it is drawn from
``rig_seed`` alone (:func:`rig_unbalances`).

Each draw function takes a fixed number of variates whatever the outcome, so the
draws of one component never shift those of another. The distributions are
documented with the scenario fields in :mod:`rotorfdi_bench.episodes.scenario`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from ..physics.rig import PAPER_RIG_GEOMETRY, paper_rig_config
from ..physics.rotor import RotorConfig, Unbalance
from ..sim.faults import (
    DEFAULT_MAGNITUDES,
    FAULT_UNITS,
    MODEL_FAULTS,
    PHYSICS_FAULTS,
    SENSOR_FAULTS,
    Fault,
    check_fault_type,
)
from ..sim.profiles import ConstantSpeed, FluctuatingSpeed, PiecewiseLinearSpeed, SpeedProfile
from ..utils.validation import check_int, check_nonnegative, check_range
from .physics_fields import physics_fault_stations
from .scenario import SPEED_DRAWS, SPEED_PROFILES, Scenario, rig_nominal_config

__all__ = [
    "BRANCH_CALIBRATION",
    "BRANCH_DESIGN",
    "N_COMPONENTS",
    "episode_seed_sequence",
    "component_generators",
    "component_generator",
    "rig_unbalances",
    "perturbed_rig_config",
    "draw_rig_variation",
    "varied_rig_config",
    "draw_speed_profile",
    "draw_speed",
    "draw_fault",
]

#: SeedSequence spawn-key branches (test episodes use the root, spawn_key=()).
BRANCH_CALIBRATION = 0x43414C42  # "CALB"
BRANCH_DESIGN = 0x44534742  # "DSGB"
#: Number of component generators of an episode: variation, speed, noise, fault, fault noise.
N_COMPONENTS = 5


def episode_seed_sequence(
    seed: int, branch: int | None = None, index: int = 0
) -> np.random.SeedSequence:
    """Root SeedSequence of an episode: test episodes ``SeedSequence(seed)``; design-kit
    branches ``SeedSequence(seed, spawn_key=(branch, index))`` (disjoint streams)."""
    check_int("seed", seed, 0)
    if branch is None:
        return np.random.SeedSequence(int(seed))
    return np.random.SeedSequence(int(seed), spawn_key=(int(branch), int(index)))


def component_generators(seed_seq: np.random.SeedSequence) -> list[np.random.Generator]:
    """The :data:`N_COMPONENTS` generators of an episode, spawned from its root ``seed_seq``:
    ``[rig variation, speed profile, measurement noise, fault draw, fault noise]``."""
    return [np.random.default_rng(s) for s in seed_seq.spawn(N_COMPONENTS)]


def component_generator(seed_seq: np.random.SeedSequence, index: int) -> np.random.Generator:
    """Generator ``index`` of :func:`component_generators` alone, the same stream: the child
    ``SeedSequence(entropy, spawn_key + (index,), pool_size)`` that ``seed_seq.spawn``
    makes (``seed_seq`` must not have spawned children yet, as an episode's root)."""
    if seed_seq.n_children_spawned:
        raise ValueError("component_generator needs a root SeedSequence that has not spawned")
    check_int("index", index, 0, N_COMPONENTS - 1)
    child = np.random.SeedSequence(seed_seq.entropy, spawn_key=(*seed_seq.spawn_key, index),
                                   pool_size=seed_seq.pool_size)
    return np.random.default_rng(child)


@functools.lru_cache(maxsize=64)
def _rig_unbalances_cached(scenario_key: tuple) -> tuple[Unbalance, ...]:
    (rig_seed, disc_g_mm, spread, shaft_max, shaft_g_mm, cfg, left_share_max) = scenario_key
    rng = np.random.default_rng(np.random.SeedSequence(int(rig_seed), spawn_key=(0x52494721,)))
    out = []
    for disc in cfg.discs:
        me = disc_g_mm * rng.uniform(1.0 - spread, 1.0 + spread)
        out.append(Unbalance(disc.position_m, me * 1e-6, rng.uniform(0.0, 2.0 * np.pi)))
    count = int(rng.integers(0, shaft_max + 1))
    for _ in range(count):
        z = rng.uniform(0.0, cfg.length_m)
        me = rng.uniform(0.0, 2.0 * shaft_g_mm)
        out.append(Unbalance(float(z), me * 1e-6, rng.uniform(0.0, 2.0 * np.pi)))
    left = next(i for i, d in enumerate(cfg.discs) if d.name == "left")
    return tuple(_cap_share(out, left, float(left_share_max)))


def _cap_share(layout: list[Unbalance], i: int, share_max: float) -> list[Unbalance]:
    """``layout`` with unbalance ``i`` reduced (angle kept) to the share ``share_max`` of
    the total m e if it carries more; no random draw (the other draws stay as they are)."""
    total = sum(u.magnitude_kg_m for u in layout)
    me_i = layout[i].magnitude_kg_m
    if share_max >= 1.0 or me_i <= share_max * total:
        return layout
    capped = share_max / (1.0 - share_max) * (total - me_i)
    out = list(layout)
    out[i] = dataclasses.replace(layout[i], magnitude_kg_m=capped)
    return out


def rig_unbalances(scenario: Scenario) -> list[Unbalance]:
    """Initial unbalance layout of the scenario's rig, drawn from ``rig_seed`` alone (the
    distribution, including the cap ``left_disc_unbalance_share_max`` of the left disc's
    share, is documented in :mod:`rotorfdi_bench.episodes.scenario`)."""
    return list(
        _rig_unbalances_cached(
            (
                scenario.rig_seed,
                scenario.unbalance_disc_g_mm,
                scenario.unbalance_disc_spread,
                scenario.unbalance_shaft_max_count,
                scenario.unbalance_shaft_g_mm,
                rig_nominal_config(scenario),  # disc positions and shaft length
                scenario.left_disc_unbalance_share_max,
            )
        )
    )


def draw_rig_variation(rng: np.random.Generator) -> np.ndarray:
    """The five rig-variation draws of an episode: standard normals clipped to 3 sigma."""
    return np.clip(rng.standard_normal(5), -3.0, 3.0)


def varied_rig_config(scenario: Scenario, e: np.ndarray) -> RotorConfig:
    """The nominal rig with the variation ``e`` (:func:`draw_rig_variation`) applied.

    ``e`` scales (in this order) the active and passive bearing stiffness, the two disc
    masses and inertias (each by ``1 + variation * e_i``) and the modal damping ratio.
    ``e = 0`` is the nominal rig. The FE matrices depend affinely on ``e[:4]``
    (used by :mod:`rotorfdi_bench.episodes.perturbed`).
    """
    if scenario.rig_file:
        return _varied_ross_rig(scenario, e)
    g = PAPER_RIG_GEOMETRY
    geom = g.replace(
        active_bearing_stiffness_n_m=g.active_bearing_stiffness_n_m
        * (1 + scenario.variation_bearing_stiffness * e[0]),
        passive_bearing_stiffness_n_m=g.passive_bearing_stiffness_n_m
        * (1 + scenario.variation_bearing_stiffness * e[1]),
    )
    zeta = scenario.modal_damping_ratio * (1 + scenario.variation_damping * e[4])
    cfg = paper_rig_config(scenario.n_sensors, geometry=geom, modal_damping_ratio=float(zeta))
    if scenario.variation_disc_mass:
        factors = (1 + scenario.variation_disc_mass * e[2], 1 + scenario.variation_disc_mass * e[3])
        cfg = cfg.replace(
            discs=tuple(d.scaled(float(f)) for d, f in zip(cfg.discs, factors, strict=True))
        )
    return cfg


def _varied_ross_rig(scenario, e: np.ndarray) -> RotorConfig:
    """:func:`varied_rig_config` of a ROSS rig: actuator stack, other bearings' stiffness,
    left and right disc, damping (affine in ``e[:4]`` like the paper rig)."""
    zeta = scenario.modal_damping_ratio * (1 + scenario.variation_damping * e[4])
    cfg = rig_nominal_config(scenario, modal_damping_ratio=float(zeta))
    vb, vd = scenario.variation_bearing_stiffness, scenario.variation_disc_mass
    active = tuple(dataclasses.replace(a, stack_stiffness_n_m=a.stack_stiffness_n_m
                                       * (1 + vb * e[0])) for a in cfg.active_bearings)
    f = 1 + vb * e[1]
    bearings = tuple(dataclasses.replace(b, kxx=b.kxx * f, kyy=b.kyy * f, kxy=b.kxy * f,
                                         kyx=b.kyx * f) for b in cfg.bearings)
    scale = {"left": 1 + vd * e[2], "right": 1 + vd * e[3]}
    discs = tuple(d.scaled(float(scale[d.name])) if d.name in scale and vd else d
                  for d in cfg.discs)
    return cfg.replace(active_bearings=active, bearings=bearings, discs=discs)


def perturbed_rig_config(scenario: Scenario, rng: np.random.Generator) -> RotorConfig:
    """Rig of one episode: the nominal rig with rig-to-rig variation drawn from ``rng``.

    Five standard normal draws, clipped to 3 sigma, scale (in this order) the active and
    passive bearing stiffness, the two disc masses and inertias, and the modal damping ratio
    (:func:`draw_rig_variation`, :func:`varied_rig_config`).
    """
    return varied_rig_config(scenario, draw_rig_variation(rng))


def draw_speed_profile(scenario: Scenario, rng: np.random.Generator) -> SpeedProfile:
    """Speed profile of one episode (:func:`draw_speed` without the kind)."""
    return draw_speed(scenario, rng)[1]


def draw_speed(scenario: Scenario, rng: np.random.Generator) -> tuple[str, SpeedProfile]:
    """Kind and speed profile of one episode (:data:`SPEED_DRAWS` uniform draws whatever
    the kind).

    ``u[0]`` is the initial angle, ``u[1]`` the constant or mean speed, ``u[2:2+n]`` the
    levels of ``n`` steps; with several kinds in ``speed_profile`` the last draw
    ``u[63]`` picks one with equal probability (one kind: not read). So the profile of
    the drawn kind is the one the scenario with that kind alone draws from the same
    generator.
    """
    lo, hi, T = scenario.speed_min_rad_s, scenario.speed_max_rad_s, scenario.duration_s
    u = rng.random(SPEED_DRAWS)  # fixed number of draws whatever the profile
    kinds = scenario.speed_profiles
    kind = kinds[0] if len(kinds) == 1 else kinds[min(int(u[-1] * len(kinds)), len(kinds) - 1)]
    return kind, _speed_profile(scenario, kind, u, rng, lo, hi, T)


def _speed_profile(scenario: Scenario, kind: str, u: np.ndarray, rng: np.random.Generator,
                   lo: float, hi: float, T: float) -> SpeedProfile:
    phase = float(2.0 * np.pi * u[0])
    if kind == "constant":
        return ConstantSpeed(float(lo + (hi - lo) * u[1]), phase)
    if kind in ("runup", "coastdown"):
        a, b = (lo, hi) if kind == "runup" else (hi, lo)
        if a == b:
            return ConstantSpeed(float(a), phase)
        return PiecewiseLinearSpeed((0.0, T), (a, b), phase)
    if kind == "steps":
        n = scenario.speed_step_count
        levels = lo + (hi - lo) * u[2 : 2 + n]
        if n == 1 or np.all(levels == levels[0]):
            return ConstantSpeed(float(levels[0]), phase)
        tr = min(scenario.speed_step_transition_s, 0.5 * T / n)
        times, speeds = [0.0], [float(levels[0])]
        for i in range(1, n):
            b = i * T / n
            times += [b - tr / 2, b + tr / 2]
            speeds += [float(levels[i - 1]), float(levels[i])]
        tt, sp = times, speeds
        return PiecewiseLinearSpeed(tuple(tt), tuple(sp), phase)
    if kind == "fluctuating":
        mean = lo + (hi - lo) * u[1]
        if scenario.fluctuation_std_rad_s == 0:
            return ConstantSpeed(float(mean), phase)
        sub = np.random.default_rng(rng.integers(2**63))
        prof = FluctuatingSpeed.random(
            sub, float(mean), scenario.fluctuation_std_rad_s, scenario.fluctuation_bandwidth_hz
        )
        return dataclasses.replace(prof, phase_rad=phase)
    raise ValueError(f"speed_profile must be one of {SPEED_PROFILES}, got {kind!r}")


def _physics_params(scenario: Scenario, ftype: str, u: np.ndarray) -> dict[str, Any]:
    """Parameters of a physics fault (scenario module docstring) from the draws ``u[11:13]``:
    u[11] the crack angle / misalignment direction / stator-offset direction, u[12] a
    random crack position."""
    config = rig_nominal_config(scenario)
    stations = physics_fault_stations(scenario, config)
    angle = float(2 * np.pi * u[11])
    if ftype == "crack":
        L = config.length_m
        z = stations.get("crack", L * (0.2 + 0.6 * u[12]))
        return {"position_m": float(z), "angle_rad": angle}
    if ftype == "misalignment":
        return {"position_m": stations["misalignment"],
                "alpha_rad": float(scenario.misalignment_angle_rad), "psi_rad": angle,
                "stiffness_n_m": float(scenario.misalignment_stiffness_n_m),
                "eps1": float(scenario.misalignment_eps1),
                "eps2": float(scenario.misalignment_eps2)}
    off = float(scenario.rub_stator_offset_m)
    return {"position_m": stations["rub"],
            "contact_stiffness_n_m": float(scenario.rub_contact_stiffness_n_m),
            "friction_coefficient": float(scenario.rub_friction_coefficient),
            "stator_offset_x_m": off * math.cos(angle), "stator_offset_y_m": off * math.sin(angle)}


@functools.lru_cache(maxsize=64)
def _cumulative_weights(weights: tuple, n_types: int) -> np.ndarray:
    """Cumulative fault-type probabilities (equal weights when ``weights`` is empty);
    read-only, shared by the episodes of a scenario."""
    w = np.asarray(weights or [1.0] * n_types, dtype=float)
    w = np.cumsum(w / w.sum())
    w.flags.writeable = False
    return w


def draw_fault(scenario: Scenario, rng: np.random.Generator, overrides: dict) -> Fault:
    """Fault of one episode (16 uniform draws whatever the outcome).

    ``overrides`` may fix ``fault_type`` (a name or ``"none"``), ``onset_s``, ``magnitude``,
    ``ramp_s`` and ``fault_params`` (merged into the drawn parameters).
    """
    u = rng.random(16)  # fixed number of draws
    types = scenario.fault_types
    w = _cumulative_weights(tuple(scenario.fault_weights or ()), len(types))
    ftype = types[int(min(np.searchsorted(w, u[1], side="right"), len(types) - 1))]
    faulty = u[0] >= scenario.fault_free_probability
    if "fault_type" in overrides:
        ftype = check_fault_type(overrides["fault_type"], "options fault_type")
        faulty = ftype != "none"
    if not faulty:
        return Fault()
    onset = scenario.onset_min_s + (scenario.onset_max_s - scenario.onset_min_s) * u[2]
    if "onset_s" in overrides:
        onset = check_range("onset_s", overrides["onset_s"], 0.0, scenario.duration_s,
                            hi_open=True, unit="s", hi_name="duration_s")
    onset = round(onset * scenario.sample_rate_hz) / scenario.sample_rate_hz
    ramp = 0.0
    if u[3] < scenario.incipient_probability:
        ramp = scenario.ramp_min_s + (scenario.ramp_max_s - scenario.ramp_min_s) * u[4]
    if "ramp_s" in overrides:
        ramp = float(overrides["ramp_s"])
    ramp = round(ramp * scenario.sample_rate_hz) / scenario.sample_rate_hz
    base = scenario.fault_magnitudes.get(ftype, DEFAULT_MAGNITUDES[ftype])
    scale = (
        scenario.magnitude_scale_min
        + (scenario.magnitude_scale_max - scenario.magnitude_scale_min) * u[5]
    )
    magnitude = check_nonnegative("magnitude", overrides.get("magnitude", base * scale),
                                  f"({FAULT_UNITS[ftype]})")
    params: dict[str, Any] = {"unit": FAULT_UNITS[ftype], "ramp_s": ramp}
    if ftype == "disc_unbalance":
        disc = scenario.fault_disc
        if disc == "random":
            disc = "left" if u[6] < 0.5 else "right"
        params.update(disc=disc, angle_rad=math.radians(scenario.fault_angle_deg))
    elif ftype == "shaft_unbalance":
        L = rig_nominal_config(scenario).length_m
        z = scenario.fault_position_m if scenario.fault_position_m >= 0 else L * u[7]
        params.update(position_m=float(z), angle_rad=float(2 * np.pi * u[8]))
    elif ftype in SENSOR_FAULTS:
        j = scenario.fault_sensor if scenario.fault_sensor >= 0 else int(u[9] * scenario.n_sensors)
        params.update(sensor=int(min(j, scenario.n_sensors - 1)))
    elif ftype in MODEL_FAULTS:
        b = scenario.fault_bearing
        if b == "random":
            b = "active" if u[10] < 0.5 else "passive"
        params.update(bearing=b)
    elif ftype in PHYSICS_FAULTS:
        params.update(_physics_params(scenario, ftype, u))
    params.update(overrides.get("fault_params", {}))
    return Fault(ftype, float(onset), magnitude, float(ramp), params)
