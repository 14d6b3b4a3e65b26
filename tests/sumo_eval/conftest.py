"""The real Erbil crop every closed-loop SUMO test drives on, built once per session."""

from __future__ import annotations

import pytest

from unav_core.maps.graph import load_city_graph
from unav_core.tasks.scenarios import load_task_set
from unav_core.traffic import load_traffic


@pytest.fixture(scope="session")
def crop():
    """Erbil within 700 m of the centre, its SUMO off-peak traffic (10 min) and tasks."""
    graph, _ = load_city_graph("erbil", radius_m=700.0)
    traffic = load_traffic(graph, "offpeak", sim_seconds=600.0, seed=0)
    tasks = load_task_set(graph, n_tasks=60, n_eval=3, horizon_s=traffic.horizon_s, seed=0)
    return graph, traffic, tasks
