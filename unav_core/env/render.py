"""Drawing a road network, a vehicle's route, obstacles, closures and the goal (matplotlib)."""

from __future__ import annotations

import numpy as np

from ..maps.graph import RoadGraph
from ..maps.routes import edges_between


def route_edges_of_nodes(graph: RoadGraph, nodes) -> np.ndarray:
    """Edges driven along a node sequence (repeated nodes, i.e. waits, are skipped)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    if len(nodes) < 2:
        return np.zeros(0, dtype=np.int64)
    moved = nodes[1:] != nodes[:-1]
    return edges_between(graph, nodes[:-1][moved], nodes[1:][moved]).astype(np.int64)


def draw_episode(ax, graph: RoadGraph, *, route_nodes=(), goal: int | None = None,
                 obstacle_edges=(), closed_edges=(), route_color: str = "#1f77b4",
                 route_label: str = "route", network: bool = True) -> None:
    """Draw the network (by road class), a route, obstacles (purple x), closures (black) and
    start/goal on ``ax``; call again with ``network=False`` to overlay another route."""
    # lazy: matplotlib is imported only when something is drawn
    from matplotlib.collections import LineCollection

    from ..maps.drawing import edge_segments, plot_network

    if network:
        plot_network(ax, graph)
    route = route_edges_of_nodes(graph, route_nodes)
    if len(route):
        ax.add_collection(LineCollection(edge_segments(graph, route), colors=route_color, linewidths=2.4,
                                         zorder=3, label=route_label))
    if len(closed_edges):
        ax.add_collection(LineCollection(edge_segments(graph, closed_edges), colors="black", linewidths=3.0,
                                         zorder=2, label="closed"))
    obstacle_edges = np.asarray(obstacle_edges, dtype=np.int64)
    if len(obstacle_edges):
        mx = (graph.x[graph.edge_u[obstacle_edges]] + graph.x[graph.edge_v[obstacle_edges]]) / 2
        my = (graph.y[graph.edge_u[obstacle_edges]] + graph.y[graph.edge_v[obstacle_edges]]) / 2
        ax.scatter(mx, my, s=16, c="#8e44ad", marker="x", zorder=4, label="obstacle")
    if len(route_nodes):
        s = int(route_nodes[0])
        ax.scatter([graph.x[s]], [graph.y[s]], s=50, c=route_color, edgecolors="black", zorder=5, label="start")
    if goal is not None:
        ax.scatter([graph.x[goal]], [graph.y[goal]], s=120, c="#27ae60", marker="*", edgecolors="black",
                   zorder=5, label="goal")


def figure_to_rgb(fig) -> np.ndarray:
    """``(H, W, 3)`` uint8 pixels of a matplotlib figure (Agg canvas)."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def render_env(core, i: int, route_nodes, *, size_in: float = 6.0, dpi: int = 100) -> np.ndarray:
    """RGB image of env ``i`` of a :class:`~unav_core.env.core.NavCore`: network, route so far,
    current obstacles and closures, goal."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size_in, size_in), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    obstacles, closed = core.events_now(i)
    v = core.vehicles
    draw_episode(ax, core.graph, route_nodes=route_nodes, goal=int(v.goal[i]), obstacle_edges=obstacles,
                 closed_edges=closed)
    ax.set_title(f"{core.graph.city}: step {int(v.steps[i])}, t = {v.time_s[i]:.0f} s")
    return figure_to_rgb(fig)
