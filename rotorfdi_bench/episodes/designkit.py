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
(no information beyond "fault-free") and meta without rig parameters. The kit memoises
them (several detectors are fitted on one kit): each call returns new
:class:`~rotorfdi_bench.episodes.recording.Recording` objects (own ``meta`` and truth) over
the memo's arrays, which are read-only (``writeable=False``, like the recordings the
runner scores and the nominal model); copy an array to modify it.

Truth model of the recordings: the exact one of the varied rig by default; with
``fast_truth=True`` (what the benchmark runner uses, like its test episodes) the fast
perturbation form of :mod:`rotorfdi_bench.episodes.perturbed` where the rig family has
one - the same draws, signals equal to the exact model's to about 1e-8 of their peak
(``tests/test_perturbed.py``).
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from ..physics.rotor import RotorConfig
from ..physics.statespace import RotorStateSpace, modal_state_space
from ..utils.validation import check_bool, check_int, check_nonnegative, check_positive
from .assembly import make_design_episodes
from .recording import Recording
from .sampling import BRANCH_CALIBRATION, BRANCH_DESIGN
from .scenario import Scenario, get_scenario

__all__ = ["DesignKit"]


@functools.lru_cache(maxsize=16)
def _nominal_model(config: RotorConfig, n_modes: int) -> RotorStateSpace:
    # shared by every kit of the same rig: read-only, so no detector can alter another's
    return modal_state_space(config.build(), n_modes).make_read_only()


_ARRAYS = ("y", "speed_rad_s", "angle_rad", "u")


def _freeze(rec: Recording) -> Recording:
    """``rec`` with its arrays read-only (it goes into the memo, shared by every fit)."""
    for name in _ARRAYS:
        getattr(rec, name).flags.writeable = False
    if rec.truth is not None:
        rec.truth.fault_active.flags.writeable = False
    return rec


def _handout(rec: Recording) -> Recording:
    """What a caller gets of a memoised recording: its own Recording, GroundTruth and
    dicts, over the memo's read-only arrays (deep copies cost 1.2-1.7 ms a paper-8sensor
    recording, and a fit asks for 460)."""
    out = copy.copy(rec)
    if rec.truth is not None:
        out.truth = copy.copy(rec.truth)
        out.truth.params = copy.deepcopy(rec.truth.params)
    out.meta = copy.deepcopy(rec.meta)
    return out


class DesignKit:
    """Design-time knowledge of a scenario (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, built-in scenario name or dict
        The scenario whose design-time knowledge the kit gives (never test episodes).
    fast_truth : bool
        Truth model of the recordings (fault-free and calibration): False (default) the
        exact one, True the fast perturbation form where supported
        (:func:`~rotorfdi_bench.episodes.assembly.make_episode`); the benchmark runner
        uses True for its kits and its test episodes alike.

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
    fast_truth : bool
        As the parameter.
    """

    def __init__(self, scenario: Scenario | str | dict, fast_truth: bool = False):
        self.fast_truth = check_bool("fast_truth", fast_truth)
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
        # callers get their own Recording objects over read-only arrays, so no detector
        # can alter another's data
        self._memo: dict[tuple, Recording] = {}

    def _episodes(self, branch: int, seed: int, indices: list[int], overrides: dict):
        return self._items(branch, [(seed, i, overrides) for i in indices])

    def _items(self, branch: int, items: list[tuple[int, int, dict]]) -> list[Recording]:
        """Recordings of branch items ``(seed, index, overrides)`` (:meth:`_fill`)."""
        return [_handout(self._memo[k]) for k in self._fill(branch, items)]

    def _fill(self, branch: int, items: list[tuple[int, int, dict]]) -> list[tuple]:
        """Memo keys of branch items ``(seed, index, overrides)``; the missing ones
        simulated together (as one by one: ``make_design_episodes``)."""
        keys = [(branch, s, i, tuple(sorted(o.items()))) for s, i, o in items]
        missing = {k: it for k, it in zip(keys, items, strict=True) if k not in self._memo}
        if missing:
            recs = make_design_episodes(self.scenario, branch, list(missing.values()),
                                        fast_truth=self.fast_truth)
            for k, rec in zip(missing, recs, strict=True):
                self._memo[k] = _freeze(rec)
        return keys

    def prefetch_fault_free(self, omegas_rad_s, seeds, duration_s: float = 1.0) -> None:
        """Simulate the fault-free recordings ``fault_free_recording(omega, duration_s,
        seed)`` of every ``(omega, seed)`` pair of ``zip(omegas_rad_s, seeds)`` now, in
        batches (memoised: later calls return them; 0.4 of 1.4 s of CPU saved for the
        360 recordings of a paper-8sensor speed table, same bits)."""
        items = [self._fault_free_item(om, duration_s, s)
                 for om, s in zip(omegas_rad_s, seeds, strict=True)]
        for k in range(0, len(items), 64):  # bounded memory of one batch
            self._fill(BRANCH_DESIGN, items[k:k + 64])

    @staticmethod
    def _fault_free_item(omega_rad_s: float, duration_s: float, seed: int) -> tuple:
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
        return int(seed), int(round(omega_rad_s * 1000.0)), overrides

    def __repr__(self) -> str:
        fast = ", fast_truth=True" if self.fast_truth else ""
        return f"DesignKit(scenario={self.scenario.name!r}, n_sensors={self.n_sensors}{fast})"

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
        rec = self._items(BRANCH_DESIGN, [self._fault_free_item(omega_rad_s, duration_s, seed)])[0]
        rec.meta["design_omega_rad_s"] = float(omega_rad_s)
        return rec

    def calibration_episodes(self, n: int, seed: int = 0) -> list[Recording]:
        """``n`` fault-free episodes of the scenario (for thresholds), disjoint from test seeds."""
        check_int("n", n, 0)
        check_int("seed", seed, 0)
        return self._episodes(
            BRANCH_CALIBRATION, int(seed), list(range(int(n))), {"fault_type": "none"}
        )
