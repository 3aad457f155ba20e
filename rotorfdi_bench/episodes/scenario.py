"""Scenario: the flat, validated description of an episode distribution.

A :class:`Scenario` is a flat, TOML-friendly description (only str, int,
float, bool, lists and one table of floats); :meth:`Scenario.from_dict`
validates it and :meth:`Scenario.to_dict` round-trips. A benchmark suite file
may hold it as a ``[scenario]`` table (optionally ``base = "NAME"`` to start
from a built-in scenario). The built-in scenarios are the ``[scenario]`` tables of
the built-in suites (:mod:`rotorfdi_bench.episodes.builtin`): ``get_scenario("quick")``
is the scenario of the ``quick`` suite.

Episodes are drawn from a scenario by :mod:`rotorfdi_bench.episodes.sampling`
(seeds and random components) and assembled and simulated by
:mod:`rotorfdi_bench.episodes.assembly` (:func:`~rotorfdi_bench.episodes.assembly.make_episode`).
The fields mean the following.

Rig, defaults in brackets
-------------------------
``rig_file`` [""]: the paper's rig (``n_sensors`` 4 or 8, :mod:`rotorfdi_bench.physics.rig`),
  or a ROSS rotor file - a name of
  :data:`~rotorfdi_bench.physics.ross_file.BUNDLED_ROSS_ROTORS` (``"ross_rotor_example"``)
  or a path to the .toml that ``ross.Rotor.save`` writes, read without ROSS
  (:func:`~rotorfdi_bench.physics.ross_file.ross_rig_config`). A ROSS rig takes
  ``n_sensors / 2`` x/y sensor planes at ``rig_sensor_planes_m`` (m), a piezo actuator pair
  of stack stiffness ``rig_actuator_stiffness_n_m`` [1e5 N/m] at
  ``rig_actuator_position_m`` [0 m], its first and last disc as the ``"left"`` and
  ``"right"`` fault stations, and its speed-dependent bearing coefficients at
  ``rig_coefficient_speed_rad_s`` [0 rad/s]. Its rig variation scales the actuator's
  stack (draw 1), all other bearings' stiffness (draw 2), the left and right disc (draws
  3, 4) and the damping (draw 5). Named ``fault_position_m`` stations are those of the
  paper's rig.

Random model, defaults in brackets
----------------------------------
Initial unbalance layout (belongs to the rig, drawn from ``rig_seed``):
  one unbalance on each disc with m e = ``unbalance_disc_g_mm`` [15 g mm] x
  U(1 - s, 1 + s), s = ``unbalance_disc_spread`` [0.3], angle U(0, 2 pi);
  plus N ~ U{0..``unbalance_shaft_max_count``} [3] shaft unbalances at axial
  positions U(0, L), m e ~ U(0, 2 ``unbalance_shaft_g_mm``) [mean 2 g mm],
  angle U(0, 2 pi). Expected total about 30 g mm on the discs and 3 g mm on
  the shaft; the paper's test-rig fault is 14.3 g mm on the left disc.
  ``left_disc_unbalance_share_max`` [1] caps the left disc's share of the total
  initial unbalance T = sum of all m e (discs and shaft, in g mm): a drawn layout
  whose left-disc m e_L exceeds that share ``c`` gets m e_L = c / (1 - c) (T - m e_L)
  (angle kept), so the left disc carries exactly ``c`` of the total; the other draws
  are unchanged. ``c = 0.25`` is the paper's Fig. 6 situation (the left-disc fault,
  relative to that disc's initial unbalance, almost invisible in the raw signals).
Rig-to-rig variation (per episode): bearing stiffnesses x (1 + e),
  e ~ N(0, ``variation_bearing_stiffness`` ^ 2) [3 %], disc masses and inertias
  x (1 + N(0, ``variation_disc_mass`` ^ 2)) [2 %], modal damping ratio
  x (1 + N(0, ``variation_damping`` ^ 2)) [5 %]; each draw clipped to 3 sigma.
  All zero gives the nominal rig in every episode.
Speed profile ``speed_profile``: a kind, or a list of kinds of which each episode draws
  one (:mod:`rotorfdi_bench.episodes.speed_fields`; the drawn kind is
  ``meta["speed_profile"]``):
  ``constant`` Omega ~ U(speed_min_rad_s, speed_max_rad_s) (equal bounds: fixed);
  ``runup`` / ``coastdown`` linear from min to max (or back) over the episode;
  ``steps`` ``speed_step_count`` levels ~ U(min, max) held for equal times,
  linear transitions of ``speed_step_transition_s``;
  ``fluctuating`` mean ~ U(min, max) plus a band-limited fluctuation of std
  ``fluctuation_std_rad_s`` within (0, ``fluctuation_bandwidth_hz``].
  The initial angle is U(0, 2 pi).
Measurement: see :mod:`rotorfdi_bench.sim.measurement` (noise 0.1 um, optional
  low-pass, 10 kHz).
Faults: with probability ``fault_free_probability`` [0.5] none; else a type
  from ``fault_types`` (weights ``fault_weights``, default equal), onset
  ~ U(onset_min_s, onset_max_s), incipient with probability
  ``incipient_probability`` (ramp ~ U(ramp_min_s, ramp_max_s)), magnitude =
  base x U(magnitude_scale_min, magnitude_scale_max) with the base from
  ``fault_magnitudes`` or :data:`rotorfdi_bench.sim.faults.DEFAULT_MAGNITUDES`.
  Parameters: ``fault_disc`` (left/right/random), ``fault_angle_deg``
  (disc fault, relative to the disc's initial unbalance; paper: 90),
  ``fault_position_m`` (shaft fault, m; < 0: U(0, L); or a name of
  :data:`FAULT_POSITIONS`, e.g. ``"left_disc"``, for that station of
  :data:`~rotorfdi_bench.physics.rig.PAPER_RIG_GEOMETRY`), ``fault_sensor`` (< 0:
  random), ``fault_bearing`` (active/passive/random).
Fault physics (``crack``, ``misalignment``, ``rub``): the fields ``crack_*``,
  ``misalignment_*``, ``rub_*`` and ``nonlinear_substeps``, documented in
  :mod:`rotorfdi_bench.episodes.physics_fields`.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..physics.rig import PAPER_RIG_GEOMETRY, SENSOR_COUNTS, SPEED_MAX_RAD_S, paper_rig_config
from ..physics.ross_file import ross_rig_config
from ..physics.rotor import RotorConfig, RotorModel
from ..physics.statespace import RotorStateSpace, full_state_space, modal_state_space
from ..sim.faults import (
    DEFAULT_MAGNITUDES,
    FAULT_TYPES,
    FAULT_UNITS,
    check_fault_type,
)
from ..sim.measurement import MeasurementChain
from ..sim.system import TruthSystem, check_sample_rate, highest_mode_hz
from ..utils.validation import (
    check_fields,
    check_nonnegative,
    check_range,
    checked_field,
    nonnegative_field,
    positive_field,
)
from .builtin import builtin_scenario_table, builtin_suite_names
from .physics_fields import validate_physics_fields
from .speed_fields import (
    SPEED_DRAWS,
    SPEED_PROFILES,
    speed_profile_kinds,
    speed_profile_value,
    validate_speed_profile,
)

__all__ = [
    "Scenario",
    "SPEED_PROFILES",
    "SPEED_DRAWS",
    "FAULT_POSITIONS",
    "get_scenario",
    "RIG_FIELDS",
    "rig_nominal_config",
    "parse_truth_model",
    "build_truth_model",
    "MAX_DURATION_S",
    "MAX_SAMPLES",
]

#: Longest episode, s (a bound against typos such as 1e9; long enough for slow run-ups).
MAX_DURATION_S = 3600.0
#: Most samples per episode (memory: 8 sensors x 8 B x 2e7 = 1.3 GB of y alone).
MAX_SAMPLES = 20_000_000

#: Names accepted by ``fault_position_m``: the axial position (m) of that rig station,
#: read from the named attribute of :data:`~rotorfdi_bench.physics.rig.PAPER_RIG_GEOMETRY`.
FAULT_POSITIONS = {"left_disc": "left_disc_position_m", "right_disc": "right_disc_position_m"}


def _named_position(name: str, field_name: str = "fault_position_m") -> float:
    if name not in FAULT_POSITIONS:
        raise ValueError(
            f"{field_name} must be a position in m or one of {sorted(FAULT_POSITIONS)}, "
            f"got {name!r}"
        )
    return float(getattr(PAPER_RIG_GEOMETRY, FAULT_POSITIONS[name]))


def _as_tuple(v) -> tuple:
    if isinstance(v, str):
        return (v,)
    return tuple(v)


@dataclass(frozen=True)
class Scenario:
    """Flat description of an episode distribution (SI units; speeds in rad/s, rates in Hz).

    See the module docstring for the meaning and defaults of every field.
    """

    name: str = "custom"
    description: str = ""
    # rig and models
    n_sensors: int = checked_field(8, choices=SENSOR_COUNTS)
    truth_model: str = "modal16"
    nominal_modes: int = checked_field(8, lo=1, hi=72, integer=True)
    rig_seed: int = checked_field(0, lo=0, integer=True)
    modal_damping_ratio: float = checked_field(0.01, lo=0.0, hi=1.0, hi_open=True)
    # rig from a ROSS rotor file ("" = the paper's rig); see the module docstring
    rig_file: str = ""
    rig_sensor_planes_m: tuple[float, ...] = ()
    rig_actuator_position_m: float = nonnegative_field("m", 0.0)
    rig_actuator_stiffness_n_m: float = positive_field("N/m", 1e5)
    rig_coefficient_speed_rad_s: float = nonnegative_field("rad/s", 0.0)
    # initial unbalance layout of the rig
    unbalance_disc_g_mm: float = nonnegative_field("g mm", 15.0)
    unbalance_disc_spread: float = checked_field(0.3, lo=0.0, hi=1.0)
    unbalance_shaft_max_count: int = checked_field(3, lo=0, hi=100, integer=True)
    unbalance_shaft_g_mm: float = nonnegative_field("g mm", 2.0)
    left_disc_unbalance_share_max: float = checked_field(1.0, lo=0.0, hi=1.0, lo_open=True)
    # rig-to-rig variation per episode (relative std)
    variation_bearing_stiffness: float = checked_field(0.03, lo=0.0, hi=0.3)
    variation_disc_mass: float = checked_field(0.02, lo=0.0, hi=0.3)
    variation_damping: float = checked_field(0.05, lo=0.0, hi=0.3)
    # episode
    duration_s: float = checked_field(2.0, lo=0.0, hi=MAX_DURATION_S, lo_open=True, unit="s")
    sample_rate_hz: float = positive_field("Hz", 10_000.0)
    # speed
    speed_profile: str | tuple[str, ...] = "constant"  # a kind or kinds: speed_fields
    speed_min_rad_s: float = nonnegative_field("rad/s", 100.0)
    speed_max_rad_s: float = checked_field(900.0, lo_field="speed_min_rad_s", unit="rad/s")
    speed_step_count: int = checked_field(3, lo=1, hi=SPEED_DRAWS - 2, integer=True)
    speed_step_transition_s: float = positive_field("s", 0.1)
    fluctuation_std_rad_s: float = nonnegative_field("rad/s", 5.0)
    fluctuation_bandwidth_hz: float = positive_field("Hz", 2.0)
    # measurement chain
    noise_std_m: float = nonnegative_field("m", 1e-7)
    lowpass_hz: float = 0.0  # [0, Nyquist): checked in validate()
    lowpass_order: int = checked_field(2, lo=1, hi=8, integer=True)
    tach_speed_noise_std_rad_s: float = nonnegative_field("rad/s", 0.0)
    tach_angle_noise_std_rad: float = nonnegative_field("rad", 0.0)
    # faults
    fault_types: tuple[str, ...] = ("disc_unbalance",)
    fault_weights: tuple[float, ...] = ()
    fault_free_probability: float = checked_field(0.5, lo=0.0, hi=1.0)
    onset_min_s: float = nonnegative_field("s", 0.5)
    onset_max_s: float = checked_field(1.5, lo_field="onset_min_s", unit="s")
    incipient_probability: float = checked_field(0.0, lo=0.0, hi=1.0)
    ramp_min_s: float = nonnegative_field("s", 0.2)
    ramp_max_s: float = checked_field(0.5, lo_field="ramp_min_s", unit="s")
    magnitude_scale_min: float = checked_field(1.0, lo=0.0)
    magnitude_scale_max: float = checked_field(1.0, lo_field="magnitude_scale_min")
    fault_magnitudes: dict = field(default_factory=dict)
    fault_disc: str = checked_field("left", choices=("left", "right", "random"))
    fault_angle_deg: float = checked_field(90.0, unit="deg")
    fault_position_m: float = checked_field(-1.0, hi=PAPER_RIG_GEOMETRY.shaft_length_m, unit="m",
                                            hi_name="shaft length")
    fault_sensor: int = -1  # <= n_sensors - 1: checked in validate()
    fault_bearing: str = checked_field("passive", choices=("active", "passive", "random"))
    # fault physics (crack, misalignment, rub); see the module docstring
    crack_position_m: float = checked_field(-1.0, hi=PAPER_RIG_GEOMETRY.shaft_length_m,
                                            unit="m", hi_name="shaft length")
    misalignment_position_m: float = checked_field(-1.0, hi=PAPER_RIG_GEOMETRY.shaft_length_m,
                                                   unit="m", hi_name="shaft length")
    misalignment_angle_rad: float = checked_field(0.0, lo=0.0, hi=0.1, unit="rad")
    misalignment_stiffness_n_m: float = positive_field("N/m", 1e5)
    misalignment_eps1: float = checked_field(0.1, lo=0.0, hi=1.0)
    misalignment_eps2: float = checked_field(0.3, lo=0.0, hi=1.0)
    rub_position_m: float = checked_field(-1.0, hi=PAPER_RIG_GEOMETRY.shaft_length_m,
                                          unit="m", hi_name="shaft length")
    rub_stator_offset_m: float = checked_field(0.0, lo=0.0, hi=1e-2, unit="m")
    rub_contact_stiffness_n_m: float = checked_field(1e6, lo=0.0, hi=1e9, lo_open=True,
                                                     unit="N/m")
    rub_friction_coefficient: float = checked_field(0.1, lo=0.0, hi=1.0)
    nonlinear_substeps: int = checked_field(2, lo=1, hi=64, integer=True)
    # numerics
    grid_step_rad_s: float = positive_field("rad/s", 1.0)
    bearing_ramp_stages: int = checked_field(20, lo=1, integer=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_profile", speed_profile_value(self.speed_profile))
        object.__setattr__(self, "fault_types", _as_tuple(self.fault_types))
        object.__setattr__(self, "fault_weights", tuple(float(w) for w in self.fault_weights))
        object.__setattr__(self, "rig_sensor_planes_m",
                           tuple(float(z) for z in self.rig_sensor_planes_m))
        object.__setattr__(
            self,
            "fault_magnitudes",
            {str(k): float(v) for k, v in dict(self.fault_magnitudes).items()},
        )
        for name in ("fault_position_m", "crack_position_m", "rub_position_m"):
            if isinstance(getattr(self, name), str):
                object.__setattr__(self, name, _named_position(getattr(self, name), name))
        self.validate()

    # -- validation ---------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError naming the first bad parameter, its value and its allowed range.

        First the range of every field declared with it (in field order), then the checks
        that involve several fields or derived values.
        """
        check_fields(self, prefix="")
        validate_speed_profile(self.speed_profile, self.speed_step_count)
        parse_truth_model(self.truth_model)
        # the rig model is validated up to SPEED_MAX_RAD_S (its own check after the
        # ordering one, so that a too-low maximum keeps the ordering message)
        check_range("speed_max_rad_s", self.speed_max_rad_s, hi=SPEED_MAX_RAD_S, unit="rad/s")
        check_range("lowpass_hz", self.lowpass_hz, 0.0, 0.5 * self.sample_rate_hz, hi_open=True,
                    unit="Hz", hi_name="Nyquist sample_rate_hz/2")
        check_range("fault_sensor", self.fault_sensor, hi=self.n_sensors - 1, integer=True)
        if self.rig_file and 2 * len(self.rig_sensor_planes_m) != self.n_sensors:
            raise ValueError(f"rig_sensor_planes_m must list n_sensors/2 = {self.n_sensors // 2}"
                             f" x/y sensor planes (m) for a rig_file, got "
                             f"{self.rig_sensor_planes_m}")
        self._validate_fault_draw()
        self._validate_fault_parameters()
        if not 1 <= self.n_samples <= MAX_SAMPLES:
            raise ValueError(f"duration_s * sample_rate_hz must give 1 to {MAX_SAMPLES} samples "
                             f"per episode, got {self.n_samples}")
        check_sample_rate(
            self.sample_rate_hz,
            _highest_mode_hz(rig_nominal_config(self, with_damping=False), self.truth_model,
                             self.speed_max_rad_s),
        )

    def _validate_fault_draw(self) -> None:
        if not self.fault_types:
            raise ValueError(f"fault_types must list at least one of {FAULT_TYPES}")
        for ft in self.fault_types:
            check_fault_type(ft, "fault_types entry", allow_none=False)
        if self.fault_weights:
            if len(self.fault_weights) != len(self.fault_types):
                raise ValueError(
                    f"fault_weights must have one weight per fault type "
                    f"({len(self.fault_types)}), got {len(self.fault_weights)}"
                )
            if (not all(np.isfinite(self.fault_weights)) or any(w < 0 for w in self.fault_weights)
                    or sum(self.fault_weights) <= 0):
                raise ValueError(
                    f"fault_weights must be >= 0 with a positive sum, got {self.fault_weights}"
                )
        if self.onset_max_s >= self.duration_s and self.fault_free_probability < 1.0:
            raise ValueError(
                f"onset_max_s must lie before the horizon duration_s={self.duration_s} s, "
                f"got {self.onset_max_s!r}"
            )

    def _validate_fault_parameters(self) -> None:
        for k, v in self.fault_magnitudes.items():
            check_fault_type(k, "fault_magnitudes key", allow_none=False)
            check_nonnegative(f"fault_magnitudes[{k!r}]", v, f"({FAULT_UNITS[k]})")
        validate_physics_fields(self, rig_nominal_config(self))
        if "bearing_stiffness" in self.fault_types:
            base = self.fault_magnitudes.get(
                "bearing_stiffness", DEFAULT_MAGNITUDES["bearing_stiffness"]
            )
            if base * self.magnitude_scale_max >= 1.0:
                raise ValueError(
                    "bearing_stiffness magnitude (relative loss) times magnitude_scale_max "
                    f"must stay below 1, got {base * self.magnitude_scale_max!r}"
                )

    # -- conversion ---------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Scenario":
        """Build from a flat dict (e.g. a TOML ``[scenario]`` table).

        ``base = "NAME"`` starts from the built-in scenario NAME; other keys
        override its fields. Unknown keys raise ValueError.
        """
        merged = _merge_base(data)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(merged) - names)
        if unknown:
            raise ValueError(f"unknown scenario parameter(s) {unknown}; allowed: {sorted(names)}")
        return cls(**merged)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, no None) that :meth:`from_dict` turns back into an equal Scenario."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, dict):
                v = dict(v)
            out[f.name] = v
        return out

    def replace(self, **changes) -> "Scenario":
        return dataclasses.replace(self, **changes)

    # -- derived ------------------------------------------------------------------------
    @property
    def speed_profiles(self) -> tuple[str, ...]:
        """The speed-profile kinds an episode draws from (one: ``(speed_profile,)``)."""
        return speed_profile_kinds(self.speed_profile)

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s * self.sample_rate_hz))

    @functools.cached_property
    def measurement_chain(self) -> MeasurementChain:
        """Built and checked once per (frozen) Scenario, not a field: equality, hashing,
        :meth:`to_dict`, copies and pickles (:meth:`__getstate__`) are the fields'."""
        return MeasurementChain(self.noise_std_m, self.lowpass_hz, self.lowpass_order,
                                self.tach_speed_noise_std_rad_s, self.tach_angle_noise_std_rad)

    def __getstate__(self) -> dict:  # the fields only, not the memoised chain
        return {k: v for k, v in self.__dict__.items() if k != "measurement_chain"}

    def nominal_config(self) -> RotorConfig:
        """RotorConfig of the nominal (unperturbed) rig."""
        return rig_nominal_config(self)


