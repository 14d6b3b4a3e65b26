"""Shortest-route trees, route edges, bridges and bottleneck scores: hand-built graphs and a real crop."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hand_graphs import hand_graph as _graph
from scipy.sparse.csgraph import dijkstra

from unav_core.maps.graph import graph_from_networkx
from unav_core.maps.routes import (
    bottleneck_scores,
    bridge_edges,
    check_nodes,
    edges_between,
    route_edges,
    shortest_route_tree,
)


class Tree:
    """A bare route tree: only the first-edge table."""

    def __init__(self, next_edge: np.ndarray) -> None:
        self.next_edge = next_edge


def _edge(g, u, v):
    return int(np.flatnonzero((g.edge_u == u) & (g.edge_v == v))[0])


def test_edges_between_finds_each_road(erbil_crop):
    g = erbil_crop
    np.testing.assert_array_equal(edges_between(g, g.edge_u, g.edge_v), np.arange(g.n_edges))


def test_route_tree_and_routes_match_dijkstra_on_a_real_crop(erbil_crop):
    g = erbil_crop
    rng = np.random.default_rng(0)
    targets = rng.choice(g.n_nodes, size=5, replace=False)
    dist, next_edge = shortest_route_tree(g, targets)
    assert dist.shape == next_edge.shape == (5, g.n_nodes) and dist.dtype == np.float32
    forward = dijkstra(g.csr())  # all pairs, forward graph
    np.testing.assert_allclose(dist, forward[:, targets].T, rtol=1e-5)
    assert (next_edge[np.arange(5), targets] == -1).all()
    starts = rng.choice(g.n_nodes, size=40)
    rows = rng.integers(5, size=40)
    routes = route_edges(g, Tree(next_edge), starts, rows)
    for s, r, route in zip(starts, rows, routes):
        e = route[route >= 0]
        assert (route[len(e):] == -1).all()  # padding only at the end
        if s == targets[r]:
            assert len(e) == 0
            continue
        assert g.edge_u[e[0]] == s and g.edge_v[e[-1]] == targets[r]
        np.testing.assert_array_equal(g.edge_v[e[:-1]], g.edge_u[e[1:]])  # a connected walk
        assert g.edge_length[e].sum() == pytest.approx(forward[s, targets[r]], rel=1e-6)


def test_routes_on_a_line_and_no_hops():
    g = _graph({i: (100 * i, 0) for i in range(4)}, [(i, i + 1) for i in range(3)])
    _, next_edge = shortest_route_tree(g, np.array([3]))
    route = route_edges(g, Tree(next_edge), np.array([0, 3]), np.array([0, 0]))
    np.testing.assert_array_equal(route[0], [_edge(g, 0, 1), _edge(g, 1, 2), _edge(g, 2, 3)])
    np.testing.assert_array_equal(route[1], [-1, -1, -1])
    assert route_edges(g, Tree(next_edge), np.array([3]), np.array([0])).shape == (1, 0)


def test_bridges_and_bottleneck_scores():
    # two triangles joined by one road 2-3: the only way across is a bridge
    nodes = {0: (0, 0), 1: (0, 100), 2: (100, 50), 3: (300, 50), 4: (400, 0), 5: (400, 100)}
    g = _graph(nodes, [(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (4, 5), (5, 3)])
    br = bridge_edges(g)
    assert br.sum() == 2 and set(zip(g.edge_u[br], g.edge_v[br])) == {(2, 3), (3, 2)}
    _, next_edge = shortest_route_tree(g, np.array([4]))
    score = bottleneck_scores(g, Tree(next_edge), n_targets=1, bridges=br)
    assert score.min() >= 0 and score.max() == 1.0
    assert (score[br] == 1.0).all()
    # toward node 4: 3->4 carries the routes of 0, 1, 2, 3 (4 routes), 5->4 only node 5's
    assert score[_edge(g, 3, 4)] == 1.0 and score[_edge(g, 5, 4)] == pytest.approx(0.25)
    assert score[_edge(g, 4, 3)] == 0.0  # no route toward 4 leaves it
    # without bridges and targets beyond the tree: raw betweenness over the one target
    none = bottleneck_scores(g, Tree(next_edge), n_targets=9, bridges=np.zeros(g.n_edges, bool))
    assert none[_edge(g, 2, 3)] == pytest.approx(0.75)  # routes of 0, 1, 2 out of 4 on 3->4


def test_bad_inputs():
    g = _graph({0: (0, 0), 1: (100, 0)}, [(0, 1)])
    with pytest.raises(ValueError, match="target node 2 is not in the graph"):
        shortest_route_tree(g, np.array([2]))
    with pytest.raises(ValueError, match="start node -1 is not in the graph"):
        check_nodes(g, np.array([0, -1]), "start")
    G = nx.MultiDiGraph(crs="EPSG:32638")
    G.add_node(0, x=0.0, y=0.0)
    G.add_node(1, x=100.0, y=0.0)
    G.add_edge(0, 1, length=0.0, road_class="minor")
    G.add_edge(1, 0, length=100.0, road_class="minor")
    with pytest.raises(ValueError, match="edge lengths must be positive"):
        shortest_route_tree(graph_from_networkx(G, city="zero"), np.array([1]))
