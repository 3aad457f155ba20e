"""ResidualEvaluator as a component: nested parameters, speed normalisation, kit Protocol."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from rotorfdi_bench.detectors import BaseDetector, ResidualEvaluator, get_detector
from rotorfdi_bench.detectors import kit as kit_module
from rotorfdi_bench.detectors.evaluation import SPEED_SEED_BASE
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.recording import Recording

FS = 1000.0


# ---- a fake kit and a pass-through detector: every number below is computed by hand -----
class FakeKit:
    """Design kit whose recordings have a known per-channel RMS at each speed."""

    n_sensors = 2
    sensor_names = ("a", "b")
    sample_rate_hz = FS
    speed_max_rad_s = 300.0
    noise_std_m = 1e-7
    lowpass_hz = 0.0

    def __init__(self, lo=100.0, hi=300.0):
        self.speed_range_rad_s = (lo, hi)
        self.calls = []

    @staticmethod
    def amplitude(om):  # healthy RMS per channel as a function of speed
        return np.array([1.0 + om / 100.0, 5.0 * (om == 200.0) + 1.0])

    def _rec(self, om, n, seed):
        rng = np.random.default_rng(seed + int(om))
        # +-1 square wave: the RMS of every block is exactly the amplitude
        sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
        y = sign * self.amplitude(om)[None, :]
        return Recording(FS, y, np.full(n, float(om)), np.zeros(n), np.zeros((n, 1)), ("a", "b"))

    def fault_free_recording(self, omega_rad_s, duration_s=1.0, seed=0):
        self.calls.append(("design", float(omega_rad_s), float(duration_s), int(seed)))
        return self._rec(omega_rad_s, int(round(duration_s * FS)), seed)

    def calibration_episodes(self, n, seed=0):
        self.calls.append(("calibration", int(n), int(seed)))
        return [self._rec(250.0, 600, 10 * seed + i) for i in range(n)]

    def nominal_model(self):  # pragma: no cover - not used by the pass-through detector
        raise NotImplementedError

    fault_input = identified_model = zero_speed_model = nominal_model


class PassThrough(BaseDetector):
    """Residual = measurement: the evaluation sees the kit's data unchanged."""

    name = "pass"

    def __init__(self, evaluator=None):
        self.evaluator = evaluator

    def _design(self, kit) -> dict:
        return {}

    def _generator_reset(self) -> None:
        pass

    def _generator_process(self, frame) -> np.ndarray:
        return np.asarray(frame.y, dtype=float)


def _speed_evaluator(**kw):
    params = dict(
        window_s=0.01,
        warmup_s=0.0,
        n_calibration=3,
        normalisation="speed",
        n_speed_bins=3,
        n_speed_draws=2,
        speed_recording_s=0.3,
        speed_settle_s=0.1,
    )
    params.update(kw)
    return ResidualEvaluator(**params)


def test_speed_table_from_kit_recordings_only():
    kit = FakeKit()
    det = PassThrough(_speed_evaluator()).fit(kit)
    ev = det.evaluator_
    # bins: 3 equally spaced centres over the kit's range; 2 draws each, seeds 5000 + d
    np.testing.assert_array_equal(ev.speed_bins_rad_s_, [100.0, 200.0, 300.0])
    design = [c for c in kit.calls if c[0] == "design"]
    assert sorted(design) == sorted(
        ("design", om, 0.3, SPEED_SEED_BASE + d) for om in (100.0, 200.0, 300.0) for d in (0, 1)
    )
    assert [c for c in kit.calls if c[0] == "calibration"] == [("calibration", 3, 0)]
    # statistic = RMS per bin (square wave: the amplitude), then max over neighbours
    raw = np.array([FakeKit.amplitude(om) for om in (100.0, 200.0, 300.0)])
    smooth = np.array([raw[[0, 1]].max(0), raw.max(0), raw[[1, 2]].max(0)])
    np.testing.assert_allclose(ev.speed_scale_, smooth, rtol=1e-12)
    assert ev.normalisation_ == "speed" and det.design_info_["normalisation"] == "speed"


def test_speed_scale_interpolates_and_clamps():
    ev = PassThrough(_speed_evaluator()).fit(FakeKit()).evaluator_
    tab = ev.speed_scale_
    om = np.array([50.0, 100.0, 150.0, 250.0, 300.0, 400.0])
    got = ev.scale_at(om, om.size)
    want = np.array(
        [tab[0], tab[0], 0.5 * (tab[0] + tab[1]), 0.5 * (tab[1] + tab[2]), tab[2], tab[2]]
    )
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # the score divides each sample by the scale at its own measured speed
    r = np.ones((om.size, 2))
    ev.reset()
    ev_w1 = _speed_evaluator(window_s=0.001)
    ev_w1.fit([r], FS, [om], [(float(b), np.ones((400, 2))) for b in (100.0, 200.0, 300.0)])
    s, _ = ev_w1.process(r, om)
    np.testing.assert_allclose(s, np.sqrt(np.mean((r / ev_w1.scale_at(om, om.size)) ** 2, 1)))


def test_speed_normalised_threshold_is_calibrated_on_calibration_episodes():
    kit = FakeKit()
    det = PassThrough(_speed_evaluator()).fit(kit)
    ev = det.evaluator_
    maxima = []
    for rec in kit.calibration_episodes(3, seed=0):
        ev.reset()
        s, _ = ev.process(rec.y, rec.speed_rad_s)
        maxima.append(s.max())
    np.testing.assert_allclose(ev.calibration_maxima_, maxima, rtol=1e-12)
    # calibration episodes at 250 rad/s: channel a has RMS 3.5 against the scale 4
    # (bins 200/300 after smoothing: 4, 4), channel b 1 against 6 -> score ~ 0.63
    expect = np.sqrt(0.5 * ((3.5 / 4.0) ** 2 + (1.0 / 6.0) ** 2))
    np.testing.assert_allclose(maxima, expect, rtol=1e-12)


