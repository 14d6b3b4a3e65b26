"""D(g) terms on hand-built graphs (Eq. 7), levels (Eq. 8–9), weights and their bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hand_graphs import hand_graph as _graph

from unav_core.maps.routes import bottleneck_scores, bridge_edges, route_edges
from unav_core.tasks.difficulty import (
    DISTANCE_ONLY,
    DifficultyConfig,
    assign_levels,
    difficulty,
    event_occupancy,
    level_thresholds,
    normalise,
    raw_terms,
)
from unav_core.tasks.tasksets import GoalPool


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


def test_normalise_and_event_occupancy():
    np.testing.assert_allclose(normalise(np.array([2.0, 4.0, 3.0])), [0.0, 1.0, 0.5])
    np.testing.assert_array_equal(normalise(np.full(3, 7.0)), np.zeros(3))

    class Events:  # (realisations, intervals, edges) as the events model stores them
        obstacle = np.array([[[0, 1, 0], [0, 0, 0]], [[0, 2, 0], [0, 0, 0]]])
        closed = np.array([[[False, False, True], [False, False, False]], [[False, False, False]] * 2])

    np.testing.assert_allclose(event_occupancy(Events), [0.0, 0.5, 0.25])


def test_bad_inputs():
    for w in [(-1, 1, 1, 1), (0, 0, 0, 0), (np.nan, 1, 1, 1), (1, 1)]:
        with pytest.raises(ValueError, match="weights"):
            DifficultyConfig(weights=w)
        with pytest.raises(ValueError, match="weights"):
            difficulty({k: np.zeros(1) for k in "dcom"}, w)
    with pytest.raises(ValueError, match="n_levels"):
        DifficultyConfig(n_levels=0)
    with pytest.raises(ValueError, match="max_goals"):
        DifficultyConfig(max_goals=0)
    with pytest.raises(ValueError, match="turn_deg"):
        DifficultyConfig(turn_deg=-1.0)
    with pytest.raises(ValueError, match="K must be >= 1"):
        level_thresholds(np.ones(3), 0)
    with pytest.raises(ValueError, match="finite"):
        level_thresholds(np.array([0.1, np.inf]), 2)


def test_eq7_by_hand_with_all_four_terms_non_zero():
    # normalised terms of two tasks; weights (α, β, η, δ) = (1, 2, 3, 4) rescaled to sum 1 (÷ 10)
    terms = {"d": np.array([0.2, 1.0]), "c": np.array([0.5, 0.0]), "o": np.array([0.1, 0.3]),
             "m": np.array([0.8, 0.6])}
    hand = difficulty(terms, (1.0, 2.0, 3.0, 4.0))
    # task 0: (1·0.2 + 2·0.5 + 3·0.1 + 4·0.8) / 10 = (0.2 + 1.0 + 0.3 + 3.2) / 10 = 0.47
    # task 1: (1·1.0 + 2·0.0 + 3·0.3 + 4·0.6) / 10 = (1.0 + 0.0 + 0.9 + 2.4) / 10 = 0.43
    assert hand == pytest.approx([0.47, 0.43])
    # each term moves D by its own weight: dropping δ·m would give 0.15 and 0.19
    assert difficulty(terms, (0.25, 0.25, 0.25, 0.25)) == pytest.approx([0.4, 0.475])
