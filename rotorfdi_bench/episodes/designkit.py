"""What a detector designer may know about a scenario's rig, without the truth.

The paper distinguishes knowledge cases: a physical model A(Omega) = A + Omega A_g
(case ii), identified models A_G(Omega_n) at a few speeds (case iii), the
non-rotating model A_G(0) with the gyroscopic effect as unknown input, and
fault-free measurements (to estimate the unknown-input distribution E). A
:class:`DesignKit` serves exactly these for a :class:`~rotorfdi_bench.episodes.scenario.Scenario`:

* the *nominal* reduced model (``nominal_modes`` modal DOF, default 8 = 16
  states) of the nominal rig -- not the episode's perturbed truth (16 modal
  DOF, a few % parameter variation), so model mismatch is part of the benchmark;
* the fault input F of a disc unbalance in that model;
* fault-free recordings of the scenario's rig at requested constant speeds,
  through the scenario's measurement chain (same initial unbalance layout,
  rig variation drawn like any episode's);
* fault-free calibration episodes (the scenario's speed profiles and noise),
  from SeedSequence branches that never coincide with a test seed.

Recordings handed out carry a fault-free :class:`~rotorfdi_bench.episodes.recording.GroundTruth`
(no information beyond "fault-free") and meta without rig parameters.
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from ..physics.rotor import RotorConfig
from ..physics.statespace import RotorStateSpace, modal_state_space
from ..utils.validation import check_int, check_nonnegative, check_positive
from .assembly import make_branch_episodes
from .recording import Recording
from .sampling import BRANCH_CALIBRATION, BRANCH_DESIGN
from .scenario import Scenario, get_scenario

__all__ = ["DesignKit"]


@functools.lru_cache(maxsize=16)
def _nominal_model(config: RotorConfig, n_modes: int) -> RotorStateSpace:
    # shared by every kit of the same rig: read-only, so no detector can alter another's
    return modal_state_space(config.build(), n_modes).make_read_only()


class DesignKit:
    """Design-time knowledge of a scenario (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, built-in scenario name or dict
        The scenario whose design-time knowledge the kit gives (never test episodes).

    Attributes
    ----------
    n_sensors : int
    sensor_names : tuple of str
    sample_rate_hz : float
    speed_range_rad_s : (float, float)
        Operating speed range of the scenario, rad/s.
    speed_max_rad_s : float
        Upper end of that range (the paper's nominal model for model matching
        is A_G(Omega_max / 2)).
    noise_std_m : float
        Displacement noise std, m.
    lowpass_hz : float
        Measurement low-pass cut-off, Hz (0: none).
    """

    def __init__(self, scenario: Scenario | str | dict):
        self.scenario = get_scenario(scenario)
        sc = self.scenario
        self.n_sensors = sc.n_sensors
        self.sample_rate_hz = float(sc.sample_rate_hz)
        self.speed_range_rad_s = (float(sc.speed_min_rad_s), float(sc.speed_max_rad_s))
        self.speed_max_rad_s = float(sc.speed_max_rad_s)
        self.noise_std_m = float(sc.noise_std_m)
        self.lowpass_hz = float(sc.lowpass_hz)
        self.sensor_names = tuple(self.nominal_model().sensor_names)
        # memo of generated recordings (several detectors are fitted on one kit);
        # callers get copies, so no detector can alter another's data
        self._memo: dict[tuple, Recording] = {}

    def _episodes(self, branch: int, seed: int, indices: list[int], overrides: dict):
        key_of = {i: (branch, seed, i, tuple(sorted(overrides.items()))) for i in indices}
        missing = [i for i in indices if key_of[i] not in self._memo]
        if missing:
            recs = make_branch_episodes(self.scenario, seed, branch, missing, overrides)
            for i, rec in zip(missing, recs, strict=True):
                self._memo[key_of[i]] = rec
        return [copy.deepcopy(self._memo[key_of[i]]) for i in indices]

    def __repr__(self) -> str:
        return f"DesignKit(scenario={self.scenario.name!r}, n_sensors={self.n_sensors})"

    # -- models -------------------------------------------------------------------------
    def nominal_model(self) -> RotorStateSpace:
        """Nominal reduced model (``nominal_modes`` modal DOF) of the nominal rig.

        The model is shared by every kit of the same rig, so its arrays are read-only
        (``writeable=False``); copy one to modify it.
        """
        sc = self.scenario
        return _nominal_model(sc.nominal_config(), sc.nominal_modes)

    def fault_input(self, disc: str | int = "left") -> np.ndarray:
        """(n, 2) input F of an added unbalance force (N, in x and y) at a nominal-model disc."""
        return self.nominal_model().disc_fault_input(disc).copy()

    def identified_model(self, omega_rad_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the nominal model at the constant speed ``omega_rad_s`` (rad/s).

        Stands for a model identified at that operating point (case iii);
        identification is taken as exact on the nominal rig.
        """
        check_nonnegative("omega_rad_s", omega_rad_s, "rad/s")
        m = self.nominal_model()
        return m.A(omega_rad_s), m.B.copy(), m.C.copy()

    def zero_speed_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the non-rotating nominal model, A = A_G(0)."""
        return self.identified_model(0.0)

    # -- data ---------------------------------------------------------------------------
    def fault_free_recording(
        self, omega_rad_s: float, duration_s: float = 1.0, seed: int = 0
    ) -> Recording:
        """Fault-free recording at the constant speed ``omega_rad_s`` (rad/s) of ``duration_s`` s.

        Same rig (initial unbalance layout), rig variation distribution and
        measurement chain as the scenario's episodes; seeds from the design
        branch (never equal to a test episode).
        """
        check_nonnegative("omega_rad_s", omega_rad_s, "rad/s")
        check_positive("duration_s", duration_s, "s")
        check_int("seed", seed, 0)
        overrides = {
            "speed_profile": "constant",
            "speed_min_rad_s": float(omega_rad_s),
            "speed_max_rad_s": float(omega_rad_s),
            "duration_s": float(duration_s),
            "fault_type": "none",
            "onset_min_s": 0.0,
            "onset_max_s": 0.0,
        }
        # the speed index keeps recordings at different speeds independent
        index = int(round(omega_rad_s * 1000.0))
        rec = self._episodes(BRANCH_DESIGN, int(seed), [index], overrides)[0]
        rec.meta["design_omega_rad_s"] = float(omega_rad_s)
        return rec

    def calibration_episodes(self, n: int, seed: int = 0) -> list[Recording]:
        """``n`` fault-free episodes of the scenario (for thresholds), disjoint from test seeds."""
        check_int("n", n, 0)
        check_int("seed", seed, 0)
        return self._episodes(
            BRANCH_CALIBRATION, int(seed), list(range(int(n))), {"fault_type": "none"}
        )
