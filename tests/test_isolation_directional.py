"""uio-bank's directional decision: whitening, signatures against a time-domain
simulation, structure, the speed grid at varying speed, and fault-free-only fitting."""

import numpy as np
import pytest

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.detectors.isolation.bank import _masked
from rotorfdi_bench.detectors.isolation.subspace import force_planes
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.recording import Frame

FAST = {"evaluator__n_calibration": 4}
PROTOCOL = ("n_sensors", "sensor_names", "sample_rate_hz", "speed_range_rad_s",
            "speed_max_rad_s", "noise_std_m", "lowpass_hz",
            "nominal_model", "fault_input", "identified_model", "zero_speed_model",
            "fault_free_recording", "calibration_episodes")


class LabelFreeKit:
    """The kit's Protocol only; every recording it hands out is fault-free and has no
    label (``truth`` None), and every one is recorded."""

    def __init__(self, kit):
        self._kit = kit
        self.seen = []

    def __getattr__(self, name):
        if name not in PROTOCOL and not name.startswith("__"):
            raise AttributeError(f"not part of the design-kit Protocol: {name}")
        value = getattr(self._kit, name)
        if name in ("fault_free_recording", "calibration_episodes"):
            def handed_out(*args, **kwargs):
                out = value(*args, **kwargs)
                recs = out if isinstance(out, list) else [out]
                for rec in recs:
                    assert rec.truth is None or rec.truth.fault_type == "none"
                    self.seen.append(rec)
                stripped = [r.without_truth() for r in recs]
                return stripped if isinstance(out, list) else stripped[0]
            return handed_out
        return value


@pytest.fixture(scope="module")
def mixed():
    kit = DesignKit("isolation-mixed")
    return kit, get_detector("uio-bank", **FAST).fit(kit)


def _stacked(det, rec):
    out = []
    for keep, gen in zip(det.bank_keep_, det.bank_generators_, strict=True):
        gen.reset()
        out.append(gen.process(_masked(rec.frame(0, rec.n_samples), keep)))
    return np.hstack(out)


def test_whitening_makes_the_fault_free_calibration_residual_white(mixed):
    kit, det = mixed
    ev = det.evaluator_
    skip = int(round(ev.warmup_s * kit.sample_rate_hz))
    r = np.vstack([_stacked(det, rec)[skip:]
                   for rec in kit.calibration_episodes(ev.n_calibration,
                                                       seed=ev.calibration_seed)])
    M = r.T @ r / r.shape[0]
    d = M.shape[0]
    M_reg = M + 1e-9 * np.trace(M) / d * np.eye(d)  # the documented regularisation
    W = det.whitening_
    # to rounding: M_reg has a condition number up to ~1e9 (near-null healthy directions)
    np.testing.assert_allclose(W @ M_reg @ W.T, np.eye(d), atol=1e-6)
    np.testing.assert_allclose(W, np.tril(W), atol=0)  # L^-1 of a Cholesky factor
    # a fresh fault-free episode is white to within the sampling spread of 4 episodes
    fresh = make_episode("isolation-mixed", 7_300_000, overrides={"fault_type": "none"})
    zf = _stacked(det, fresh)[skip:] @ det.whitening_.T
    assert 0.3 < np.mean(zf**2) < 3.0


def test_process_signature_equals_a_simulated_steady_state(mixed):
    """The frequency-domain signature of a disc unbalance (gain_from_y at Omega) against
    the discrete residual generators driven by the nominal steady-state response."""
    kit, det = mixed
    model, om = kit.nominal_model(), float(det.signature_speeds_rad_s_[0])
    A, C = np.asarray(model.A(om)), np.asarray(model.C)
    force = model.point_force_input(model.rotor.config.discs[0].position_m)
    y1 = C @ np.linalg.solve(1j * om * np.eye(A.shape[0]) - A, force @ [1.0, -1.0j]) * om**2
    fs = kit.sample_rate_hz
    t = np.arange(int(0.6 * fs)) / fs
    y = np.real(np.outer(np.exp(1j * om * t), y1))
    frame = Frame(y, np.full(t.size, om), om * t, np.zeros((t.size, 2)), t)
    sim = np.hstack([gen.process(_masked(frame, keep)) for keep, gen
                     in zip(det.bank_keep_, det.bank_generators_, strict=True)])
    for gen in det.bank_generators_:
        gen.reset()
    pred = np.real(np.outer(np.exp(1j * om * t), np.concatenate(
        [gen.gain_from_y(om) @ y1[keep] for keep, gen
         in zip(det.bank_keep_, det.bank_generators_, strict=True)])))
    tail = slice(int(0.4 * fs), None)  # observer transients have decayed
    err = np.linalg.norm(sim[tail] - pred[tail]) / np.linalg.norm(pred[tail])
    assert err < 2e-2
    # and the class basis holds that signal: whitened, it lies in the left disc's plane
    z = pred[tail] @ det.whitening_.T
    j = det.isolation_classes_.index("unbalance_left_disc")
    Q = det.directional_bases_[0][j]
    assert np.sum((z @ Q) ** 2) / np.sum(z**2) > 1 - 1e-9


