"""uio-bank: per-hypothesis existence report, signature table, and an isolated fault."""

import numpy as np
import pytest

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit

FAST = {"evaluator__n_calibration": 4}
SENSORS = [f"sensor_{i}" for i in range(1, 9)]


def test_four_sensors_process_faults_cannot_be_isolated_and_say_why():
    det = get_detector("uio-bank", **FAST).fit(DesignKit("quick"))
    ex = det.design_info_["existence"]
    for cls in ("unbalance_left_disc", "unbalance_right_disc", "unbalance_shaft",
                "bearing_active", "bearing_passive"):
        assert not ex[cls]["exists"] and ex[cls]["free_outputs"] == 0
        assert ex[cls]["message"].startswith(
            "cannot be isolated on 4 sensors: rank(C E_h) = 4 = number of outputs 4")
        assert cls in det.design_info_["not_isolable"]
    # the generalised scheme still works: 3 outputs, 2 directions, 1 free combination
    assert det.isolation_classes_ == ("sensor_1", "sensor_2", "sensor_3", "sensor_4")
    for cls in det.isolation_classes_:
        assert ex[cls]["exists"] and ex[cls]["free_outputs"] == 1


def test_no_isolable_hypothesis_is_a_clear_error():
    with pytest.raises(ValueError, match="no hypothesis can be isolated on this sensor set: "
                                         "unbalance_left_disc: cannot be isolated on 4"):
        get_detector("uio-bank", hypotheses=["unbalance_left_disc"], **FAST).fit(
            DesignKit("quick"))


@pytest.fixture(scope="module")
def bank():
    kit = DesignKit("isolation-sensors")
    return kit, get_detector("uio-bank", hypotheses=SENSORS, **FAST).fit(kit)


def test_eight_sensors_existence_and_signature_table(bank):
    _, det = bank
    ex = det.design_info_["existence"]
    assert set(ex) == set(SENSORS)
    for rep in ex.values():
        assert rep["exists"] and rep["detectable"] and rep["n_outputs"] == 7
        assert rep["free_outputs"] == rep["n_outputs"] - rep["rank_CE"] >= 1
    S = det.signature_table_
    # rows: every residual of the bank (bank_residuals="all"): the five dedicated process
    # observers see every sensor fault, the GOS observers are blind to their own sensor
    rows = det.bank_residual_classes_
    gos = [rows.index(c) for c in SENSORS]
    dedicated = [i for i, c in enumerate(rows) if c not in SENSORS]
    assert len(rows) == 13 and len(dedicated) == 5
    np.testing.assert_array_equal(S[dedicated], np.ones((5, 8)))
    np.testing.assert_array_equal(S[gos], 1 - np.eye(8))  # GOS: blind to its own sensor only


def test_frozen_sensor_is_isolated(bank):
    kit, det = bank
    rec = make_episode(kit.scenario, 4, overrides={
        "fault_type": "sensor_frozen", "onset_s": 0.3, "fault_params": {"sensor": 5}})
    res = det.score(rec.without_truth())
    alarmed = res.classes[res.alarms & (rec.t_s >= 0.3)]
    assert alarmed.size > 0
    # the last half of the alarmed samples name sensor 6 (1-based)
    tail = alarmed[alarmed.size // 2:]
    assert np.mean(tail == "sensor_6") > 0.9
