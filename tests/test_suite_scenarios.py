"""Each built-in scenario is exactly the scenario of the benchmark suite of the same name."""

from __future__ import annotations

import pytest

from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.scenario import SCENARIOS, Scenario, get_scenario
from rotorfdi_bench.harness.suites import list_suites, load_suite


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_builtin_scenario_equals_suite_scenario(name):
    assert name in list_suites()
    suite = load_suite(name)
    from_suite = Scenario.from_dict(suite.scenario).to_dict()
    builtin = get_scenario(name).to_dict()
    from_suite.pop("description", None)
    builtin.pop("description", None)
    assert builtin == from_suite


def test_same_seed_same_episode_through_name_or_suite():
    suite = load_suite("quick")
    a = make_episode(get_scenario("quick"), suite.test_seeds()[0])
    b = make_episode(Scenario.from_dict(suite.scenario), suite.test_seeds()[0])
    assert (a.y == b.y).all() and a.truth.fault_type == b.truth.fault_type
