"""A* on the compiled road arrays, and the three classical planners of the comparison.

:class:`GraphSearch` runs A* directly on a :class:`~unav_core.graph.RoadGraph`'s CSR arrays
(``indptr``, ``edge_v``) with any non-negative edge costs. Its heuristic is the straight-line
distance to the goal times ``scale = min_e cost_e / chord_e`` (the cheapest cost per metre of
straight-line progress over all edges), so ``h(v) <= cost(path)`` for every path and every cost
vector: admissible and consistent. For free-flow times ``scale`` is about 1 / (max speed);
it is computed from the costs instead of assumed because OSM road lengths can be a hair
shorter than the chord between their end nodes (by 0.2 % on Erbil).

Planners (all ``act(obs, env) -> (N,) int`` over a batched env, see CONTRACTS):

* :class:`AStarPlanner` — the paper's A*: plans once per episode on the static map with
  free-flow times and follows the plan, blind to obstacles, closures and congestion.
* :class:`ReplanningAStar` — replans at every node with the costs the vehicle senses now
  (live congestion, +inf where it sees an obstacle or a closure): an honest classical baseline.
* :class:`OraclePlanner` — time-dependent shortest path on the *true* future travel times
  (earliest arrival, departure-time costs, waiting allowed): an upper bound on path
  efficiency, not a competitor.
"""

from __future__ import annotations

import math
from heapq import heappop, heappush

import numpy as np

from ..graph import RoadGraph


class NoPathError(ValueError):
    """No finite-cost path from the source to the target."""


class GraphSearch:
    """Shortest paths on a road graph's CSR arrays (A* with an admissible heuristic).

    Parameters
    ----------
    graph
        The compiled graph; its arrays are converted to Python lists once (the search loop
        runs in Python and list indexing is several times faster than numpy scalar access).
    """

    def __init__(self, graph: RoadGraph):
        self.graph = graph
        self._indptr = graph.indptr.tolist()
        self._head = graph.edge_v.tolist()
        self._x = graph.x.tolist()
        self._y = graph.y.tolist()
        self._chord = np.hypot(graph.x[graph.edge_v] - graph.x[graph.edge_u],
                               graph.y[graph.edge_v] - graph.y[graph.edge_u])

    def heuristic_scale(self, cost: np.ndarray) -> float:
        """Return ``min_e cost_e / chord_e`` over edges with a positive chord: h = scale · distance."""
        cost = np.asarray(cost, dtype=float)
        if cost.shape != self._chord.shape:
            raise ValueError(f"cost has shape {cost.shape}, expected ({self._chord.size},) one per edge")
        if np.isnan(cost).any() or (cost < 0).any():
            raise ValueError("edge costs must be non-negative numbers (inf for a closed edge)")
        pos = self._chord > 0
        return float(np.min(cost[pos] / self._chord[pos])) if pos.any() else 0.0

    def shortest_path(self, source: int, target: int, cost: np.ndarray | list[float], *,
                      scale: float | None = None) -> tuple[float, list[int]]:
        """Return ``(cost, edge ids)`` of a least-cost path from ``source`` to ``target``.

        Parameters
        ----------
        cost
            Per-edge cost (``inf`` = impassable). A Python list avoids a conversion per call.
        scale
            Heuristic scale from :meth:`heuristic_scale` for these costs (computed if omitted);
            ``0`` gives Dijkstra.

        Raises
        ------
        NoPathError
            If every path has infinite cost.
        """
        n = len(self._x)
        if not (0 <= source < n and 0 <= target < n):
            raise ValueError(f"nodes must be in [0, {n}), got source={source}, target={target}")
        if scale is None:
            scale = self.heuristic_scale(cost)
        w = cost.tolist() if isinstance(cost, np.ndarray) else cost
        cost_to, edge_in = _astar(self._indptr, self._head, w, self._x, self._y, source, target, scale)
        if target not in edge_in:
            raise NoPathError(f"no passable path from node {source} to node {target} in {self.graph.city}")
        path = []
        v = target
        while v != source:
            e = edge_in[v]
            path.append(e)
            v = self._tail(e)
        path.reverse()
        return cost_to, path

    def _tail(self, e: int) -> int:
        return int(self.graph.edge_u[e])


def _astar(indptr, head, w, x, y, source, target, scale):
    """A* core on lists; returns (cost to target, {node: edge it was reached by})."""
    tx, ty = x[target], y[target]
    hypot = math.hypot
    g = {source: 0.0}
    edge_in = {source: -1}
    heap = [(scale * hypot(x[source] - tx, y[source] - ty), 0.0, source)]
    inf = math.inf
    while heap:
        _, gu, u = heappop(heap)
        if u == target:
            return gu, edge_in
        if gu > g[u]:
            continue  # stale entry (the heuristic is consistent, so u was settled cheaper)
        for e in range(indptr[u], indptr[u + 1]):
            nd = gu + w[e]
            v = head[e]
            if nd < g.get(v, inf):
                g[v] = nd
                edge_in[v] = e
                heappush(heap, (nd + scale * hypot(x[v] - tx, y[v] - ty), nd, v))
    return inf, edge_in
