"""Drawing a road graph: one polyline per road, coloured by class or by a value per edge.

The primitives every map figure and the env's ``render()`` share; figures themselves live in
:mod:`unav_core.report.figures`.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from .graph import RoadGraph

CLASS_STYLE = {0: ("#c0392b", 1.6), 1: ("#e67e22", 1.0), 2: ("#7f8c8d", 0.35)}
"""Colour and line width per road class (highway, major, minor)."""


def _one_direction(graph: RoadGraph) -> np.ndarray:
    """Edge ids drawing every road once (one direction of each two-way road)."""
    rev = graph.reverse_edge
    return np.flatnonzero((rev < 0) | (np.arange(graph.n_edges) < rev))


def edge_segments(graph: RoadGraph, edges: np.ndarray | None = None) -> list[np.ndarray]:
    """Polylines (``(k, 2)`` arrays, metres) of ``edges`` (default: one direction of every road)."""
    if edges is None:
        edges = _one_direction(graph)
    off = graph.geom_offsets
    return [np.column_stack((graph.geom_x[off[e]:off[e + 1]], graph.geom_y[off[e]:off[e + 1]])) for e in edges]


def plot_network(ax: plt.Axes, graph: RoadGraph, *, edge_values: np.ndarray | None = None,
                 cmap: str = "RdYlGn", vmin: float = 0.0, vmax: float = 1.0,
                 title: str | None = None) -> LineCollection:
    """Draw ``graph`` on ``ax``, coloured by road class or by ``edge_values`` (one per edge).

    Returns the line collection (for a colour bar when ``edge_values`` is given).
    """
    edges = _one_direction(graph)
    order = edges[np.argsort(-graph.edge_class[edges], kind="stable")]  # minor roads first, highways on top
    segs = edge_segments(graph, order)
    if edge_values is None:
        colors = [CLASS_STYLE[int(c)][0] for c in graph.edge_class[order]]
        widths = [CLASS_STYLE[int(c)][1] for c in graph.edge_class[order]]
        lc = LineCollection(segs, colors=colors, linewidths=widths)
    else:
        widths = [CLASS_STYLE[int(c)][1] + 0.3 for c in graph.edge_class[order]]
        lc = LineCollection(segs, array=np.asarray(edge_values)[order], cmap=cmap, linewidths=widths)
        lc.set_clim(vmin, vmax)
    ax.add_collection(lc)
    ax.set_xlim(graph.x.min(), graph.x.max())
    ax.set_ylim(graph.y.min(), graph.y.max())
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return lc
