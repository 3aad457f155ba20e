"""A list of speed-profile kinds in one scenario (issues 10 and 11): validation, the
per-episode draw of the kind, and that a one-kind scenario draws what it drew before."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.episodes import assembly as A
from rotorfdi_bench.episodes import sampling as R
from rotorfdi_bench.episodes import scenario as S

QUICK = S.get_scenario("quick")
#: the test_scenarios.py speed-profile scenario (250-350 rad/s, 0.3 s)
BASE = QUICK.replace(duration_s=0.3, onset_min_s=0.1, onset_max_s=0.2, speed_min_rad_s=250.0,
                     speed_max_rad_s=350.0, fluctuation_std_rad_s=3.0,
                     fluctuation_bandwidth_hz=5.0, speed_step_transition_s=0.02)
ALL = tuple(S.SPEED_PROFILES)


def _speed_rng(seed: int) -> np.random.Generator:
    return R.component_generators(R.episode_seed_sequence(seed))[1]


# Profiles drawn by the code before speed_profile lists existed (main at 5ec8fb9, the same
# BASE scenario and seeds): a one-kind scenario must keep drawing exactly these.
BEFORE = {
    ("constant", 3): {"kind": "constant", "omega_rad_s": 313.2513886587483,
                      "phase_rad": 0.6304298610673134},
    ("constant", 11): {"kind": "constant", "omega_rad_s": 293.2321560942494,
                       "phase_rad": 5.070222917224776},
    ("runup", 3): {"kind": "piecewise_linear", "times_s": [0.0, 0.3],
                   "speeds_rad_s": [250.0, 350.0], "phase_rad": 0.6304298610673134},
    ("steps", 3): {"kind": "piecewise_linear",
                   "times_s": [0.0, 0.09, 0.10999999999999999, 0.18999999999999997, 0.21],
                   "speeds_rad_s": [302.88834801304864, 302.88834801304864, 341.3788598153168,
                                    341.3788598153168, 328.8114756146033],
                   "phase_rad": 0.6304298610673134},
    ("steps", 11): {"kind": "piecewise_linear",
                    "times_s": [0.0, 0.09, 0.10999999999999999, 0.18999999999999997, 0.21],
                    "speeds_rad_s": [303.2899834881219, 303.2899834881219, 318.6915599200135,
                                     318.6915599200135, 275.644846120902],
                    "phase_rad": 5.070222917224776},
}


@pytest.mark.parametrize("kind, seed", sorted(BEFORE))
def test_one_kind_draws_what_it_drew_before_lists(kind, seed):
    for form in (kind, [kind]):
        sc = BASE.replace(speed_profile=form)
        assert sc.speed_profile == kind and sc.speed_profiles == (kind,)
        assert R.draw_speed_profile(sc, _speed_rng(seed)).to_dict() == BEFORE[(kind, seed)]


def test_fluctuating_draw_is_unchanged():
    prof = R.draw_speed_profile(BASE.replace(speed_profile="fluctuating"), _speed_rng(3))
    d = prof.to_dict()  # main at 5ec8fb9
    assert d["mean_rad_s"] == 313.2513886587483 and d["phase_rad"] == 0.6304298610673134
    assert d["frequencies_hz"][:2] == [2.8223900575677376, 2.0724915911432333]
    assert d["phases_rad"][-1] == 3.096628618173297


def test_one_kind_list_gives_the_string_scenario_and_its_episodes():
    a = BASE.replace(speed_profile="runup")
    b = S.Scenario.from_dict({**BASE.to_dict(), "speed_profile": ["runup"]})
    assert a == b and b.to_dict()["speed_profile"] == "runup"
    ra, rb = A.make_episode(a, 5), A.make_episode(b, 5)
    np.testing.assert_array_equal(ra.y, rb.y)
    assert ra.meta == rb.meta and ra.meta["speed_profile"] == "runup"


@pytest.mark.parametrize("kinds", [("constant", "runup"), ALL, ("fluctuating", "steps")])
def test_drawn_kind_has_the_profile_of_that_kind_alone(kinds):
    sc = BASE.replace(speed_profile=list(kinds))
    assert sc.speed_profiles == kinds and sc.to_dict()["speed_profile"] == list(kinds)
    assert S.Scenario.from_dict(sc.to_dict()) == sc
    seen = set()
    for seed in range(60):
        kind, prof = R.draw_speed(sc, _speed_rng(seed))
        alone = R.draw_speed_profile(sc.replace(speed_profile=kind), _speed_rng(seed))
        assert prof.to_dict() == alone.to_dict()
        seen.add(kind)
    assert seen == set(kinds)


def test_episode_of_a_list_records_the_kind_and_equals_the_one_kind_episode():
    sc = BASE.replace(speed_profile=["constant", "runup"])
    kinds = {}
    for seed in range(12):
        rec = A.make_episode(sc, seed, overrides={"fault_type": "none"})
        kinds.setdefault(rec.meta["speed_profile"], (seed, rec))
    assert set(kinds) == {"constant", "runup"}
    for kind, (seed, rec) in kinds.items():
        alone = A.make_episode(sc.replace(speed_profile=kind), seed,
                               overrides={"fault_type": "none"})
        np.testing.assert_array_equal(rec.y, alone.y)
        np.testing.assert_array_equal(rec.speed_rad_s, alone.speed_rad_s)
        assert rec.meta == alone.meta
        assert rec.without_truth().meta == {}  # detectors never see the kind
    assert np.ptp(kinds["constant"][1].speed_rad_s) == 0.0
    assert kinds["runup"][1].speed_rad_s[0] == 250.0


def test_kind_draw_is_uniform_reproducible_and_independent_of_the_speed():
    sc = BASE.replace(speed_profile=["constant", "runup", "coastdown"])
    rng = np.random.default_rng(2026)
    draws = [R.draw_speed(sc, rng) for _ in range(1500)]
    again = np.random.default_rng(2026)
    assert [R.draw_speed(sc, again)[0] for _ in range(1500)] == [k for k, _ in draws]
    counts = {k: sum(kind == k for kind, _ in draws) for k in sc.speed_profiles}
    # binomial(1500, 1/3): mean 500, std 18.3; 4 std
    assert all(abs(c - 500) < 73 for c in counts.values()), counts
    # the constant speeds of the episodes that drew "constant" still cover the range evenly
    omegas = np.array([p.omega_rad_s for k, p in draws if k == "constant"])
    assert 250.0 <= omegas.min() and omegas.max() <= 350.0
    assert abs(np.mean(omegas > 300.0) - 0.5) < 4 * np.sqrt(0.25 / len(omegas))
    other = np.random.default_rng(2027)
    assert [R.draw_speed(sc, other)[0] for _ in range(50)] != [k for k, _ in draws[:50]]


@pytest.mark.parametrize("value", [[], ["constant", "zigzag"], ["zigzag"], [1, "runup"], 3,
                                   ["runup", "runup"]])
def test_bad_speed_profile_names_the_field_and_the_allowed_kinds(value):
    with pytest.raises(ValueError, match="speed_profile must be one of") as err:
        BASE.replace(speed_profile=value)
    assert all(k in str(err.value) for k in ALL)


def test_step_count_bound_leaves_the_kind_draw_free():
    BASE.replace(speed_profile="steps", speed_step_count=62)  # u[2:64], the most 64 draws hold
    with pytest.raises(ValueError, match="speed_step_count"):
        BASE.replace(speed_profile="steps", speed_step_count=63)
    BASE.replace(speed_profile=["steps", "constant"], speed_step_count=61)
    with pytest.raises(ValueError, match="speed_step_count must be in \\[1, 61\\]"):
        BASE.replace(speed_profile=["steps", "constant"], speed_step_count=62)
    BASE.replace(speed_profile=["runup", "constant"], speed_step_count=62)  # no steps drawn


def test_design_kit_of_a_mixed_scenario_stays_at_constant_speed():
    from rotorfdi_bench.episodes.designkit import DesignKit

    kit = DesignKit(BASE.replace(speed_profile=["constant", "runup"]))
    assert kit.speed_range_rad_s == (250.0, 350.0)
    rec = kit.fault_free_recording(300.0, duration_s=0.05)
    assert np.all(rec.speed_rad_s == 300.0) and rec.meta["speed_profile"] == "constant"
    cal = kit.calibration_episodes(8, seed=1)
    assert {r.meta["speed_profile"] for r in cal} == {"constant", "runup"}
    assert all(r.truth.fault_type == "none" for r in cal)
