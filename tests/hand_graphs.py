"""Hand-made road graphs for tests: nodes at given metre coordinates, two-way minor roads between them."""

from __future__ import annotations

import networkx as nx
import numpy as np

from unav_core.maps.graph import RoadGraph, graph_from_networkx


def hand_graph(nodes: dict[int, tuple[float, float]], roads: list[tuple[int, int]], city: str = "hand") -> RoadGraph:
    """A :class:`RoadGraph` with ``nodes`` (id → (x, y) metres) and a two-way minor road per pair in ``roads``."""
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for n, (x, y) in nodes.items():
        G.add_node(n, x=float(x), y=float(y))
    for u, v in roads:
        length = float(np.hypot(nodes[u][0] - nodes[v][0], nodes[u][1] - nodes[v][1]))
        G.add_edge(u, v, length=length, road_class="minor")
        G.add_edge(v, u, length=length, road_class="minor")
    return graph_from_networkx(G, city=city)
