"""The scenario catalogue: six scenarios in the paper's order, codes, and unknown keys."""

from __future__ import annotations

import pytest

from unav_core.tasks.scenario_types import SCENARIO_KEYS, SCENARIOS, get_scenario, scenario_code


def test_six_scenarios_in_the_papers_order_with_their_codes():
    assert SCENARIO_KEYS == ("dense_intersections", "narrow_roads", "road_closures", "congestion",
                             "sparse_connectivity", "mixed_urban_village")
    for code, key in enumerate(SCENARIO_KEYS):
        assert scenario_code(key) == code and get_scenario(key) is SCENARIOS[code]
    # only congestion runs at peak; only road closures close roads on the route
    assert [s.key for s in SCENARIOS if s.traffic_level == "peak"] == ["congestion"]
    assert [s.key for s in SCENARIOS if s.route_closures] == ["road_closures"]
    assert get_scenario("narrow_roads").condition == ("offpeak", 1.0, 1.0, 1.5)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="unknown scenario 'rush_hour'"):
        get_scenario("rush_hour")
    with pytest.raises(ValueError, match="unknown scenario"):
        scenario_code("")
