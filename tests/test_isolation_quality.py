"""oracle-iso and signal-iso name the right location on clear cases (seeds outside every
suite's test and calibration ranges)."""

import numpy as np
import pytest

from rotorfdi_bench.detectors import get_detector
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.designkit import DesignKit

CASES = [
    ("disc_unbalance", {"disc": "left", "angle_rad": 1.5708}, "unbalance_left_disc"),
    ("disc_unbalance", {"disc": "right", "angle_rad": 1.5708}, "unbalance_right_disc"),
    ("shaft_unbalance", {"position_m": 0.16, "angle_rad": 0.3}, "unbalance_shaft"),
    ("sensor_frozen", {"sensor": 4}, "sensor_5"),
]


@pytest.fixture(scope="module")
def kit():
    return DesignKit("isolation-mixed")


@pytest.mark.parametrize("name", ["oracle-iso", "uio-bank"])
def test_final_class_is_the_true_location(kit, name):
    det = get_detector(name, evaluator__n_calibration=4).fit(kit)
    for k, (ft, params, cls) in enumerate(CASES):
        over = {"fault_type": ft, "onset_s": 0.3, "fault_params": params, "ramp_s": 0.0}
        if ft == "shaft_unbalance":
            over["magnitude"] = 30.0
        rec = make_episode(kit.scenario, 8_000_000 + k, overrides=over)
        res = det.score(rec.without_truth())
        fault_alarms = res.alarms & (rec.t_s >= 0.3)
        assert fault_alarms.any(), (name, ft)
        # the class reported over the last 0.1 s of alarms
        late = res.classes[fault_alarms & (rec.t_s >= rec.t_s[-1] - 0.1)]
        assert late.size and np.mean(late == cls) > 0.8, (name, ft, np.unique(late))
