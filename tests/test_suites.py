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


# -- built-in scenarios are the suites' [scenario] tables (no second copy) ---------------
@pytest.mark.parametrize("name", sorted(REQUIRED_SUITES | set(list_suites())))
def test_builtin_scenario_is_the_suite_scenario(name):
    from rotorfdi_bench.episodes.builtin import builtin_suite_names
    from rotorfdi_bench.episodes.scenario import get_scenario

    assert name in list_suites() and name in builtin_suite_names()
    assert get_scenario(name) == load_suite(name).build_scenario()


def test_same_seed_same_episode_through_name_or_suite():
    from rotorfdi_bench.episodes.assembly import make_episode
    from rotorfdi_bench.episodes.scenario import Scenario, get_scenario

    suite = load_suite("quick")
    a = make_episode(get_scenario("quick"), suite.test_seeds()[0])
    b = make_episode(Scenario.from_dict(suite.scenario), suite.test_seeds()[0])
    assert (a.y == b.y).all() and a.truth.fault_type == b.truth.fault_type


def test_builtin_suites_are_the_package_data_files():
    from pathlib import Path

    import rotorfdi_bench
    from rotorfdi_bench.episodes.builtin import builtin_suite_names

    on_disk = Path(rotorfdi_bench.__file__).parent / "harness" / "suites"
    assert builtin_suite_names() == sorted(p.stem for p in on_disk.glob("*.toml"))


def test_builtin_scenarios_do_not_import_the_harness():
    import subprocess
    import sys

    code = ("import sys; from rotorfdi_bench.episodes.scenario import get_scenario; "
            "get_scenario('quick'); get_scenario({'base': 'runup'}); "
            "print([m for m in sys.modules if m.startswith('rotorfdi_bench.harness')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_suite_scenarios_hold_no_copy_of_the_rig_geometry():
    import dataclasses

    from rotorfdi_bench.physics.rig import PAPER_RIG_GEOMETRY

    def numbers_in(values):
        for v in values:
            if isinstance(v, (tuple, list)):
                yield from numbers_in(v)
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                yield float(v)

    geometry = set(numbers_in(dataclasses.astuple(PAPER_RIG_GEOMETRY)))
    assert PAPER_RIG_GEOMETRY.left_disc_position_m in geometry
    for name in list_suites():
        table = load_suite(name).scenario
        assert not geometry.intersection(numbers_in(table.values())), name
    t = load_suite("testrig-4sensor")
    assert t.scenario["fault_position_m"] == "left_disc"
    assert t.build_scenario().fault_position_m == PAPER_RIG_GEOMETRY.left_disc_position_m


def _write_suite(path, name, test_start=900000):
    path.write_text(f'[suite]\nname = "{name}"\nversion = "1"\nn_test_episodes = 2\n'
                    f'[seeds]\ntest_start = {test_start}\ncalibration = 0\n'
                    '[scenario]\nbase = "quick"\nduration_s = 0.5\n')


def test_user_suites_add_to_the_builtin_ones(tmp_path, monkeypatch):
    from rotorfdi_bench.episodes.scenario import get_scenario

    user, other = tmp_path / "user", tmp_path / "other"
    user.mkdir()
    other.mkdir()
    _write_suite(user / "extra.toml", "extra")
    _write_suite(other / "more.toml", "more")
    import os

    monkeypatch.setenv("ROTORFDI_BENCH_SUITES", f"{user}{os.pathsep}{other}")
    assert REQUIRED_SUITES | {"extra", "more"} <= set(list_suites())
    extra = load_suite("extra")
    assert extra.name == "extra" and extra.build_scenario().duration_s == 0.5
    assert load_suite("more").test_seeds()[0] == 900000
    assert load_suite("quick").build_scenario() == get_scenario("quick")  # built-ins still there
    with pytest.raises(ValueError, match="scenario must be one of"):
        get_scenario("extra")  # a user suite never becomes a built-in scenario
    # an identical copy of a built-in is harmless, a different one is ambiguous
    from rotorfdi_bench.episodes.builtin import builtin_suite_file

    (user / "quick.toml").write_bytes(builtin_suite_file("quick").read_bytes())
    assert load_suite("quick").build_scenario() == get_scenario("quick")
    _write_suite(user / "quick.toml", "quick")
    with pytest.raises(ValueError, match="quick.*built in"):
        load_suite("quick")
    _write_suite(user / "bad.toml", "wrong-name")
    with pytest.raises(ValueError, match="must match file name"):
        load_suite("bad")


def test_bad_toml_is_a_value_error_naming_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[suite\nname = 1\n")
    with pytest.raises(ValueError, match="broken.toml"):
        load_suite(p)


def test_toml_reader_falls_back_to_tomli(monkeypatch):
    """On Python < 3.11 the same parser comes from tomli (declared for those versions)."""
    import importlib
    import sys

    import tomllib

    import rotorfdi_bench.utils.tomlio as tomlio

    monkeypatch.setattr(sys, "version_info", (3, 10, 0))
    monkeypatch.setitem(sys.modules, "tomli", tomllib)  # stands in for the tomli package
    try:
        fallback = importlib.reload(tomlio)
        assert fallback._toml is tomllib and fallback.loads_toml("a = 1") == {"a": 1}
    finally:
        monkeypatch.undo()
        importlib.reload(tomlio)


@pytest.mark.parametrize("name", ["isolation-unbalance", "rotor-faults"])
def test_suites_of_issues_10_and_11_mix_constant_speed_and_runup(name):
    from rotorfdi_bench.episodes.sampling import (
        component_generators,
        draw_speed,
        episode_seed_sequence,
    )

    s = load_suite(name)
    sc = s.build_scenario()
    assert s.version == "1.1" and s.n_rigs >= 2
    assert sc.speed_profiles == ("constant", "runup")
    # the run-up starts where the constant speeds start: one design-kit speed range
    assert sc.speed_min_rad_s < sc.speed_max_rad_s
    kinds = [draw_speed(sc, component_generators(episode_seed_sequence(k))[1])[0]
             for k in s.test_seeds()]
    n = len(kinds)
    assert abs(kinds.count("runup") - n / 2) < 3 * np.sqrt(n / 4), kinds.count("runup")
    others = [load_suite(o) for o in list_suites() if o != name]
    lo, hi = s.test_seed_start, s.test_seed_start + s.n_test_episodes
    assert all(hi <= o.test_seed_start or o.test_seed_start + o.n_test_episodes <= lo
               for o in others)
