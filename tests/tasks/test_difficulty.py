"""D(g) terms on hand-built graphs, levels (Eq. 8–9), the task dataset and its bad inputs."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from unav_core.maps.graph import graph_from_networkx
from unav_core.tasks.difficulty import (
    DISTANCE_ONLY,
    DifficultyConfig,
    GoalPool,
    TaskSet,
    assemble_tasks,
    assign_levels,
    bottleneck_scores,
    bridge_edges,
    difficulty,
    level_thresholds,
    raw_terms,
    route_edges,
)
from unav_core.tasks.scenarios import build_task_set


def _graph(nodes, roads, city="hand"):
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for n, (x, y) in nodes.items():
        G.add_node(n, x=float(x), y=float(y))
    for u, v in roads:
        length = float(np.hypot(nodes[u][0] - nodes[v][0], nodes[u][1] - nodes[v][1]))
        G.add_edge(u, v, length=length, road_class="minor")
        G.add_edge(v, u, length=length, road_class="minor")
    return graph_from_networkx(G, city=city)


def _terms(g, start, goal, occupancy=None):
    pool = GoalPool.build(g, np.array([goal]))
    route = route_edges(g, pool, np.array([start]), np.array([0]))
    b = bottleneck_scores(g, pool, n_targets=1, bridges=bridge_edges(g))
    occ = np.zeros(g.n_edges) if occupancy is None else occupancy
    return raw_terms(g, route, occupancy=occ, bottleneck=b, turn_deg=45.0), route


def test_straight_path_has_low_complexity_zigzag_high():
    straight = _graph({i: (100 * i, 0) for i in range(5)}, [(i, i + 1) for i in range(4)])
    zig = _graph({0: (0, 0), 1: (100, 0), 2: (100, 100), 3: (200, 100), 4: (200, 200)},
                 [(i, i + 1) for i in range(4)])
    ts, _ = _terms(straight, 0, 4)
    tz, _ = _terms(zig, 0, 4)
    assert ts["raw_c"][0] == 0 and ts["hops"][0] == 4 and ts["raw_d"][0] == pytest.approx(400)
    assert tz["raw_c"][0] == 3  # three 90° turns, no intersections


def test_intersections_crossed_count_in_complexity():
    # a straight road through two crossroads: 2 decision points, no turns
    nodes = {0: (0, 0), 1: (100, 0), 2: (200, 0), 3: (300, 0), 4: (100, 100), 5: (100, -100),
             6: (200, 100), 7: (200, -100)}
    g = _graph(nodes, [(0, 1), (1, 2), (2, 3), (1, 4), (1, 5), (2, 6), (2, 7)])
    t, _ = _terms(g, 0, 3)
    assert t["raw_c"][0] == 2


def test_bridge_scores_as_bottleneck():
    # two triangles joined by one road 2-3: the only way across is a bridge
    nodes = {0: (0, 0), 1: (0, 100), 2: (100, 50), 3: (300, 50), 4: (400, 0), 5: (400, 100)}
    g = _graph(nodes, [(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (4, 5), (5, 3)])
    br = bridge_edges(g)
    assert br.sum() == 2 and set(zip(g.edge_u[br], g.edge_v[br])) == {(2, 3), (3, 2)}
    across, _ = _terms(g, 0, 4)
    within, _ = _terms(g, 0, 1)
    assert across["raw_m"][0] == 1.0 and within["raw_m"][0] < 1.0


def test_obstacle_density_per_km():
    g = _graph({i: (100 * i, 0) for i in range(5)}, [(i, i + 1) for i in range(4)])
    occ = np.zeros(g.n_edges)
    occ[(g.edge_u == 1) & (g.edge_v == 2)] = 0.5
    occ[(g.edge_u == 2) & (g.edge_v == 1)] = 0.9  # the opposite direction is not on the route
    t, _ = _terms(g, 0, 4, occupancy=occ)
    assert t["raw_o"][0] == pytest.approx(0.5 / 0.4)


def test_difficulty_weights_and_distance_only():
    terms = {"d": np.array([0.0, 1.0]), "c": np.array([1.0, 0.0]), "o": np.array([0.5, 0.5]),
             "m": np.array([0.0, 0.0])}
    np.testing.assert_allclose(difficulty(terms, (1, 1, 1, 1)), [1.5 / 4, 1.5 / 4])
    np.testing.assert_allclose(difficulty(terms, DISTANCE_ONLY), [0.0, 1.0])
    np.testing.assert_allclose(difficulty(terms, (2, 0, 0, 2)), [0.0, 0.5])


def test_levels_partition_all_tasks_without_overlap():
    rng = np.random.default_rng(0)
    score = rng.random(1001)
    for K in (1, 3, 5):
        T = level_thresholds(score, K)
        lv = assign_levels(score, T)
        assert set(np.unique(lv)) == set(range(K))
        masks = [(score >= T[k]) & (score < T[k + 1]) for k in range(K)]
        np.testing.assert_array_equal(np.sum(masks, axis=0), 1)  # every task in exactly one level
        for k in range(K):
            np.testing.assert_array_equal(masks[k], lv == k)
        assert abs(np.bincount(lv).max() - np.bincount(lv).min()) <= 2  # quantile levels: equal sizes


@pytest.fixture(scope="module")
def crop_tasks(erbil_crop):
    return build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)


def test_task_set_on_a_real_crop(erbil_crop, crop_tasks, tmp_path):
    t = crop_tasks
    assert len(t) == 1200
    assert (t.shortest_m >= DifficultyConfig().min_distance_m).all() and (t.hops >= 3).all()
    np.testing.assert_allclose(t.shortest_m, t.raw_d, rtol=1e-5)
    for name in ("d", "c", "o", "m", "D"):
        x = getattr(t, name)
        assert np.isfinite(x).all() and x.min() >= 0 and x.max() <= 1 + 1e-9
    assert t.d.max() == pytest.approx(1.0) and t.c.max() == pytest.approx(1.0)
    np.testing.assert_array_equal(assign_levels(t.D, t.thresholds), t.level)
    # distances: the precomputed d_geo equals Dijkstra from the start on the forward graph
    from scipy.sparse.csgraph import dijkstra
    d = dijkstra(erbil_crop.csr(), indices=t.start[:20])
    np.testing.assert_allclose(d[np.arange(20), t.goal[:20]], t.shortest_m[:20], rtol=1e-5)
    # train and eval disjoint, no (start, goal) pair twice
    pairs = set(zip(t.start.tolist(), t.goal.tolist()))
    assert len(pairs) == len(t)
    assert (t.split == "eval").sum() == 6 * 40
    t.save(tmp_path / "tasks.parquet")
    back = TaskSet.load(tmp_path / "tasks.parquet")
    for name, col in t.task_columns().items():
        np.testing.assert_array_equal(getattr(back, name), col)
    np.testing.assert_array_equal(back.dist_to_goal, t.dist_to_goal)
    assert back.weights == t.weights and back.n_levels == t.n_levels


def test_same_seed_same_tasks(erbil_crop, crop_tasks):
    again = build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)
    np.testing.assert_array_equal(again.start, crop_tasks.start)
    np.testing.assert_array_equal(again.D, crop_tasks.D)
    other = build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=1)
    assert not np.array_equal(other.start, crop_tasks.start)


def test_bad_inputs(erbil_crop):
    for w in [(-1, 1, 1, 1), (0, 0, 0, 0), (np.nan, 1, 1, 1), (1, 1)]:
        with pytest.raises(ValueError, match="weights"):
            DifficultyConfig(weights=w)
        with pytest.raises(ValueError, match="weights"):
            difficulty({k: np.zeros(1) for k in "dcom"}, w)
    with pytest.raises(ValueError, match="n_levels"):
        DifficultyConfig(n_levels=0)
    with pytest.raises(ValueError, match="K must be >= 1"):
        level_thresholds(np.ones(3), 0)
    with pytest.raises(ValueError, match="finite"):
        level_thresholds(np.array([0.1, np.inf]), 2)
    with pytest.raises(ValueError, match="not in the graph"):
        GoalPool.build(erbil_crop, np.array([erbil_crop.n_nodes]))
    g = _graph({0: (0, 0), 1: (100, 0)}, [(0, 1)])
    pool = GoalPool.build(g, np.array([1]))
    with pytest.raises(ValueError, match="unreachable or equal"):
        assemble_tasks(g, pool, np.array([1]), np.array([0]), scenario=np.zeros(1), traffic_time_s=np.zeros(1),
                       split=np.array(["train"]), occupancy=np.zeros(g.n_edges), bottleneck=np.zeros(g.n_edges))
    with pytest.raises(ValueError, match="n_eval"):
        build_task_set(erbil_crop, n_tasks=60, n_eval=10, horizon_s=600.0, seed=0)


def test_non_positive_edge_length_is_rejected():
    G = nx.MultiDiGraph(crs="EPSG:32638")
    G.add_node(0, x=0.0, y=0.0)
    G.add_node(1, x=100.0, y=0.0)
    G.add_edge(0, 1, length=0.0, road_class="minor")
    G.add_edge(1, 0, length=100.0, road_class="minor")
    with pytest.raises(ValueError, match="edge lengths must be positive"):
        GoalPool.build(graph_from_networkx(G, city="zero"), np.array([1]))


def test_reweighted_keeps_tasks_and_orders_by_distance(crop_tasks):
    dist_only = crop_tasks.reweighted(DISTANCE_ONLY)
    np.testing.assert_array_equal(dist_only.start, crop_tasks.start)
    np.testing.assert_allclose(dist_only.D, crop_tasks.d)
    # distance-only levels are ordered by route length: every level-1 task is shorter than every level-5 task
    assert crop_tasks.shortest_m[dist_only.level == 0].max() <= crop_tasks.shortest_m[dist_only.level == 4].min()
    assert not np.array_equal(dist_only.level, crop_tasks.level)