def test_sensor_signature_has_a_zero_own_block(mixed):
    _, det = mixed
    blocks = np.cumsum([0] + [int(k.sum()) for k in det.bank_keep_])
    Winv = np.linalg.inv(det.whitening_)
    for cls in ("sensor_2", "sensor_7"):
        B = Winv @ det.directional_bases_[0][det.isolation_classes_.index(cls)]
        h = det.bank_residual_classes_.index(cls)
        own = B[blocks[h]:blocks[h + 1]]
        assert np.linalg.norm(own) < 1e-9 * np.linalg.norm(B)
        assert B.shape[1] == 4  # 1x (two), slow part, feed-through


def test_fit_sees_fault_free_unlabelled_data_only():
    kit = DesignKit("isolation-mixed")
    wrapped = LabelFreeKit(kit)
    det = get_detector("uio-bank", **FAST).fit(wrapped)
    ref = get_detector("uio-bank", **FAST).fit(kit)
    assert wrapped.seen  # the wrapper was used for the data
    np.testing.assert_array_equal(det.whitening_, ref.whitening_)
    np.testing.assert_array_equal(det.design_info_["bank_thresholds"],
                                  ref.design_info_["bank_thresholds"])
    assert det.threshold_ == ref.threshold_


def test_bad_decision_parameters_are_named(mixed):
    kit, _ = mixed
    for params, match in [({"decision": "vote"}, "decision must be one of"),
                          ({"bank_residuals": "some"}, "bank_residuals must be one of"),
                          ({"bank_normalisation": "speed"}, "bank_normalisation must be one of"),
                          ({"directional_window_s": 0.0}, "directional_window_s must be > 0"),
                          ({"n_signature_speeds": 0}, "n_signature_speeds must be an integer")]:
        with pytest.raises(ValueError, match=match):
            get_detector("uio-bank", **FAST, **params).fit(kit)


def test_signature_table_rule_still_available(mixed):
    kit, _ = mixed
    det = get_detector("uio-bank", decision="signature_table", bank_residuals="hypotheses",
                       hypotheses=["sensor_3", "sensor_5"], **FAST).fit(kit)
    np.testing.assert_array_equal(det.signature_table_, 1 - np.eye(2))
    rec = make_episode("isolation-mixed", 7_300_001, overrides={
        "fault_type": "sensor_frozen", "onset_s": 0.3, "fault_params": {"sensor": 4}})
    res = det.score(rec.without_truth())
    late = res.classes[res.alarms & (rec.t_s >= rec.t_s[-1] - 0.1)]
    assert late.size and np.mean(late == "sensor_5") > 0.9


@pytest.mark.slow
def test_run_up_needs_no_speed_table_and_the_grid_is_accurate():
    """At varying speed the bank's evaluators use the calibration episodes only (no
    360-recording speed table per hypothesis), and the nearest-grid signature at an
    off-grid speed spans the exact one to within a small angle."""
    kit = DesignKit("isolation-runup")
    wrapped = LabelFreeKit(kit)
    det = get_detector("uio-bank", hypotheses=["unbalance_left_disc", "unbalance_right_disc",
                                               "unbalance_shaft"], **FAST).fit(wrapped)
    assert det.evaluator_.normalisation_ == "speed"  # detection keeps its table
    for ev in det.bank_evaluators_:  # the hypothesis residuals need none
        assert ev.normalisation_ == "global" and ev.speed_scale_ is None
        assert ev.n_calibration_ == 4
    grid = det.signature_speeds_rad_s_
    assert grid.size == det.n_signature_speeds and grid[0] == 250.0 and grid[-1] == 650.0
    A, C = (np.asarray(m) for m in det.bank_model_)
    model = kit.nominal_model()
    planes = force_planes(model)
    for om in 0.5 * (grid[1:] + grid[:-1]):  # the worst case: half-way between grid points
        exact = det._directional_bases(A, C, om, planes, model, det.isolation_classes_)
        j = int(np.argmin(np.abs(grid - om)))
        for Qe, Qg in zip(exact, det.directional_bases_[j], strict=True):
            cos2 = np.linalg.svd(Qe.T @ Qg, compute_uv=False) ** 2
            assert cos2.min() > 0.9, (om, cos2)
