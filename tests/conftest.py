"""Shared fixtures: small real crops of the shared road data."""

from __future__ import annotations

import pytest

from unav_core.maps.graph import RoadGraph, load_city_graph


@pytest.fixture(scope="session")
def erbil_crop() -> RoadGraph:
    """The real Erbil network within 1.5 km of the centre (compiled once, then cached)."""
    graph, _ = load_city_graph("erbil", radius_m=1500.0)
    return graph


@pytest.fixture(scope="session")
def nav_world():
    """Navigation world on the real Erbil crop within 800 m of the centre: SUMO traffic, sampled
    events and a task set with short routes (200–700 m), built once (``smoke`` profile, cached)."""
    from unav_core.tasks.difficulty import DifficultyConfig
    from unav_core.world_building import load_world

    return load_world("erbil", radius_m=800.0, profile="smoke",
                      difficulty=DifficultyConfig(min_distance_m=200.0, max_distance_m=700.0))


@pytest.fixture(scope="session")
def small_worlds():
    """Navigation worlds on every city with shared road data, within 800 m of the centre
    (``smoke`` profile settings: SUMO traffic, events, task sets with 200–700 m routes), cached."""
    from unav_core.tasks.difficulty import DifficultyConfig
    from unav_core.world_building import load_world

    return {city: load_world(city, radius_m=800.0, profile="smoke",
                             difficulty=DifficultyConfig(min_distance_m=200.0, max_distance_m=700.0))
            for city in ("baghdad", "mosul", "erbil")}


@pytest.fixture(scope="session")
def sumo_crop():
    """The closed-loop SUMO tests' world: Erbil within 700 m of the centre, its SUMO off-peak traffic
    (10 min) and tasks."""
    from unav_core.tasks.scenarios import load_task_set
    from unav_core.traffic import load_traffic

    graph, _ = load_city_graph("erbil", radius_m=700.0)
    traffic = load_traffic(graph, "offpeak", sim_seconds=600.0, seed=0)
    tasks = load_task_set(graph, n_tasks=60, n_eval=3, horizon_s=traffic.horizon_s, seed=0)
    return graph, traffic, tasks
