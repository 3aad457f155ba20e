"""Property: the designs do not amplify round-off (issue 8, section 1).

A relative perturbation of 1e-12 (seeded, random, entry by entry) of the model matrices
and of the design recordings a detector is given must change its calibrated threshold
by less than 1e-6 relative, for every built-in detector. Before the fix the UIO
threshold moved by 1.5e-3..2.7e-3 and the MMP threshold by 7e-4..6e-3 under this
perturbation (``scipy.signal.place_poles`` resolving repeated poles by round-off, and
an ill-conditioned realisation of the UIO); the other detectors by about 1e-12. The MMP
then moved by up to 9e-2 depending on what ran before in the process (its optimum is a
face, the solver's stopping point decided); as the central point of its LMIs
(:mod:`rotorfdi_bench.detectors.mmp.central`) it moves by ~1e-11.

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
        nominal = kit.nominal_model()
        self._nominal = dataclasses.replace(
            nominal,
            A0=self._perturb(nominal.A0, 0, 0),
            Ag=self._perturb(nominal.Ag, 0, 1),
            B=self._perturb(nominal.B, 0, 2),
            C=self._perturb(nominal.C, 0, 3),
        )

    def __getattr__(self, name):
        # plain attributes (sizes, rates, ranges) come from the kit; a data or model method
        # this wrapper does not perturb must not slip through unperturbed
        if name.startswith("_"):
            raise AttributeError(name)
        value = getattr(self._kit, name)
        if callable(value):
            raise AttributeError(f"PerturbedKit does not perturb {name}(); add it")
        return value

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


@pytest.mark.slow
@pytest.mark.parametrize("rig", [3, 4])
def test_uio_with_kept_modes_insensitive_on_paper_8sensor(rig):
    """The 8-sensor UIO of paper-8sensor rigs 3 and 4 keeps a far-left pair of TA (the
    partial-placement branch, which quick's kit never takes). Before its free basis was
    made canonical, a 1e-12 perturbation moved these thresholds by 4.0e-2..4.5e-2 (rig 3)
    and 0.195..0.212 (rig 4); after, by <= 4e-10."""
    kit = DesignKit(load_suite("paper-8sensor").rig_suite(rig).build_scenario())
    det = get_detector("uio", evaluator__n_calibration=N_CALIBRATION,
                       evaluator__calibration_seed=1).fit(kit)
    assert det.design_.kept_poles.size > 0, "this rig no longer exercises the kept-mode branch"
    thr = float(det.threshold_)
    for seed in (0, 1):
        thr_p = _threshold("uio", PerturbedKit(kit, PERTURBATION, seed))
        rel = abs(thr_p / thr - 1.0)
        assert rel < TOLERANCE, f"rig {rig}: threshold {thr!r} -> {thr_p!r} (rel {rel:.3g})"


@pytest.mark.slow
def test_mmp_with_an_ill_conditioned_centre_insensitive_on_testrig_rig3():
    """testrig-4sensor rig 3: on cvxpy's conic data the MMP's barrier Hessian was
    numerically indefinite on the way to the central point (scaled condition > 1e16), so
    Newton's method needed its diagonal shift; without it the design fell back to the
    solver's optimum and a 1e-12 perturbation moved the threshold by 0.104 (6.6e-11 with
    the shift). The structured barrier (issue 14, no auxiliary variables) does not meet
    the indefinite Hessian here; the shift itself is tested in test_mmp_central."""
    kit = DesignKit(load_suite("testrig-4sensor").rig_suite(3).build_scenario())
    det = get_detector("mmp", evaluator__n_calibration=N_CALIBRATION,
                       evaluator__calibration_seed=1).fit(kit)
    assert det.design_info_["solver_status"] == "central_point"
    assert det.design_info_["central_point"]["method"] == "structured barrier"
    thr = float(det.threshold_)
    for seed in (0, 1):
        thr_p = _threshold("mmp", PerturbedKit(kit, PERTURBATION, seed))
        rel = abs(thr_p / thr - 1.0)
        assert rel < TOLERANCE, f"threshold {thr!r} -> {thr_p!r} (rel {rel:.3g})"


# ---- the building blocks of the fix (rotorfdi_bench.detectors.numerics) ----------------
def _isotropic_pair(seed: int = 3):
    """A random observable pair whose eigenvalues are all double (like the rotor at rest)."""
    from rotorfdi_bench.detectors.numerics import modal_pairs

    rng = np.random.default_rng(seed)
    w = np.array([40.0, 90.0, 150.0])
    n = 12
    A = np.zeros((n, n))
    for k, (i, j) in enumerate(modal_pairs(n)):
        om = w[k // 2]
        A[i, j], A[j, i], A[j, j] = om, -om, -0.02 * om
    C = rng.standard_normal((3, n))
    return A, C


def test_assign_observer_poles_exact_repeated_targets_and_smooth():
    from rotorfdi_bench.detectors.numerics import (
        assign_observer_poles,
        modal_pairs,
        pole_target_matrix,
    )

    A, C = _isotropic_pair()
    lam = np.linalg.eigvals(A)
    target = 10 * lam.real + 1j * lam.imag  # every target twice
    Lam = pole_target_matrix(target, A.shape[0], modal_pairs(A.shape[0]))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Lam)), np.sort_complex(target))
    placed = assign_observer_poles(A, C, Lam)
    got = np.linalg.eigvals(A - placed.K @ C)
    for z in target:
        assert np.min(np.abs(got - z)) <= 1e-9 * abs(z)
    # the documented relations: A^T X - X Lambda^T = C^T W, K^T X = W
    np.testing.assert_allclose(A.T @ placed.X - placed.X @ Lam.T, C.T @ placed.W, atol=1e-9)
    np.testing.assert_allclose(placed.K.T @ placed.X, placed.W, atol=1e-9 * np.abs(placed.W).max())
    # smooth in the data: 1e-12 on (A, C) moves K by far less than 1e-6 (place_poles: ~1)
    rng = np.random.default_rng(0)
    A2 = A * (1 + 1e-12 * rng.standard_normal(A.shape))
    C2 = C * (1 + 1e-12 * rng.standard_normal(C.shape))
    K2 = assign_observer_poles(A2, C2, Lam).K
    assert np.linalg.norm(K2 - placed.K) <= 1e-8 * np.linalg.norm(placed.K)


def test_assign_observer_poles_rejects_a_target_on_an_open_loop_pole():
    from rotorfdi_bench.detectors.numerics import assign_observer_poles, pole_target_matrix

    A, C = _isotropic_pair()
    lam = np.linalg.eigvals(A)
    with pytest.raises(ValueError, match="coincides"):
        assign_observer_poles(A, C, pole_target_matrix(lam, A.shape[0]))


def test_balanced_realization_same_response_equal_diagonal_gramians():
    import scipy.linalg as sla

    from rotorfdi_bench.detectors.lti import steady_state_gain
    from rotorfdi_bench.detectors.numerics import balanced_realization

    rng = np.random.default_rng(5)
    n = 6
    A = rng.standard_normal((n, n)) - 4 * np.eye(n)
    S = np.diag(10.0 ** np.arange(n))  # badly scaled coordinates
    A = S @ A @ np.linalg.inv(S)
    B, C = S @ rng.standard_normal((n, 2)), rng.standard_normal((3, n)) @ np.linalg.inv(S)
    Ab, Bb, Cb, T, T_inv = balanced_realization(A, B, C)
    P = sla.solve_continuous_lyapunov(Ab, -Bb @ Bb.T)
    Q = sla.solve_continuous_lyapunov(Ab.T, -Cb.T @ Cb)
    np.testing.assert_allclose(P, Q, atol=1e-9 * np.abs(P).max())
    np.testing.assert_allclose(P, np.diag(np.diag(P)), atol=1e-9 * np.abs(P).max())
    for om in (0.3, 3.0, 30.0):
        g0 = steady_state_gain(A, B, C, None, om)
        np.testing.assert_allclose(steady_state_gain(Ab, Bb, Cb, None, om), g0, rtol=1e-9)
    assert balanced_realization(np.diag([1.0, -1.0]), np.ones((2, 1)), np.ones((1, 2))) is None
