"""Scoring on hand-computed examples (rotorfdi_bench.harness.scoring)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rotorfdi_bench.harness import scoring as sc

FS = 10.0  # 10 Hz: sample i at t = 0.1 i


def _alarms(n, on):
    a = np.zeros(n, dtype=bool)
    a[list(on)] = True
    return a


def test_fault_free_episode_counts_alarm_events():
    # alarms at samples 2,3 (one event) and 7 (second event); horizon 1 s
    ep = sc.score_episode(_alarms(10, [2, 3, 7]), FS)
    assert not ep.is_faulty and ep.fault_type == "none"
    assert ep.horizon_s == pytest.approx(1.0)
    assert ep.first_alarm_s == pytest.approx(0.2)
    assert ep.false_alarm and ep.n_false_alarms == 2
    assert ep.healthy_duration_s == pytest.approx(1.0)
    assert not ep.detected and not ep.missed
    assert math.isnan(ep.detection_delay_s)


def test_detection_delay_and_false_alarm_before_onset():
    # onset 0.45 s: healthy samples 0..4, fault samples 5..9 (t = 0.5 .. 0.9)
    ep = sc.score_episode(_alarms(10, [1, 7, 8]), FS, onset_s=0.45, fault_type="disc")
    assert ep.is_faulty and ep.false_alarm and ep.n_false_alarms == 1
    assert ep.detected and not ep.missed
    assert ep.detection_time_s == pytest.approx(0.7)
    assert ep.detection_delay_s == pytest.approx(0.25)
    assert ep.healthy_duration_s == pytest.approx(0.5)
    assert ep.first_alarm_s == pytest.approx(0.1)


def test_alarm_exactly_at_onset_has_zero_delay():
    ep = sc.score_episode(_alarms(10, [5]), FS, onset_s=0.5)
    assert ep.detected and ep.detection_delay_s == pytest.approx(0.0, abs=1e-12)
    assert not ep.false_alarm


def test_alarm_spanning_onset_is_false_alarm_and_detection():
    ep = sc.score_episode(_alarms(10, [3, 4, 5, 6]), FS, onset_s=0.5)
    assert ep.false_alarm and ep.n_false_alarms == 1
    assert ep.detected and ep.detection_delay_s == pytest.approx(0.0, abs=1e-12)


def test_missed_when_no_alarm_by_horizon():
    ep = sc.score_episode(_alarms(10, [2]), FS, onset_s=0.5)
    assert ep.missed and not ep.detected and ep.false_alarm


def test_warmup_ignores_early_alarms_and_scores():
    scores = np.array([9.0, 8.0, 0.5, 0.2, 0.1, 1.0, 3.0, 2.0, 4.0, 0.0])
    ep = sc.score_episode(_alarms(10, [0, 1, 8]), FS, onset_s=0.5, scores=scores,
                          warmup_s=0.2)
    assert not ep.false_alarm and ep.n_false_alarms == 0
    assert ep.first_alarm_s == pytest.approx(0.8)
    assert ep.healthy_duration_s == pytest.approx(0.3)  # samples 2, 3, 4
    assert ep.max_score_healthy == pytest.approx(0.5)
    assert ep.max_score_fault == pytest.approx(4.0)
    # running max after onset: 1.0 at 0.0 s, 3.0 at 0.1 s, 4.0 at 0.3 s
    assert [v for _, v in ep.score_records] == [1.0, 3.0, 4.0]
    assert [d for d, _ in ep.score_records] == pytest.approx([0.0, 0.1, 0.3])
    assert sc.delay_at_threshold(ep.score_records, 2.5) == pytest.approx(0.1)
    assert sc.delay_at_threshold(ep.score_records, 3.0) == pytest.approx(0.1)
    assert math.isnan(sc.delay_at_threshold(ep.score_records, 4.5))


def test_onset_between_samples_records_start_at_first_fault_sample():
    scores = np.arange(10.0)
    ep = sc.score_episode(np.zeros(10, bool), FS, onset_s=0.43, scores=scores)
    assert ep.score_records[0][0] == pytest.approx(0.07)
    assert ep.score_records[0][1] == 5.0


def test_bad_inputs_name_the_parameter():
    with pytest.raises(ValueError, match="alarms"):
        sc.score_episode(np.zeros((3, 2)), FS)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        sc.score_episode(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="scores"):
        sc.score_episode(np.zeros(3), FS, scores=np.zeros(4))
    with pytest.raises(ValueError, match="fault_type"):
        sc.score_episode(np.zeros(3), FS, onset_s=0.1, fault_type="none")
    with pytest.raises(ValueError, match="warmup_s"):
        sc.score_episode(np.zeros(3), FS, warmup_s=-1)


def test_score_records_thinning_keeps_exact_points_and_never_shortens_delay():
    rng = np.random.default_rng(1)
    s = np.cumsum(rng.random(5000)) + 1.0  # strictly increasing: 5000 records
    rec = sc.score_records(s, 0.0, 1000.0, max_records=64)
    assert len(rec) <= 2 * 64 + 2
    assert rec[0] == (0.0, s[0]) and rec[-1][1] == s[-1]
    for d, v in rec:
        assert s[int(round(d * 1000))] == v  # kept points are exact
    for tau in np.linspace(s[0], s[-1], 37):
        true = np.flatnonzero(s >= tau)[0] / 1000.0
        assert sc.delay_at_threshold(rec, tau) >= true - 1e-12


def _brute_auc(neg, pos):
    tot = 0.0
    for a, b in itertools.product(pos, neg):
        tot += 1.0 if a > b else 0.5 if a == b else 0.0
    return tot / (len(pos) * len(neg))


def test_auc_hand_example_and_against_brute_force():
    # pos {3, 2}, neg {1, 2}: pairs (3>1, 3>2, 2>1, 2=2) -> 3.5 / 4
    assert sc.roc_auc([1.0, 2.0], [3.0, 2.0]) == pytest.approx(0.875)
    assert sc.roc_auc([1, 2], [3, 4]) == 1.0
    assert sc.roc_auc([3, 4], [1, 2]) == 0.0
    assert math.isnan(sc.roc_auc([], [1.0]))
    rng = np.random.default_rng(0)
    for _ in range(20):
        neg = rng.integers(0, 6, rng.integers(1, 12)).astype(float)
        pos = rng.integers(0, 8, rng.integers(1, 12)).astype(float)
        assert sc.roc_auc(neg, pos) == pytest.approx(_brute_auc(neg, pos))


def test_roc_curve_trapezoid_equals_auc():
    rng = np.random.default_rng(3)
    neg = rng.normal(0, 1, 40).round(1)
    pos = rng.normal(1, 1, 30).round(1)
    fpr, tpr, thr = sc.roc_curve(neg, pos)
    assert fpr[0] == 0 and tpr[0] == 0 and fpr[-1] == 1 and tpr[-1] == 1
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
    assert np.trapezoid(tpr, fpr) == pytest.approx(sc.roc_auc(neg, pos))
    # a point of the curve: fraction of negatives / positives >= threshold
    k = 5
    assert fpr[k] == pytest.approx(np.mean(neg >= thr[k]))
    assert tpr[k] == pytest.approx(np.mean(pos >= thr[k]))


def test_threshold_at_fa_rate():
    neg = [1.0, 5.0, 3.0, 2.0, 4.0]
    # alpha 0: no negative may reach tau -> just above 5
    t0 = sc.threshold_at_fa_rate(neg, 0.0)
    assert t0 > 5.0 and t0 == pytest.approx(5.0)
    # alpha 0.2 (1 of 5): tau just above 4 -> only 5 >= tau
    t = sc.threshold_at_fa_rate(neg, 0.2)
    assert 4.0 < t <= 5.0 and sum(v >= t for v in neg) == 1
    # alpha 0.39 -> floor(1.95) = 1 as well
    assert sc.threshold_at_fa_rate(neg, 0.39) == t
    assert sc.threshold_at_fa_rate(neg, 1.0) == -math.inf
    with pytest.raises(ValueError, match="alpha"):
        sc.threshold_at_fa_rate(neg, 1.5)


def _ep(faulty, detected, delay, fa, n_fa, healthy, mh, mf, rec=(), ft=None):
    return dict(is_faulty=faulty, detected=detected, detection_delay_s=delay,
                false_alarm=fa, n_false_alarms=n_fa, healthy_duration_s=healthy,
                max_score_healthy=mh, max_score_fault=mf, score_records=list(rec),
                fault_type=ft or ("disc" if faulty else "none"))


NAN = math.nan


def _hand_set():
    return [
        # faulty, detected after 0.1 s, no false alarm, healthy 0.5 s
        _ep(True, True, 0.1, False, 0, 0.5, 1.0, 5.0, [(0.0, 2.0), (0.1, 5.0)]),
        # faulty, detected after 0.3 s, one false alarm before onset
        _ep(True, True, 0.3, True, 1, 0.5, 2.5, 4.0, [(0.0, 1.0), (0.3, 4.0)]),
        # faulty, missed
        _ep(True, False, NAN, False, 0, 0.5, 0.5, 1.5, [(0.0, 1.5)]),
        # faulty, detected after 0.5 s
        _ep(True, True, 0.5, False, 0, 0.5, 1.0, 3.0, [(0.2, 2.2), (0.5, 3.0)]),
        # fault-free, 2 false alarm events over 1 s
        _ep(False, False, NAN, True, 2, 1.0, 3.5, NAN),
        # fault-free, quiet
        _ep(False, False, NAN, False, 0, 1.0, 1.0, NAN),
    ]


def test_aggregate_hand_computed():
    agg = sc.aggregate(_hand_set(), fa_rate_target=0.5)
    assert agg["n_episodes"] == 6 and agg["n_faulty"] == 4 and agg["n_fault_free"] == 2
    assert agg["detection_rate"] == pytest.approx(0.75)
    assert agg["missed_rate"] == pytest.approx(0.25)
    assert agg["false_alarm_rate"] == pytest.approx(2 / 6)
    assert agg["false_alarm_rate_fault_free"] == pytest.approx(0.5)
    # 3 events over 4 * 0.5 + 2 * 1.0 = 4 s of healthy operation
    assert agg["false_alarms_per_hour"] == pytest.approx(3 / (4 / 3600))
    assert agg["delay_mean_s"] == pytest.approx(0.3)
    assert agg["delay_median_s"] == pytest.approx(0.3)
    # p90 of (0.1, 0.3, 0.5) with linear interpolation: 0.3 + 0.8 * 0.2
    assert agg["delay_p90_s"] == pytest.approx(0.46)
    # pos {5, 4, 1.5, 3}, neg {3.5, 1}: 5>both, 4>both, 1.5>1 only, 3>1 only -> 6/8
    assert agg["auc"] == pytest.approx(0.75)
    # false-alarm population: healthy maxima of all 6 episodes (3.5, 2.5, 1, 1, 1, 0.5);
    # alpha 0.5: floor(3) = 3 may reach tau -> tau just above the 4th largest, 1.0
    # delays: ep0 0.0 (2.0), ep1 0.3 (4.0), ep2 0.0 (1.5), ep3 0.2 (2.2) -> median 0.1
    assert agg["detection_rate_at_fa"] == pytest.approx(1.0)
    assert agg["delay_median_at_test_fa_s"] == pytest.approx(0.1)


def test_aggregate_at_fa_uses_pre_onset_segments_too():
    agg = sc.aggregate(_hand_set(), fa_rate_target=0.0)
    # tau just above 3.5: ep0 at 0.1 (5.0), ep1 at 0.3 (4.0), others never
    assert agg["detection_rate_at_fa"] == pytest.approx(0.5)
    assert agg["delay_median_at_test_fa_s"] == pytest.approx(0.2)
    # alpha 1/6: one of the 6 healthy segments may reach tau -> just above 2.5 (ep1's
    # pre-onset maximum); with fault-free episodes only it would be above 1.0
    agg = sc.aggregate(_hand_set(), fa_rate_target=1 / 6)
    # ep0: 5.0 at 0.1; ep1: 4.0 at 0.3; ep2 never; ep3: 3.0 at 0.5 -> 3/4, median 0.3
    assert agg["detection_rate_at_fa"] == pytest.approx(0.75)
    assert agg["delay_median_at_test_fa_s"] == pytest.approx(0.3)


def test_nab_score_hand_computed_and_limits():
    prof = sc.ScoringProfile("t", tp_weight=1.0, fp_weight=0.5, fn_weight=1.0,
                             delay_half_life_s=0.1)
    # detected at 0 and at 0.1 s (reward 1 + 0.5), one missed (-1), 2 false alarms (-1)
    raw = 1.0 + 0.5 - 1.0 - 1.0
    null, perfect = -3.0, 3.0
    got = sc.nab_score([True, True, False], [0.0, 0.1, NAN], 2, 3, prof)
    assert got == pytest.approx(100 * (raw - null) / (perfect - null))
    assert sc.nab_score([False] * 3, [NAN] * 3, 0, 3, prof) == pytest.approx(0.0)
    assert sc.nab_score([True] * 3, [0.0] * 3, 0, 3, prof) == pytest.approx(100.0)
    agg = sc.aggregate(_hand_set(), profiles={"t": prof})
    reward = 2 ** -1 + 2 ** -3 + 2 ** -5
    raw = reward - 1.0 - 0.5 * 3
    assert agg["nab_t"] == pytest.approx(100 * (raw + 4) / 8)
    with pytest.raises(ValueError, match="fp_weight"):
        sc.ScoringProfile("bad", fp_weight=-1)
    with pytest.raises(ValueError, match="unknown"):
        sc.ScoringProfile.from_dict({"name": "x", "weight": 1})


def test_aggregate_without_faulty_or_healthy_is_nan_not_error():
    agg = sc.aggregate([_ep(False, False, NAN, False, 0, 1.0, 1.0, NAN)])
    assert math.isnan(agg["detection_rate"]) and math.isnan(agg["auc"])
    assert agg["false_alarm_rate"] == 0.0
    agg = sc.aggregate([])
    assert agg["n_episodes"] == 0 and math.isnan(agg["false_alarm_rate"])


def test_speed_band_label():
    edges = [0, 50, 100, 150]
    assert sc.speed_band_label(0.0, edges) == "0-50 Hz"
    assert sc.speed_band_label(50.0, edges) == "50-100 Hz"
    assert sc.speed_band_label(149.9, edges) == "100-150 Hz"
    assert sc.speed_band_label(150.0, edges) == ">=150 Hz"
    assert sc.speed_band_label(-1.0, edges) == "<0 Hz"
    assert sc.speed_band_label(NAN, edges) == "unknown"
    with pytest.raises(ValueError, match="speed_bands_hz"):
        sc.speed_band_label(1.0, [3, 2])


def test_breakdowns():
    eps = _hand_set()
    for e, sp in zip(eps, [10, 60, 60, 120, 10, 60], strict=False):
        e["speed_hz"] = sp
    eps[3]["fault_type"] = "sensor_bias"
    rows = sc.breakdown_by_speed_band(eps, [0, 50, 100, 150])
    assert [r["speed_band"] for r in rows] == ["0-50 Hz", "50-100 Hz", "100-150 Hz"]
    assert rows[0]["n_episodes"] == 2 and rows[0]["detection_rate"] == 1.0
    assert rows[1]["detection_rate"] == pytest.approx(0.5)
    assert rows[2]["n_fault_free"] == 0
    by_type = {r["fault_type"]: r for r in sc.breakdown_by_fault_type(eps)}
    assert set(by_type) == {"disc", "sensor_bias", "none"}
    assert by_type["disc"]["n_faulty"] == 3 and by_type["disc"]["n_fault_free"] == 2
    assert by_type["disc"]["detection_rate"] == pytest.approx(2 / 3)
    assert by_type["sensor_bias"]["detection_rate"] == 1.0
    assert by_type["sensor_bias"]["auc"] == pytest.approx(0.5)  # 3.0 vs {3.5, 1.0}
    assert math.isnan(by_type["none"]["detection_rate"])


def test_score_episode_feeds_aggregate_end_to_end():
    rng = np.random.default_rng(5)
    eps = []
    for k in range(30):
        faulty = k % 3 != 0
        onset = 0.5 if faulty else NAN
        s = rng.normal(0, 1, 20)
        if faulty:
            s[5:] += 3.0
        eps.append(sc.score_episode(s > 2.5, FS, onset_s=onset, scores=s))
    agg = sc.aggregate(eps)
    assert agg["n_faulty"] == 20
    neg = [e.max_score_healthy for e in eps if not e.is_faulty]
    pos = [e.max_score_fault for e in eps if e.is_faulty]
    assert agg["auc"] == pytest.approx(_brute_auc(neg, pos))
    assert agg["auc"] > 0.8
