"""Isolation classes of the fault library (issue 10): one list, one mapping."""

import pytest

from rotorfdi_bench.sim.faults import (
    FAULT_TYPES,
    ISOLATION_CLASSES,
    SENSOR_FAULTS,
    isolation_class,
    isolation_label,
    scenario_isolation_classes,
    top_level_class,
)


def test_class_list_is_the_issue_list():
    # issue 10's 13 classes first (the isolation env's action order), then the physics
    # faults of issue 11
    assert ISOLATION_CLASSES[:13] == (
        "unbalance_left_disc", "unbalance_right_disc", "unbalance_shaft",
        "sensor_1", "sensor_2", "sensor_3", "sensor_4", "sensor_5", "sensor_6", "sensor_7",
        "sensor_8", "bearing_active", "bearing_passive")
    assert ISOLATION_CLASSES[13:] == ("crack_shaft", "misalignment_coupling", "rub_stator")
    assert len(set(ISOLATION_CLASSES)) == len(ISOLATION_CLASSES)


def test_every_fault_type_has_a_class():
    for ft in FAULT_TYPES:
        assert isolation_class(ft, {}) in ISOLATION_CLASSES
    assert isolation_class("none") == "none"


@pytest.mark.parametrize("ft,params,cls", [
    ("disc_unbalance", {"disc": "left"}, "unbalance_left_disc"),
    ("disc_unbalance", {"disc": "right", "angle_rad": 1.0}, "unbalance_right_disc"),
    ("shaft_unbalance", {"position_m": 0.1}, "unbalance_shaft"),
    ("sensor_bias", {"sensor": 0}, "sensor_1"),
    ("sensor_noise", {"sensor": 7}, "sensor_8"),
    ("bearing_stiffness", {"bearing": "active"}, "bearing_active"),
    ("bearing_stiffness", {"bearing": "passive"}, "bearing_passive"),
    ("crack", {"position_m": 0.16, "angle_rad": 1.0}, "crack_shaft"),
    ("misalignment", {"position_m": 0.32}, "misalignment_coupling"),
    ("rub", {"position_m": 0.16}, "rub_stator"),
])
def test_mapping(ft, params, cls):
    assert isolation_class(ft, params) == cls
    assert top_level_class(isolation_label(ft, params)) == cls


def test_second_level_for_sensor_faults():
    for ft in SENSOR_FAULTS:
        assert isolation_label(ft, {"sensor": 2}) == f"sensor_3/{ft}"
    assert isolation_label("disc_unbalance", {"disc": "left"}) == "unbalance_left_disc"


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="fault sensor"):
        isolation_class("sensor_gain", {"sensor": 8})
    with pytest.raises(ValueError, match="fault disc"):
        isolation_class("disc_unbalance", {"disc": "middle"})
    with pytest.raises(ValueError, match="no isolation class"):
        isolation_class("warp_drive", {})
    with pytest.raises(ValueError, match="isolation class"):
        top_level_class("sensor_9")


def test_scenario_classes_in_list_order():
    assert scenario_isolation_classes(["sensor_bias", "disc_unbalance"], 4) == (
        "unbalance_left_disc", "unbalance_right_disc", "sensor_1", "sensor_2", "sensor_3",
        "sensor_4")
    assert scenario_isolation_classes(["bearing_stiffness", "shaft_unbalance"], 8) == (
        "unbalance_shaft", "bearing_active", "bearing_passive")
    assert scenario_isolation_classes(list(FAULT_TYPES), 8) == ISOLATION_CLASSES
