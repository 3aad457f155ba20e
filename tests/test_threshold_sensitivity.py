"""Property: the designs do not amplify round-off (issue 8, section 1).

A relative perturbation of 1e-12 (seeded, random, entry by entry) of the model matrices
and of the design recordings a detector is given must change its calibrated threshold
by less than 1e-6 relative, for every built-in detector. Before the fix the UIO
threshold moved by 1.5e-3..2.7e-3 and the MMP threshold by 7e-4..6e-3 under this
perturbation (``scipy.signal.place_poles`` resolving repeated poles by round-off, and
an ill-conditioned realisation of the UIO); the other detectors by about 1e-12.

The perturbed kit is a :class:`~rotorfdi_bench.episodes.designkit.DesignKit` seen
through a wrapper that multiplies every entry of A_G(0), A_g, B, C, F and every
measured displacement y of the fault-free and calibration recordings by
(1 + 1e-12 z), z standard normal from a SeedSequence branch per item.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rotorfdi_bench.detectors.registry import BUILTIN_DETECTORS, get_detector
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.harness.suites import load_suite

#: relative size of the perturbation of every model entry and measured sample
PERTURBATION = 1e-12
#: largest accepted relative change of a threshold
TOLERANCE = 1e-6
#: calibration episodes per fit (the property concerns the design, not the count)
N_CALIBRATION = 4


class PerturbedKit:
    """A design kit whose model matrices and recordings are perturbed by ``rel`` relative."""

    def __init__(self, kit: DesignKit, rel: float, seed: int):
        self._kit = kit
        self.rel = float(rel)
        self._seed = int(seed)
        for name in (
            "scenario",
            "n_sensors",
            "sensor_names",
            "sample_rate_hz",
            "speed_range_rad_s",
            "max_speed_rad_s",
            "noise_std_m",
            "lowpass_hz",
        ):
            setattr(self, name, getattr(kit, name))
        nominal = kit.nominal_model()
        self._nominal = dataclasses.replace(
            nominal,
            A0=self._perturb(nominal.A0, 0, 0),
            Ag=self._perturb(nominal.Ag, 0, 1),
            B=self._perturb(nominal.B, 0, 2),
            C=self._perturb(nominal.C, 0, 3),
        )

    def _perturb(self, M, *key) -> np.ndarray:
        rng = np.random.default_rng(np.random.SeedSequence([self._seed, *key]))
        M = np.asarray(M, dtype=float)
        return M * (1.0 + self.rel * rng.standard_normal(M.shape))

    def nominal_model(self):
        return self._nominal

    def identified_model(self, omega_rad_s: float):
        m = self._nominal
        return m.A(omega_rad_s), m.B.copy(), m.C.copy()

    def zero_speed_model(self):
        return self.identified_model(0.0)

    def fault_input(self, disc="left"):
        return self._perturb(self._kit.fault_input(disc), 1, sum(map(ord, str(disc))))

    def fault_free_recording(self, omega_rad_s, duration_s=1.0, seed=0):
        rec = self._kit.fault_free_recording(omega_rad_s, duration_s=duration_s, seed=seed)
        key = (2, int(round(omega_rad_s * 1e3)), int(round(duration_s * 1e6)), int(seed))
        rec.y = self._perturb(rec.y, *key)
        return rec

    def calibration_episodes(self, n, seed=0):
        recs = self._kit.calibration_episodes(n, seed=seed)
        for i, rec in enumerate(recs):
            rec.y = self._perturb(rec.y, 3, int(seed), i)
        return recs


@pytest.fixture(scope="module")
def quick_kit():
    return DesignKit(load_suite("quick").build_scenario())


@pytest.fixture(autouse=True)
def _private_design_cache(tmp_path, monkeypatch):
    # perturbed MMP problems must not fill the user's design cache
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))


def _threshold(name: str, kit) -> float:
    det = get_detector(name, evaluator__n_calibration=N_CALIBRATION, evaluator__calibration_seed=1)
    return float(det.fit(kit).threshold_)


def test_perturbed_kit_really_differs_by_the_perturbation(quick_kit):
    """The wrapper perturbs models and data by about 1e-12, not by 0 and not by more."""
    pk = PerturbedKit(quick_kit, PERTURBATION, seed=0)
    A0, A1 = quick_kit.zero_speed_model()[0], pk.zero_speed_model()[0]
    nz = A0 != 0
    rel_a = np.abs(A1[nz] / A0[nz] - 1.0)
    r0 = quick_kit.fault_free_recording(295.31, duration_s=0.05, seed=3)
    r1 = pk.fault_free_recording(295.31, duration_s=0.05, seed=3)
    c0, c1 = quick_kit.calibration_episodes(1, seed=1)[0], pk.calibration_episodes(1, seed=1)[0]
    for rel in (rel_a, np.abs(r1.y / r0.y - 1.0), np.abs(c1.y / c0.y - 1.0)):
        assert 1e-13 < np.median(rel) < 1e-11
        assert rel.max() < 1e-10


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BUILTIN_DETECTORS))
def test_threshold_insensitive_to_1e12_perturbation(quick_kit, name):
    """Every built-in detector: |thr(perturbed) / thr - 1| < 1e-6 for two seeds."""
    thr = _threshold(name, quick_kit)
    assert np.isfinite(thr) and thr > 0
    for seed in (0, 1):
        thr_p = _threshold(name, PerturbedKit(quick_kit, PERTURBATION, seed))
        rel = abs(thr_p / thr - 1.0)
        assert rel < TOLERANCE, f"{name}: threshold {thr!r} -> {thr_p!r} (rel {rel:.3g})"
