"""Compiled RoadGraph: real properties of a real city, array consistency, caching."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from unav_core.maps.graph import RoadGraph, graph_from_networkx, load_city_graph
from unav_core.maps.sources import haversine_m


@pytest.fixture(scope="module")
def mosul() -> RoadGraph:
    """Mosul's full 5 km study core."""
    graph, _ = load_city_graph("mosul")
    return graph


def test_real_city_size_and_connectivity(mosul):
    # the shared README: about 9.7k nodes within 5 km of Mosul's centre
    assert 7_000 < mosul.n_nodes < 12_000
    assert 1.3 < mosul.n_edges / mosul.n_nodes < 4.0
    n_comp, _ = connected_components(mosul.csr(), directed=True, connection="strong")
    assert n_comp == 1


def test_lengths_positive_and_not_shorter_than_the_chord(mosul):
    g = mosul
    assert (g.edge_length > 0).all()
    chord = np.hypot(g.x[g.edge_v] - g.x[g.edge_u], g.y[g.edge_v] - g.y[g.edge_u])
    # lengths are great-circle metres on a sphere, chords are UTM metres on the ellipsoid:
    # the two scales differ by < 0.5 % at these latitudes
    assert (g.edge_length >= chord * 0.995).all()
    geo = haversine_m(g.lat[g.edge_u], g.lon[g.edge_u], g.lat[g.edge_v], g.lon[g.edge_v])
    assert np.allclose(geo, chord, rtol=5e-3, atol=0.5)
    straight = (g.geom_offsets[1:] - g.geom_offsets[:-1]) == 2
    assert np.allclose(g.edge_length[straight], chord[straight], rtol=5e-3)


def test_out_neighbour_table_matches_csr(mosul):
    g = mosul
    deg = np.diff(g.indptr)
    for u in range(0, g.n_nodes, 7):
        row = g.out_edges[u]
        assert (row[: deg[u]] == np.arange(g.indptr[u], g.indptr[u + 1])).all()
        assert (row[deg[u]:] == -1).all()
        assert (g.edge_u[row[: deg[u]]] == u).all()
        assert (np.diff(g.edge_heading[row[: deg[u]]]) >= 0).all()
    assert g.max_out_degree == deg.max()
    twin = g.reverse_edge[g.reverse_edge >= 0]
    has = np.flatnonzero(g.reverse_edge >= 0)
    assert (g.edge_u[twin] == g.edge_v[has]).all() and (g.edge_v[twin] == g.edge_u[has]).all()


def test_attributes_follow_the_documented_class_mapping(mosul):
    kmh = np.round(mosul.edge_speed * 3.6)
    assert set(zip(mosul.edge_class.tolist(), kmh.tolist(), mosul.edge_lanes.tolist())) <= {
        (0, 80, 3), (1, 50, 2), (2, 30, 1)}
    assert (mosul.edge_class == 2).mean() > 0.5  # local streets dominate a city core
    assert mosul.is_intersection.sum() > 0.5 * mosul.n_nodes


def test_cache_hit_returns_identical_arrays(erbil_crop):
    again, report = load_city_graph("erbil", radius_m=1500.0)
    assert report.cache_hit
    for name in ("x", "edge_u", "edge_v", "edge_length", "out_edges", "edge_name"):
        assert np.array_equal(getattr(again, name), getattr(erbil_crop, name))


def test_compile_hand_built_graph():
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for n, (x, y) in enumerate([(0, 0), (100, 0), (0, 100), (-100, 0)]):
        G.add_node(n, x=float(x), y=float(y))
    for v in (1, 2, 3):
        G.add_edge(0, v, length=100.0, road_class="minor")
        G.add_edge(v, 0, length=100.0, road_class="minor")
    G.add_edge(0, 1, length=150.0, road_class="major")  # parallel, longer: dropped
    G.add_edge(2, 2, length=5.0, road_class="minor")  # self-loop: dropped
    g = graph_from_networkx(G, city="tiny")
    assert g.n_edges == 6
    out = g.out_edges[0][:3]
    # headings sorted counter-clockwise from east: east (0), north (pi/2), west (pi)
    assert g.edge_v[out].tolist() == [1, 2, 3]
    assert g.edge_class[out].tolist() == [2, 2, 2]
    assert g.degree.tolist() == [3, 1, 1, 1]


def test_radius_must_be_positive():
    with pytest.raises(ValueError, match="radius_m must be positive"):
        load_city_graph("erbil", radius_m=0)
