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

import heapq
import math

import numpy as np
from numba import njit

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

    def shortest_path(self, source: int, target: int, cost: np.ndarray, *,
                      scale: float | None = None) -> tuple[float, np.ndarray]:
        """Return ``(cost, edge ids)`` of a least-cost path from ``source`` to ``target``.

        Parameters
        ----------
        cost
            ``(m,)`` non-negative per-edge cost, ``inf`` = impassable.
        scale
            Heuristic scale from :meth:`heuristic_scale` for these costs (computed, O(m), if
            omitted; pass it when querying the same costs many times); ``0`` gives Dijkstra.

        Raises
        ------
        NoPathError
            If every path has infinite cost.
        """
        n = self.graph.n_nodes
        if not (0 <= source < n and 0 <= target < n):
            raise ValueError(f"nodes must be in [0, {n}), got source={source}, target={target}")
        if scale is None:
            scale = self.heuristic_scale(cost)
        g = self.graph
        total, path = _astar(g.indptr, g.edge_u, g.edge_v, np.asarray(cost, dtype=np.float64), g.x, g.y,
                             int(source), int(target), float(scale))
        if not np.isfinite(total):
            raise NoPathError(f"no passable path from node {source} to node {target} in {g.city}")
        return float(total), path


@njit(cache=True)
def _astar(indptr, tail, head, w, x, y, source, target, scale):  # pragma: no cover - compiled
    """A* core: returns (cost to target, edge ids of the path); cost inf if unreachable."""
    tx, ty = x[target], y[target]
    g = np.full(x.size, np.inf)
    edge_in = np.full(x.size, -1, dtype=np.int64)
    g[source] = 0.0
    heap = [(scale * math.hypot(x[source] - tx, y[source] - ty), 0.0, source)]
    found = False
    while len(heap) > 0:
        _, gu, u = heapq.heappop(heap)
        if u == target:
            found = True
            break
        if gu > g[u]:
            continue  # stale entry: u was already settled cheaper (the heuristic is consistent)
        for e in range(indptr[u], indptr[u + 1]):
            nd = gu + w[e]
            v = head[e]
            if nd < g[v]:
                g[v] = nd
                edge_in[v] = e
                heapq.heappush(heap, (nd + scale * math.hypot(x[v] - tx, y[v] - ty), nd, v))
    if not found:
        return np.inf, np.empty(0, dtype=np.int64)
    n_edges = 0
    v = target
    while v != source:
        n_edges += 1
        v = tail[edge_in[v]]
    path = np.empty(n_edges, dtype=np.int64)
    v = target
    for i in range(n_edges - 1, -1, -1):
        path[i] = edge_in[v]
        v = tail[edge_in[v]]
    return g[target], path