#: Scenario fields that define the nominal rig (read by :func:`rig_nominal_config`).
RIG_FIELDS = ("n_sensors", "modal_damping_ratio", "rig_file", "rig_sensor_planes_m",
              "rig_actuator_position_m", "rig_actuator_stiffness_n_m",
              "rig_coefficient_speed_rad_s")


def rig_nominal_config(scenario, modal_damping_ratio: float | None = None,
                       with_damping: bool = True) -> RotorConfig:
    """Nominal rig of a scenario (or of any object with the :data:`RIG_FIELDS`); cached.

    The paper's rig (``rig_file = ""``), or a ROSS rotor file
    (:func:`~rotorfdi_bench.physics.ross_file.ross_rig_config`) with the scenario's sensor
    planes and actuator. ``modal_damping_ratio`` overrides the scenario's;
    ``with_damping=False`` gives the rig with the default 1 % (the sample-rate check).
    """
    key = tuple(getattr(scenario, name) for name in RIG_FIELDS)
    zeta = None if modal_damping_ratio is None else float(modal_damping_ratio)
    return _rig_nominal_config(key, zeta, bool(with_damping))


@functools.lru_cache(maxsize=64)
def _rig_nominal_config(key: tuple, zeta: float | None, with_damping: bool) -> RotorConfig:
    sc = dict(zip(RIG_FIELDS, key, strict=True))
    zeta = sc["modal_damping_ratio"] if zeta is None else zeta
    if not sc["rig_file"]:
        if not with_damping:
            return paper_rig_config(sc["n_sensors"])
        return paper_rig_config(sc["n_sensors"], modal_damping_ratio=zeta)
    return ross_rig_config(sc["rig_file"], tuple(sc["rig_sensor_planes_m"]),
                           sc["rig_actuator_position_m"], sc["rig_actuator_stiffness_n_m"],
                           sc["rig_coefficient_speed_rad_s"], float(zeta) if with_damping else 0.01)


