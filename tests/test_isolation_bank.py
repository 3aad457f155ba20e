"""uio-bank: per-hypothesis existence report, signature table, and an isolated fault."""

import numpy as np
import pytest

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit

FAST = {"evaluator__n_calibration": 4}
SENSORS = [f"sensor_{i}" for i in range(1, 9)]


def test_four_sensors_cannot_isolate_and_say_why():
    with pytest.raises(ValueError) as err:
        get_detector("uio-bank", **FAST).fit(DesignKit("quick"))
    msg = str(err.value)
    assert "no hypothesis can be isolated" in msg
    assert "unbalance_left_disc: cannot be isolated on 4 sensors" in msg
    assert "rank(C E_h) = 4 = number of outputs 4" in msg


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
    np.testing.assert_array_equal(S, 1 - np.eye(8))  # GOS: blind to its own sensor only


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
