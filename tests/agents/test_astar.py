"""A* on the compiled arrays against networkx on a real crop, and the three planners in the env."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from unav_core.agents.astar import GraphSearch, NoPathError


@pytest.fixture(scope="module")
def search(erbil_crop) -> GraphSearch:
    return GraphSearch(erbil_crop)


def test_heuristic_is_admissible_for_free_flow_times(search, erbil_crop):
    cost = erbil_crop.free_flow_time()
    scale = search.heuristic_scale(cost)
    assert 0.99 / erbil_crop.edge_speed.max() < scale <= 1.01 / erbil_crop.edge_speed.max()  # ≈ 1 / max speed
    G = erbil_crop.to_networkx(cost)
    goal = 7
    exact = nx.single_source_dijkstra_path_length(G.reverse(copy=False), goal, weight="weight")
    h = scale * np.hypot(erbil_crop.x - erbil_crop.x[goal], erbil_crop.y - erbil_crop.y[goal])
    nodes = np.array(list(exact))
    assert np.all(h[nodes] <= np.array([exact[v] for v in nodes]) + 1e-9)


@pytest.mark.parametrize("weight", ["length", "free_flow", "random"])
def test_astar_cost_equals_networkx_on_random_queries(search, erbil_crop, weight):
    rng = np.random.default_rng(3)
    cost = {"length": erbil_crop.edge_length, "free_flow": erbil_crop.free_flow_time(),
            "random": rng.uniform(0.5, 20.0, erbil_crop.n_edges)}[weight]
    G = erbil_crop.to_networkx(cost)
    scale = search.heuristic_scale(cost)
    x, y = erbil_crop.x, erbil_crop.y

    def h(a, b):
        return scale * float(np.hypot(x[a] - x[b], y[a] - y[b]))

    for s, t in rng.integers(0, erbil_crop.n_nodes, size=(40, 2)):
        total, path = search.shortest_path(int(s), int(t), cost, scale=scale)
        assert total == pytest.approx(nx.dijkstra_path_length(G, int(s), int(t), weight="weight"), rel=1e-12)
        assert total == pytest.approx(nx.astar_path_length(G, int(s), int(t), heuristic=h, weight="weight"),
                                      rel=1e-12)
        # the path is connected, runs s -> t and costs what is reported
        if s != t:
            assert erbil_crop.edge_u[path[0]] == s and erbil_crop.edge_v[path[-1]] == t
            np.testing.assert_array_equal(erbil_crop.edge_v[path[:-1]], erbil_crop.edge_u[path[1:]])
        assert cost[path].sum() == pytest.approx(total, rel=1e-12)


def test_impassable_edges_and_bad_input(search, erbil_crop):
    cost = erbil_crop.free_flow_time().copy()
    target = 11
    cost[erbil_crop.edge_v == target] = np.inf  # every road into the target closed
    with pytest.raises(NoPathError, match=f"to node {target}"):
        search.shortest_path(0, target, cost)
    with pytest.raises(ValueError, match="non-negative"):
        search.heuristic_scale(-erbil_crop.edge_length)
    with pytest.raises(ValueError, match="one per edge"):
        search.heuristic_scale(np.ones(3))
    with pytest.raises(ValueError, match="nodes must be in"):
        search.shortest_path(-1, 2, erbil_crop.edge_length)


def test_planners_drive_the_env_and_rank_as_expected(nav_world):
    from unav_core.agents.astar import AStarPlanner, OraclePlanner, ReplanningAStar
    from unav_core.study.runs.evaluate import run_episodes

    idx = nav_world.tasks.indices(split="eval")
    rates = {}
    for cls in (AStarPlanner, ReplanningAStar, OraclePlanner):
        df = run_episodes(nav_world, cls(nav_world.graph), idx, seed=11)  # a masked action would raise
        rates[cls.__name__] = (df["success"].mean(), df["collision"].mean())
    assert rates["OraclePlanner"][1] == 0.0  # it knows every obstacle and closure ahead
    assert rates["OraclePlanner"][0] >= rates["ReplanningAStar"][0] - 0.02
    assert rates["ReplanningAStar"][0] >= rates["AStarPlanner"][0]
    assert rates["ReplanningAStar"][1] <= rates["AStarPlanner"][1]