def _merge_base(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` on top of the built-in scenario its ``base`` names (and that one's base...)."""
    layers = [dict(data)]
    base = layers[0].pop("base", None)
    seen: list[str] = []
    while base is not None:
        if base in seen:
            raise ValueError(f"base {base!r} refers back to itself (chain {seen + [base]})")
        seen.append(base)
        try:
            table = builtin_scenario_table(base)
        except ValueError:
            raise ValueError(f"base must be one of {builtin_suite_names()}, got {base!r}") from None
        base = table.pop("base", None)
        layers.append(table)
    merged: dict[str, Any] = {}
    for layer in reversed(layers):
        merged.update(layer)
    return merged


def get_scenario(name_or_dict: str | dict | Scenario) -> Scenario:
    """Scenario from a built-in name, a dict (see :meth:`Scenario.from_dict`) or a Scenario.

    A built-in name is that of a built-in suite; its scenario is the suite's ``[scenario]``
    table (:mod:`rotorfdi_bench.episodes.builtin`).

    Parameters
    ----------
    name_or_dict : str, dict or Scenario
        A built-in scenario name, a scenario table, or a Scenario (returned as is).

    Returns
    -------
    Scenario
        The validated scenario.
    """
    if isinstance(name_or_dict, Scenario):
        return name_or_dict
    if isinstance(name_or_dict, dict):
        return Scenario.from_dict(name_or_dict)
    return Scenario.from_dict(builtin_scenario_table(name_or_dict))


# ----------------------------------------------------------------------------------------
# truth model name and the sample-rate check
# ----------------------------------------------------------------------------------------
def parse_truth_model(spec: str) -> int | None:
    """``"full"`` -> None, ``"modal<k>"`` -> k (number of modal DOF, k >= 1)."""
    if spec == "full":
        return None
    if isinstance(spec, str) and spec.startswith("modal") and spec[5:].isdigit() and (
            int(spec[5:]) >= 1):
        return int(spec[5:])
    raise ValueError(f"truth_model must be 'full' or 'modal<k>' (e.g. 'modal16'), got {spec!r}")


def build_truth_model(rotor: RotorModel, truth_model: str) -> RotorStateSpace:
    """State space of ``rotor`` in the form named by ``truth_model`` (uncached; see
    :func:`rotorfdi_bench.episodes.assembly.truth_state_space` for the cached per-config one)."""
    k = parse_truth_model(truth_model)
    if k is None:
        return full_state_space(rotor)
    if k > rotor.n_dof:
        raise ValueError(f"truth_model 'modal{k}' needs k <= {rotor.n_dof}")
    return modal_state_space(rotor, k)


@functools.lru_cache(maxsize=8)
def _nominal_truth_system(config: RotorConfig, truth_model: str) -> TruthSystem:
    """Nominal truth system, built once for the validations of every speed (kit: 120)."""
    ss = build_truth_model(config.build(), truth_model).make_read_only()
    return TruthSystem(ss.A0, ss.Ag, ss.B, ss.C, np.zeros((ss.n_states, 2)))


@functools.lru_cache(maxsize=512)
def _highest_mode_hz(config: RotorConfig, truth_model: str, speed_max_rad_s: float) -> float:
    """Highest eigenfrequency (Hz) of the nominal rig's truth model over [0, speed_max_rad_s]
    plus 5 % for rig variation (stiffer bearings, lighter discs raise the modes)."""
    sysm = _nominal_truth_system(config, truth_model)
    return 1.05 * max(highest_mode_hz(sysm, 0.0), highest_mode_hz(sysm, speed_max_rad_s))

