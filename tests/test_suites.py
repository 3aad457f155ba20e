"""Suite files: each built-in suite loads, is versioned, has disjoint seeds, a valid scenario."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.harness.suites import Suite, list_suites, load_suite

REQUIRED_SUITES = {"paper-8sensor", "testrig-4sensor", "runup", "sensor-faults", "mixed", "quick"}


def _minimal(**over):
    d = {"suite": {"name": "t", "version": "1", "n_test_episodes": 10,
                   "n_calibration_episodes": 5},
         "seeds": {"test_start": 100, "calibration": 0},
         "scenario": {}}
    for k, v in over.items():
        d[k] = {**d.get(k, {}), **v}
    return d


def test_required_suites_exist():
    assert REQUIRED_SUITES <= set(list_suites())


@pytest.mark.parametrize("name", sorted(REQUIRED_SUITES))
def test_suite_loads_and_is_consistent(name):
    s = load_suite(name)
    assert s.name == name and s.version
    seeds = s.test_seeds()
    assert len(seeds) == s.n_test_episodes == len(set(seeds))
    assert set(seeds).isdisjoint(s.calibration_seed_range())
    assert s.n_calibration_episodes >= 1
    assert Suite.from_dict(s.to_dict()).suite_hash == s.suite_hash
    sc = s.build_scenario()  # the [scenario] table is a valid Scenario
    assert sc.n_sensors in (4, 8)
    # suites must be fast enough for their performance budgets (short episodes)
    assert sc.duration_s <= 2.0
    assert s.warmup_s < sc.onset_min_s <= sc.onset_max_s < sc.duration_s


def test_suite_hashes_and_seed_ranges_differ_between_suites():
    suites = [load_suite(n) for n in sorted(REQUIRED_SUITES)]
    assert len({s.suite_hash for s in suites}) == len(suites)
    ranges = sorted((s.test_seed_start, s.test_seed_start + s.n_test_episodes) for s in suites)
    assert all(a[1] <= b[0] for a, b in zip(ranges, ranges[1:], strict=False))


def test_paper_suite_meets_the_issue():
    s = load_suite("paper-8sensor")
    sc = s.build_scenario()
    assert s.n_test_episodes >= 300 and sc.n_sensors == 8
    assert sc.speed_profile == "constant"
    assert sc.speed_max_rad_s / (2 * np.pi) >= 149.0
    assert sc.fault_types == ("disc_unbalance",) and sc.fault_angle_deg == 90.0
    assert 0 < sc.fault_free_probability < 1
    t = load_suite("testrig-4sensor").build_scenario()
    assert t.n_sensors == 4 and t.lowpass_hz == 300.0
    assert t.speed_min_rad_s == t.speed_max_rad_s == pytest.approx(2 * np.pi * 47, rel=1e-4)
    r = load_suite("runup").build_scenario()
    assert r.speed_profile == "runup" and r.speed_max_rad_s > 2 * np.pi * 108
    m = load_suite("mixed").build_scenario()
    assert len(m.fault_types) == 8


def test_calibration_episodes_are_fault_free_and_never_test_episodes():
    from rotorfdi_bench.episodes.designkit import DesignKit

    s = load_suite("quick")
    kit = DesignKit(s.build_scenario())
    cal = kit.calibration_episodes(3, seed=s.calibration_seed)
    from rotorfdi_bench.episodes.assembly import make_episodes

    test = make_episodes(s.build_scenario(), s.test_seeds()[:12])
    for c in cal:
        assert c.truth is None or c.truth.fault_type == "none"
        for t in test:
            assert not np.array_equal(c.y, t.y)
            assert c.meta.get("seed") != t.meta.get("seed")


@pytest.mark.parametrize("table, change, match", [
    ("seeds", {"calibration": 105}, "overlap"),
    ("suite", {"n_test_episodes": 0}, "n_test_episodes"),
    ("suite", {"version": ""}, "version"),
    ("suite", {"colour": "red"}, "unknown keys"),
    ("scoring", {"warmup_s": -1.0}, "warmup_s"),
    ("scoring", {"fa_rate_target": 2.0}, "fa_rate_target"),
    ("scoring", {"speed_bands_hz": [10, 5]}, "speed_bands_hz"),
    ("scoring", {"profiles": {"standard": {"fp_weight": -1}}}, "fp_weight"),
])
def test_bad_suite_input_names_the_parameter(table, change, match):
    with pytest.raises(ValueError, match=match):
        Suite.from_dict(_minimal(**{table: change}))


def test_missing_tables_and_unknown_suite():
    d = _minimal()
    del d["seeds"]
    with pytest.raises(ValueError, match=r"\[seeds\]"):
        Suite.from_dict(d)
    with pytest.raises(ValueError, match="available: .*quick"):
        load_suite("no-such-suite")


def test_bad_scenario_table_is_reported_with_suite_name(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[suite]\nname = "bad"\nversion = "1"\nn_test_episodes = 2\n'
                 '[seeds]\ntest_start = 10\ncalibration = 0\n[scenario]\nno_such_field = 1\n')
    s = load_suite(p)
    with pytest.raises(ValueError, match="suite 'bad'.*no_such_field"):
        s.build_scenario()


def test_profile_override_and_detector_params(tmp_path):
    d = _minimal(scoring={"profiles": {"standard": {"delay_half_life_s": 0.5}}})
    d["detectors"] = {"uio": {"window_s": 0.02}}
    s = Suite.from_dict(d)
    assert s.profiles["standard"].delay_half_life_s == 0.5
    assert s.profiles["standard"].fp_weight == 0.11
    assert s.params_for("uio") == {"window_s": 0.02} and s.params_for("mmp") == {}
    assert s.suite_hash != Suite.from_dict(_minimal()).suite_hash
