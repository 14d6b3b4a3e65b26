"""The six scenario types: each sampler's tasks meet its own measurable definition."""

from __future__ import annotations

import numpy as np
import pytest

from unav_core.maps.routes import bridge_edges, route_edges
from unav_core.tasks.scenario_types import SCENARIO_KEYS, get_scenario, scenario_code
from unav_core.tasks.scenarios import (
    CORE_FRAC,
    MIN_CLOSURE_HOPS,
    MINOR_SHARE,
    PERIPHERY_FRAC,
    AreaFeatures,
    build_task_set,
    minor_share,
    scenario_characteristics,
)


@pytest.fixture(scope="module")
def built(erbil_crop):
    tasks = build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)
    area = AreaFeatures.compute(erbil_crop, bridge_edges(erbil_crop))
    return tasks, area, route_edges(erbil_crop, tasks.pool, tasks.start, tasks.goal_index)


def _sel(tasks, key):
    return np.flatnonzero(tasks.scenario == scenario_code(key))


def test_six_scenarios_each_fill_their_share(built):
    tasks, _, _ = built
    assert len(SCENARIO_KEYS) == 6
    for key in SCENARIO_KEYS:
        assert len(_sel(tasks, key)) == 200, key


def test_each_scenario_meets_its_definition(erbil_crop, built):
    tasks, area, route = built
    # measured again here from the definitions' own numbers, not through meets_definition
    dens = area.intersection_density
    q75 = np.quantile(dens, 0.75)
    s = _sel(tasks, "dense_intersections")
    assert (dens[tasks.start[s]] >= q75).all() and (dens[tasks.goal[s]] >= q75).all()
    s = _sel(tasks, "narrow_roads")
    assert (minor_share(erbil_crop, route[s]) >= MINOR_SHARE).all()
    assert get_scenario("narrow_roads").minor_rate_scale > 1
    s = _sel(tasks, "road_closures")
    assert (tasks.hops[s] >= MIN_CLOSURE_HOPS).all() and get_scenario("road_closures").route_closures
    assert get_scenario("congestion").traffic_level == "peak"
    s = _sel(tasks, "sparse_connectivity")
    low = np.quantile(area.mean_degree, 0.25)
    assert (area.mean_degree[tasks.goal[s]] <= low).all()
    crosses = [(area.edge_bridge_cut[r[r >= 0]]).any() for r in route[s]]
    assert all(crosses)
    s = _sel(tasks, "mixed_urban_village")
    rs, rg = area.radial[tasks.start[s]], area.radial[tasks.goal[s]]
    assert (((rs <= CORE_FRAC) & (rg >= PERIPHERY_FRAC)) | ((rs >= PERIPHERY_FRAC) & (rg <= CORE_FRAC))).all()


def test_characteristics_table(erbil_crop, built):
    tasks, _, _ = built
    df = scenario_characteristics(erbil_crop, tasks)
    assert list(df["scenario"]) == list(SCENARIO_KEYS)
    assert (df["meets_definition"] == 1.0).all()
    row = df.set_index("scenario")
    assert row.loc["narrow_roads", "minor_share"] > row.loc["congestion", "minor_share"]
    assert row.loc["sparse_connectivity", "crosses_bridge"] == 1.0
    assert row.loc["dense_intersections", "intersection_density"] > row.loc["sparse_connectivity",
                                                                            "intersection_density"]


def test_same_seed_same_tasks(erbil_crop, built):
    tasks, _, _ = built
    again = build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)
    np.testing.assert_array_equal(again.start, tasks.start)
    np.testing.assert_array_equal(again.D, tasks.D)
    other = build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=1)
    assert not np.array_equal(other.start, tasks.start)


def test_bad_counts(erbil_crop):
    with pytest.raises(ValueError, match="n_eval"):
        build_task_set(erbil_crop, n_tasks=60, n_eval=10, horizon_s=600.0, seed=0)
    with pytest.raises(ValueError, match="horizon_s"):
        build_task_set(erbil_crop, n_tasks=600, n_eval=10, horizon_s=0.0, seed=0)
