"""Isolation scoring on hand-computed examples (docs/SCORING.md, "Isolation")."""

import math

import numpy as np
import pandas as pd
import pytest

from rotorfdi_bench.harness.scoring.isolation import (
    aggregate_isolation,
    confusion_rows,
    confusion_table,
    score_isolation,
)

FS = 10.0  # samples at 0.0, 0.1, ... s


def _seq(n, alarm_at, cls_at):
    a = np.zeros(n, bool)
    c = np.full(n, "", dtype=object)
    for i in alarm_at:
        a[i] = True
    for i, k in cls_at.items():
        c[i] = k
    return a, c


def test_correct_at_first_alarm_and_not_revised():
    a, c = _seq(10, [5, 6, 7], {5: "sensor_2", 6: "sensor_2/sensor_bias", 7: "sensor_2"})
    out = score_isolation(a, c, FS, 0.4, "sensor_2")
    assert out["isolation_predicted_class"] == "sensor_2" and out["isolation_correct"]
    assert out["isolation_delay_s"] == pytest.approx(0.1)


def test_wrong_first_then_corrected():
    a, c = _seq(10, [5, 6, 8, 9], {5: "sensor_1", 6: "sensor_2", 8: "sensor_1", 9: "sensor_2"})
    out = score_isolation(a, c, FS, 0.5, "sensor_2")
    assert out["isolation_predicted_class"] == "sensor_1" and out["isolation_correct"] is False
    # correct at 0.6 but revised at 0.8: the final correct run starts at 0.9
    assert out["isolation_delay_s"] == pytest.approx(0.4)


def test_last_alarm_wrong_never_isolated():
    a, c = _seq(10, [5, 6], {5: "unbalance_left_disc", 6: "unbalance_right_disc"})
    out = score_isolation(a, c, FS, 0.5, "unbalance_left_disc")
    assert out["isolation_correct"] and math.isnan(out["isolation_delay_s"])


def test_alarms_before_onset_and_warmup_ignored():
    a, c = _seq(10, [1, 3, 7], {1: "sensor_1", 3: "sensor_1", 7: "sensor_4"})
    out = score_isolation(a, c, FS, 0.6, "sensor_4", warmup_s=0.2)
    assert out["isolation_predicted_class"] == "sensor_4"
    assert out["isolation_delay_s"] == pytest.approx(0.1)


def test_held_alarm_counts_at_the_onset_sample():
    a, c = _seq(10, range(2, 10), {i: "bearing_active" for i in range(2, 10)})
    out = score_isolation(a, c, FS, 0.5, "bearing_active")
    assert out["isolation_correct"] and out["isolation_delay_s"] == pytest.approx(0.0)


def test_missed_and_fault_free():
    a = np.zeros(10, bool)
    c = np.full(10, "", dtype=object)
    missed = score_isolation(a, c, FS, 0.5, "sensor_1")
    assert missed["isolation_predicted_class"] == "none" and missed["isolation_correct"] is None
    free = score_isolation(a, c, FS, math.nan, "none")
    assert free["isolation_true_class"] == "none" and free["isolation_predicted_class"] is None
    with pytest.raises(ValueError, match="shape"):
        score_isolation(a, c[:5], FS, 0.5, "sensor_1")


def _row(true, pred, correct, delay, detected=True):
    return {"isolation_true_class": true, "isolation_predicted_class": pred,
            "isolation_correct": correct, "isolation_delay_s": delay, "detected": detected}


def test_aggregate_and_confusion():
    rows = [_row("sensor_1", "sensor_1", True, 0.1), _row("sensor_1", "sensor_2", False, 0.3),
            _row("sensor_2", "sensor_2", True, None),  # null in JSON = never isolated
            _row("sensor_2", "none", None, math.nan, detected=False),
            _row("none", None, None, math.nan, detected=False),
            {"detected": True}]  # a detection-only row is ignored
    agg = aggregate_isolation(rows)
    assert agg["isolation_accuracy"] == pytest.approx(2 / 3)
    assert agg["isolation_delay_median_s"] == pytest.approx(0.2)
    assert agg["isolation_rate"] == pytest.approx(2 / 3)
    conf = confusion_rows("d", rows)
    assert [(r["true_class"], r["predicted_class"], r["count"]) for r in conf] == [
        ("sensor_1", "sensor_1", 1), ("sensor_1", "sensor_2", 1), ("sensor_2", "sensor_2", 1),
        ("sensor_2", "none", 1)]


def test_detection_only_is_empty_not_zero():
    agg = aggregate_isolation([{"detected": True, "isolation_true_class": math.nan}])
    assert all(math.isnan(v) for v in agg.values())
    df = pd.DataFrame([{"detector": "uio", "status": "ok", "isolation_true_class": math.nan}])
    assert len(confusion_table(df)) == 0
    assert list(confusion_table(df).columns) == ["detector", "true_class", "predicted_class",
                                                 "count"]


def test_confusion_figure(tmp_path):
    from rotorfdi_bench.harness.report import _figure, _save
    from rotorfdi_bench.harness.report_isolation import CONFUSION_FIGURE, confusion_figure_file

    assert confusion_figure_file(tmp_path, tmp_path / "report", _figure, _save) == []
    rows = confusion_rows("d", [_row("sensor_1", "sensor_1", True, 0.1),
                                _row("sensor_1", "none", None, math.nan, detected=False)])
    pd.DataFrame(rows).to_csv(tmp_path / "confusion.csv", index=False)
    out = confusion_figure_file(tmp_path, tmp_path / "report", _figure, _save)
    assert out == [tmp_path / "report" / CONFUSION_FIGURE]
    assert out[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
