"""Detector contract: scikit-learn style, streaming == batch, registry, evaluation, env policy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from rotorfdi_bench.detectors import (
    BUILTIN_DETECTORS,
    ResidualEvaluator,
    calibrate_threshold,
    get_detector,
)
from rotorfdi_bench.detectors import registry as registry_module
from rotorfdi_bench.detectors.policy import DetectorPolicy
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit
from rotorfdi_bench.episodes.scenario import get_scenario

NAMES = sorted(BUILTIN_DETECTORS)
FAST = {
    "uio": {},
    "observer": {},
    "signal": {"n_reference_speeds": 8},
    "oracle": {"speed_step_rad_s": 4.0, "gain_grid_points": 4},
    "mmp": {},
    "riccati": {},
}


@pytest.fixture(scope="module")
def kit():
    return DesignKit("quick")


@pytest.fixture(scope="module")
def fitted(kit, mmp_cache_dir):
    cache = mmp_cache_dir  # the session's shared design cache (conftest.py)
    out = {}
    for name in NAMES:
        params = dict(FAST[name], evaluator__n_calibration=3)
        if name == "mmp":
            params["cache_dir"] = str(cache)
        out[name] = get_detector(name, **params).fit(kit)
    return out


@pytest.fixture(scope="module")
def episodes():
    sc = get_scenario("quick")
    faulty = make_episode(sc, 11, {"fault_type": "disc_unbalance", "onset_s": 0.2})
    healthy = make_episode(sc, 12, {"fault_type": "none"})
    return faulty, healthy


@pytest.mark.parametrize("name", NAMES)
def test_init_stores_parameters_only(name):
    det = get_detector(name, **FAST[name])
    assert not [a for a in vars(det) if a.endswith("_")]
    params = det.get_params(deep=False)
    assert params == {k: getattr(det, k) for k in params}
    for k, v in FAST[name].items():
        assert params[k] == v
    clone = type(det)(**params)
    assert clone.get_params() == det.get_params()
    det.set_params(evaluator__window_s=0.02)
    assert det.get_params()["evaluator__window_s"] == 0.02
    with pytest.raises(ValueError, match="unknown parameter"):
        det.set_params(no_such_thing=1)
    with pytest.raises(RuntimeError, match="not fitted"):
        det.reset()


def _private_state_missing_after_reset(det) -> list:
    """The private attributes (``_name``) of ``det`` and of its evaluator that ``reset()``
    does not create again once deleted, and any public attribute that is neither a
    parameter nor learned state (``name_``)."""
    import copy

    params = set(det.get_params(deep=False))
    others = [a for a in vars(det) if a not in params]
    bad = [a for a in others if not (a.endswith("_") or a.startswith("_"))]
    streaming = [a for a in others if a.startswith("_") and not a.endswith("_")]
    ev = getattr(det, "evaluator_", None)
    ev_private = [] if ev is None else [a for a in vars(ev)
                                        if a.startswith("_") and not a.endswith("_")]
    fresh = copy.deepcopy(det)
    for a in streaming:
        delattr(fresh, a)
    for a in ev_private:
        delattr(fresh.evaluator_, a)
    fresh.reset()
    bad += [a for a in streaming if not hasattr(fresh, a)]
    bad += [f"evaluator_.{a}" for a in ev_private if not hasattr(fresh.evaluator_, a)]
    return bad


@pytest.mark.parametrize("name", NAMES)
def test_learned_state_ends_in_underscore(name, fitted, episodes):
    """After fit and scoring, every attribute is a parameter, learned state (``name_``) or
    private state (``_name``: per-episode streaming state, or caches kept from episode to
    episode) that ``reset()`` creates again, for the detector and its evaluator (so nothing
    fit learns hides under a private name, and a fresh copy behaves like a used one)."""
    import copy

    det = copy.deepcopy(fitted[name])
    for ep in episodes:  # caches made on first use appear with scoring
        det.score(ep.without_truth())
    assert _private_state_missing_after_reset(det) == []


@pytest.fixture(scope="module")
def speed_kit():
    """A kit over a speed range (paper-8sensor): speed-dependent scales and tables, whose
    constant-speed rows are cached when scoring."""
    return DesignKit("paper-8sensor")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["oracle", "signal", "uio"])
def test_private_state_rebuilt_by_reset_over_a_speed_range(name, speed_kit):
    """The same rule where the fit has several speeds: the oracle's residual scales, the
    signal detector's reference tables and the evaluator's speed normalisation (``auto``
    on this kit) keep the
    row of a constant speed (``interp_row_cached``); reset() must create those too."""
    det = get_detector(name, **dict(FAST[name], evaluator__n_calibration=2)).fit(speed_kit)
    sc = get_scenario("paper-8sensor")
    for seed in (21, 22):  # constant-speed episodes: the cached rows
        det.score(make_episode(sc, seed, {"fault_type": "none"}).without_truth())
    assert _private_state_missing_after_reset(det) == []


@pytest.mark.parametrize("name", NAMES)
def test_score_equals_streaming(name, fitted, episodes):
    det = fitted[name]
    faulty = episodes[0].without_truth()
    res = det.score(faulty)
    assert res.scores.shape == res.alarms.shape == (faulty.n_samples,)
    assert res.residuals.shape[0] == faulty.n_samples
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, faulty.n_samples), size=25, replace=False))
    bounds = [0, *cuts.tolist(), faulty.n_samples]
    det.reset()
    scores, alarms = [], []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        s, al, _ = det.update_block(faulty.frame(a, b))
        scores.append(s)
        alarms.append(al)
    # linear generators are evaluated by block lifting: equal to rounding (1e-12 of the
    # episode's score scale), not bit for bit
    scale = np.abs(res.scores).max()
    np.testing.assert_allclose(np.concatenate(scores), res.scores, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_array_equal(np.concatenate(alarms), res.alarms)
    # update(): (largest score, any alarm) per frame
    det.reset()
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        s, al = det.update(faulty.frame(a, b))
        assert s == pytest.approx(res.scores[a:b].max(), rel=1e-12, abs=1e-12 * scale)
        assert al == bool(res.alarms[a:b].any())
    if res.alarms.any():
        assert res.first_alarm_s == np.flatnonzero(res.alarms)[0] / faulty.sample_rate_hz
    else:
        assert np.isnan(res.first_alarm_s)


@pytest.mark.parametrize("name", NAMES)
def test_decision_function_and_predict_are_the_scores_and_alarms(name, fitted, episodes):
    """scikit-learn style aliases: scores and alarms of ``score``, labels never needed."""
    det = fitted[name]
    faulty = episodes[0]  # with truth: the aliases strip it before scoring
    res = det.score(faulty.without_truth())
    scores = det.decision_function(faulty)
    alarms = det.predict(faulty)
    assert scores.shape == alarms.shape == (faulty.n_samples,)
    assert alarms.dtype == bool
    np.testing.assert_array_equal(scores, res.scores)
    np.testing.assert_array_equal(alarms, res.alarms)
    # alarm rule from its definition: score above the threshold, after the warm-up
    after_warmup = np.arange(faulty.n_samples) >= det.evaluator_.warmup_n_
    np.testing.assert_array_equal(alarms, (scores > det.threshold_) & after_warmup)
    with pytest.raises(RuntimeError, match="not fitted"):
        get_detector(name, **FAST[name]).predict(faulty)


@pytest.mark.parametrize("name", NAMES)
def test_threshold_comes_from_calibration_episodes_only(name, fitted, kit):
    det = fitted[name]
    info = det.design_info_
    episodes = kit.calibration_episodes(3, seed=0)
    warm = int(round(det.evaluator_.warmup_s * kit.sample_rate_hz))
    maxima = [det.score(ep).scores[warm:].max() for ep in episodes]
    np.testing.assert_allclose(maxima, info["calibration_episode_max_scores"], rtol=1e-12)
    thr, _ = calibrate_threshold(maxima, det.evaluator_.target_false_alarm)
    assert det.threshold_ == pytest.approx(thr, rel=1e-12)
    for ep in episodes:  # the calibration episodes themselves never alarm
        assert not det.score(ep).alarms.any()


def test_fit_is_deterministic(kit, fitted):
    a = fitted["uio"]
    b = get_detector("uio", evaluator__n_calibration=3).fit(kit)
    np.testing.assert_array_equal(a.E_, b.E_)
    assert a.threshold_ == b.threshold_


@pytest.mark.parametrize("name,min_ratio", [("uio", 1.1), ("observer", 1.1), ("oracle", 2.0)])
def test_fault_raises_the_residual(name, min_ratio, fitted):
    """Same seed (speed, noise, rig variation) with and without the disc fault: the residual
    RMS after the onset grows; the oracle (exact gyroscopics + modelled forcing) most.

    The quick kit runs at the first critical speed (47 Hz), where the healthy residual is
    dominated by the episode's rig variation (model mismatch): the oracle's ratio is about
    2.9 there (above 5 away from the resonance)."""
    sc = get_scenario("quick")
    faulty = make_episode(sc, 11, {"fault_type": "disc_unbalance", "onset_s": 0.2})
    healthy = make_episode(sc, 11, {"fault_type": "none"})
    det = fitted[name]
    rf = det.score(faulty.without_truth()).residuals[3000:]
    rh = det.score(healthy.without_truth()).residuals[3000:]
    ratio = np.sqrt(np.mean(rf**2) / np.mean(rh**2))
    assert ratio > min_ratio


def test_sample_rate_mismatch_is_rejected(fitted, episodes):
    import dataclasses

    rec = dataclasses.replace(episodes[1].without_truth(), sample_rate_hz=5000.0)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        fitted["observer"].score(rec)


def test_get_detector_resolution(monkeypatch):
    det = get_detector("rotorfdi_bench.detectors.observer:ObserverDetector", force_noise=2.0)
    assert type(det).__name__ == "ObserverDetector" and det.force_noise == 2.0
    with pytest.raises(ValueError, match="unknown detector"):
        get_detector("no-such-detector")
    with pytest.raises(ValueError, match="cannot import"):
        get_detector("no_such_module_xyz:Thing")
    with pytest.raises(ValueError, match="bad parameters"):
        get_detector("uio", no_such_param=1)

    class FakeEntryPoint:
        name = "plugin"

        @staticmethod
        def load():
            from rotorfdi_bench.detectors.signal import SignalDetector

            return SignalDetector

    monkeypatch.setattr(registry_module, "_entry_points", lambda: {"plugin": FakeEntryPoint()})
    assert type(get_detector("plugin")).__name__ == "SignalDetector"
    assert "plugin" in registry_module.available_detectors()


def test_entry_point_group_is_queried(monkeypatch):
    import importlib.metadata as md

    seen = {}

    def fake_entry_points(group=None):
        seen["group"] = group
        return []

    monkeypatch.setattr(md, "entry_points", fake_entry_points)
    assert registry_module._entry_points() == {}
    assert seen["group"] == "rotorfdi_bench.detectors"


# ---- evaluation -------------------------------------------------------------------------
def test_windowed_rms_against_direct_computation():
    ev = ResidualEvaluator(window_s=0.01, warmup_s=0.0)
    rng = np.random.default_rng(1)
    calib = [rng.standard_normal((500, 3)) * [1.0, 2.0, 3.0] for _ in range(4)]
    ev.fit(calib, 1000.0)
    np.testing.assert_allclose(ev.scale_, np.sqrt(np.mean(np.vstack(calib) ** 2, 0)))
    r = rng.standard_normal((300, 3))
    ev.reset()
    s, _ = ev.process(r)
    q = np.mean((r / ev.scale_) ** 2, axis=1)
    direct = np.array([np.sqrt(np.sum(q[max(0, k - 9) : k + 1]) / 10) for k in range(300)])
    np.testing.assert_allclose(s, direct, rtol=1e-12)


def test_cusum_against_naive_recursion():
    ev = ResidualEvaluator(window_s=0.005, warmup_s=0.0, method="cusum", cusum_drift=0.2)
    rng = np.random.default_rng(2)
    ev.fit([rng.standard_normal((400, 2)) for _ in range(3)], 1000.0)
    r = rng.standard_normal((200, 2)) * np.linspace(1, 3, 200)[:, None]
    rms_ev = ResidualEvaluator(window_s=0.005, warmup_s=0.0)
    rms_ev.scale_, rms_ev.threshold_ = ev.scale_, np.inf
    rms_ev._setup(1000.0)
    rms_ev.reset()
    rms, _ = rms_ev.process(r)
    g, ref = 0.0, []
    for x in rms:
        g = max(0.0, g + x - 1.2)
        ref.append(g)
    ev.reset()
    s, _ = ev.process(r)
    np.testing.assert_allclose(s, ref, rtol=1e-12, atol=1e-15)


def test_warmup_suppresses_alarms():
    ev = ResidualEvaluator(window_s=0.001, warmup_s=0.1)
    ev.fit([np.ones((200, 1)) * 1e-3] * 2, 1000.0)
    ev.threshold_ = 0.5
    ev.reset()
    _, a = ev.process(np.ones((300, 1)))
    assert not a[:100].any() and a[100:].all()


def test_calibrate_threshold_methods():
    rng = np.random.default_rng(3)
    m = rng.gumbel(5.0, 0.5, size=20)
    thr, method = calibrate_threshold(m, 0.01)
    beta = np.std(m, ddof=1) * np.sqrt(6) / np.pi
    mu = np.mean(m) - np.euler_gamma * beta
    assert method == "gumbel"
    assert thr == pytest.approx(max(stats.gumbel_r.ppf(0.99, loc=mu, scale=beta), m.max()))
    big = rng.gumbel(5.0, 0.5, size=400)
    thr2, method2 = calibrate_threshold(big, 0.01)
    assert method2 == "empirical" and np.mean(big > thr2) <= 0.01
    with pytest.raises(ValueError, match="target_false_alarm"):
        calibrate_threshold(m, 1.5)
    with pytest.raises(ValueError, match="window_s"):
        ResidualEvaluator(window_s=0)


# ---- Gymnasium adapter ----------------------------------------------------------------
def test_policy_in_env_gives_the_same_alarm(fitted, episodes):
    gymnasium = pytest.importorskip("gymnasium")
    import rotorfdi_bench  # noqa: F401  (registers the env)

    det = fitted["uio"]
    env = gymnasium.make(
        "rotorfdi_bench:RotorFDI-v0",
        scenario="quick",
        include_angle=True,
        terminate_on_alarm=False,
        frame_s=0.01,
    )
    seed = 11
    rec = make_episode("quick", seed)
    res = det.score(rec.without_truth())
    policy = DetectorPolicy(det, include_angle=True)
    obs, info = env.reset(seed=seed)
    policy.reset()
    frame = env.unwrapped._cfg.frame_samples if hasattr(env.unwrapped, "_cfg") else obs.shape[0]
    actions = []
    terminated = truncated = False
    while not (terminated or truncated):
        a = policy(obs)
        actions.append(a)
        obs, _, terminated, truncated, info = env.step(a)
    n_frames = len(actions)
    expected = [bool(res.alarms[i * frame : (i + 1) * frame].any()) for i in range(n_frames)]
    assert [bool(a) for a in actions] == expected
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_fitted_detector_pickles(name, fitted, episodes):
    """The runner ships fitted detectors to worker processes with plain pickle."""
    import pickle

    det = fitted[name]
    clone = pickle.loads(pickle.dumps(det))
    rec = episodes[0].without_truth()
    a, b = det.score(rec), clone.score(rec)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.alarms, b.alarms)


# ---- no label leaks: exactly what a detector sees -----------------------------------------
#: Attributes of the recording a detector scores, and its meta keys (none: the provenance,
#: scenario name + episode seed, would let a detector rebuild the episode and its label).
DETECTOR_VISIBLE_FIELDS = {
    "sample_rate_hz",
    "y",
    "speed_rad_s",
    "angle_rad",
    "u",
    "sensor_names",
    "truth",
    "meta",
}
DETECTOR_VISIBLE_META_KEYS: set = set()
FRAME_FIELDS = {"y", "speed_rad_s", "angle_rad", "u", "t_s"}


class SpyDetector:
    """Records what the runner hands to ``score`` (class attribute: in-process runs only)."""

    seen: list = []

    def get_params(self, deep=True):
        return {}

    def fit(self, kit):
        self.threshold_ = 1.0
        self.design_info_ = {}
        return self

    def score(self, rec):
        SpyDetector.seen.append((set(vars(rec)), set(rec.meta), rec.truth))
        n = rec.n_samples
        return _SpyResult(np.zeros(n), np.zeros(n, bool), float("nan"))


class _SpyResult:
    def __init__(self, scores, alarms, first_alarm_s):
        self.scores, self.alarms, self.first_alarm_s = scores, alarms, first_alarm_s


def test_without_truth_keeps_exactly_the_measured_signals(episodes):
    import dataclasses

    faulty = episodes[0]
    assert faulty.truth is not None and "seed" in faulty.meta  # the full episode has both
    rec = faulty.without_truth()
    assert {f.name for f in dataclasses.fields(rec)} == DETECTOR_VISIBLE_FIELDS
    assert set(vars(rec)) == DETECTOR_VISIBLE_FIELDS
    assert rec.truth is None and set(rec.meta) == DETECTOR_VISIBLE_META_KEYS
    assert set(vars(rec.frame(0, 10))) == FRAME_FIELDS
    np.testing.assert_array_equal(rec.y, faulty.y)


def test_runner_shows_detectors_exactly_these_fields(tmp_path):
    import dataclasses

    from rotorfdi_bench.harness.runner import run_suite
    from rotorfdi_bench.harness.specs import DetectorSpec
    from rotorfdi_bench.harness.suites import load_suite

    suite = dataclasses.replace(
        load_suite("quick"), n_test_episodes=3, n_calibration_episodes=1, n_examples=0
    )
    SpyDetector.seen.clear()
    run_suite(
        suite,
        [DetectorSpec("spy", "spy")],
        tmp_path / "run",
        workers=1,
        progress=False,
        detector_factory=lambda spec: SpyDetector(),
    )
    assert len(SpyDetector.seen) == 3
    for fields, meta_keys, truth in SpyDetector.seen:
        assert fields == DETECTOR_VISIBLE_FIELDS
        assert meta_keys == DETECTOR_VISIBLE_META_KEYS
        assert truth is None