@pytest.mark.parametrize("lo,hi,mode", [(300.0, 300.0, "global"), (100.0, 300.0, "speed")])
def test_auto_normalisation_follows_the_kit_speed_range(lo, hi, mode):
    kit = FakeKit(lo, hi)
    det = PassThrough(_speed_evaluator(normalisation="auto")).fit(kit)
    assert det.evaluator_.normalisation_ == mode
    if mode == "global":
        assert not [c for c in kit.calls if c[0] == "design"]
        # global: the RMS of the calibration residuals (250 rad/s amplitudes)
        np.testing.assert_allclose(det.evaluator_.scale_, FakeKit.amplitude(250.0), rtol=1e-12)


def test_builtin_suites_choose_speed_where_the_speed_varies():
    from rotorfdi_bench.harness.suites import load_suite

    ev = ResidualEvaluator()
    got = {}
    for name in ("quick", "testrig-4sensor", "paper-8sensor", "runup", "mixed"):
        sc = load_suite(name).scenario
        got[name] = ev.resolve_normalisation((sc["speed_min_rad_s"], sc["speed_max_rad_s"]))
    assert got == {
        "quick": "global",
        "testrig-4sensor": "global",
        "paper-8sensor": "speed",
        "runup": "speed",
        "mixed": "speed",
    }


# ---- nested parameters (scikit-learn semantics) ---------------------------------------------
def test_nested_parameters_round_trip():
    det = get_detector("observer", force_noise=2.0, evaluator__window_s=0.02)
    params = det.get_params()
    assert params["force_noise"] == 2.0 and params["evaluator__window_s"] == 0.02
    assert params["evaluator__warmup_s"] == ResidualEvaluator().warmup_s
    assert set(det.get_params(deep=False)) == {"force_noise", "evaluator"}
    # a default (None) evaluator still exposes its parameters
    plain = get_detector("observer").get_params()
    assert plain["evaluator"] is None
    assert {k[len("evaluator__") :] for k in plain if k.startswith("evaluator__")} == set(
        ResidualEvaluator().get_params()
    )


def test_set_params_does_not_change_a_shared_evaluator():
    shared = ResidualEvaluator(window_s=0.03)
    a = get_detector("observer", evaluator=shared)
    b = get_detector("uio", evaluator=shared)
    a.set_params(evaluator__window_s=0.01)
    assert shared.window_s == 0.03 and b.get_params()["evaluator__window_s"] == 0.03
    assert a.get_params()["evaluator__window_s"] == 0.01
    with pytest.raises(ValueError, match="unknown parameter 'no_such'"):
        a.set_params(evaluator__no_such=1)
    with pytest.raises(ValueError, match="n_speed_bins"):
        a.set_params(evaluator__n_speed_bins=1)
    with pytest.raises(ValueError, match="normalisation"):
        ResidualEvaluator(normalisation="per-speed")
    with pytest.raises(ValueError, match="has no nested parameters"):
        a.set_params(force_noise__x=1)


def test_fit_leaves_the_given_evaluator_unfitted():
    ev = _speed_evaluator()
    det = PassThrough(ev).fit(FakeKit())
    assert det.evaluator_ is not ev and not hasattr(ev, "threshold_")
    assert det.evaluator is ev


# ---- the design-kit Protocol ----------------------------------------------------------------
def test_design_kit_satisfies_the_protocol():
    kit = DesignKit("quick")
    assert isinstance(kit, kit_module.DesignKit)
    proto = kit_module.DesignKit
    members = [m for m in dir(proto) if not m.startswith("_")]
    assert set(members) >= {"fault_free_recording", "calibration_episodes", "nominal_model"}
    for name in members:
        assert hasattr(kit, name), name
        if callable(getattr(proto, name)):
            want = list(inspect.signature(getattr(proto, name)).parameters)
            got = list(inspect.signature(getattr(DesignKit, name)).parameters)
            assert got == want, name
    for name in proto.__annotations__:
        assert hasattr(kit, name), name


def test_detectors_do_not_import_the_concrete_design_kit():
    import ast
    from pathlib import Path

    import rotorfdi_bench.detectors as pkg

    for path in Path(pkg.__file__).parent.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.endswith("designkit"), f"{path} imports {node.module}"


def test_runner_presimulates_the_default_speed_table_recordings():
    """The runner simulates the default evaluator's kit recordings once per suite."""
    from types import SimpleNamespace

    from rotorfdi_bench.harness.tasks import prepared_kit

    kit = FakeKit()
    source = SimpleNamespace(design_kit=lambda: kit)
    prepared_kit(source, SimpleNamespace(n_calibration_episodes=2, calibration_seed=0))
    ev = ResidualEvaluator()
    expected = {
        ("design", float(om), ev.speed_recording_s, SPEED_SEED_BASE + d)
        for om in ev.speed_bins_rad_s(kit.speed_range_rad_s)
        for d in range(ev.n_speed_draws)
    }
    assert {c for c in kit.calls if c[0] == "design"} == expected
    # a constant-speed kit needs none
    const = FakeKit(300.0, 300.0)
    prepared_kit(
        SimpleNamespace(design_kit=lambda: const),
        SimpleNamespace(n_calibration_episodes=0, calibration_seed=0),
    )
    assert not [c for c in const.calls if c[0] == "design"]
