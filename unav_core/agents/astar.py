"""A* on the compiled road arrays, and the three classical planners of the comparison.

:class:`GraphSearch` runs A* directly on a :class:`~unav_core.maps.graph.RoadGraph`'s CSR arrays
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

from ..env.protocols import PlannerView
from ..maps.graph import RoadGraph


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
def _walk_back(tail, edge_in, source, target):  # pragma: no cover - compiled
    """Edge ids of the search tree's path from ``source`` to ``target``, in driving order."""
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
    return path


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
    return g[target], _walk_back(tail, edge_in, source, target)


@njit(cache=True)
def _earliest_arrival(indptr, tail, head, table, t_start, interval, b0, final, source,
                      target):  # pragma: no cover - compiled
    """Time-dependent Dijkstra: departure-time costs ``table[bin - b0, e]``.

    Returns (arrival time, path edges, needs_more_bins). Bins past the table's end use its
    last row, which is exact only when ``final`` (the table reaches the recorded horizon).
    """
    nb = table.shape[0]
    arrival = np.full(indptr.size - 1, np.inf)
    edge_in = np.full(indptr.size - 1, -1, dtype=np.int64)
    arrival[source] = t_start
    heap = [(t_start, source)]
    more = False
    found = False
    while len(heap) > 0:
        tu, u = heapq.heappop(heap)
        if u == target:
            found = True
            break
        if tu > arrival[u]:
            continue
        b = int(tu // interval) - b0
        if b >= nb:
            if not final:
                more = True
                break
            b = nb - 1
        for e in range(indptr[u], indptr[u + 1]):
            ta = tu + table[b, e]
            v = head[e]
            if ta < arrival[v]:
                arrival[v] = ta
                edge_in[v] = e
                heapq.heappush(heap, (ta, v))
    if not found:
        return np.inf, np.empty(0, dtype=np.int64), more
    return arrival[target], _walk_back(tail, edge_in, source, target), more


class _Planner:
    """Shared bookkeeping: one plan (edge list) per env, dropped when its episode ends."""

    def __init__(self, graph: RoadGraph):
        self.graph = graph
        self.search = GraphSearch(graph)
        self._plans: list[list[int]] = []

    def reset(self, num_envs: int) -> None:
        """Forget every plan (new episodes in all ``num_envs`` envs)."""
        self._plans = [[] for _ in range(num_envs)]

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """Drop the plans of envs whose episode ended (they start a new task)."""
        for i in np.flatnonzero(np.logical_or(terminated, truncated)):
            self._plans[i] = []

    def act(self, obs: dict[str, np.ndarray], env: PlannerView) -> np.ndarray:
        """One action per env: the slot of the next planned road, or wait (the last action)."""
        mask = np.asarray(obs["action_mask"]) > 0.5
        n, wait = mask.shape[0], mask.shape[1] - 1
        if len(self._plans) != n:
            self.reset(n)
        state = env.planner_state()
        actions = np.full(n, wait, dtype=np.int64)
        indptr = self.graph.indptr
        for i in range(n):
            node, goal = int(state["node"][i]), int(state["goal"][i])
            edge = self._next_edge(i, node, goal, float(state["time_s"][i]), mask[i], env)
            if edge >= 0:
                slot = edge - int(indptr[node])
                if mask[i, slot]:
                    actions[i] = slot
        return actions

    def _next_edge(self, i: int, node: int, goal: int, time_s: float, mask: np.ndarray, env) -> int:
        raise NotImplementedError


class AStarPlanner(_Planner):
    """The paper's A*: one plan per episode on free-flow travel times, followed blindly.

    It replans (still on free-flow times) only when the vehicle is not where its plan says
    — after being turned back by a closed road — or when the planned road is masked at the
    current node (sensed closed), with that node's masked roads removed; with no plan left it
    waits. Obstacles and congestion never enter its costs: its collisions come from that.
    """

    def __init__(self, graph: RoadGraph):
        super().__init__(graph)
        self._cost = graph.free_flow_time()
        self._scale = self.search.heuristic_scale(self._cost)

    def _next_edge(self, i, node, goal, time_s, mask, env) -> int:
        plan = self._plans[i]
        indptr = self.graph.indptr
        if plan and int(self.graph.edge_u[plan[0]]) == node and mask[plan[0] - indptr[node]]:
            return plan.pop(0)
        cost = self._cost
        if plan and int(self.graph.edge_u[plan[0]]) == node:  # planned road sensed closed here
            cost = cost.copy()
            blocked = np.arange(indptr[node], indptr[node + 1])[~mask[:indptr[node + 1] - indptr[node]]]
            cost[blocked] = np.inf
        try:
            _, path = self.search.shortest_path(node, goal, cost, scale=self._scale)
        except NoPathError:
            self._plans[i] = []
            return -1
        self._plans[i] = path.tolist()
        return self._plans[i].pop(0) if self._plans[i] else -1


class ReplanningAStar(_Planner):
    """A* replanned at every node on the costs the vehicle senses now.

    Costs: live congestion travel times on every road, +inf on roads where the sensor sees an
    obstacle or a closure (``env.sensed_edge_cost``); it waits when no passable route is left.
    """

    def _next_edge(self, i, node, goal, time_s, mask, env) -> int:
        try:
            _, path = self.search.shortest_path(node, goal, env.sensed_edge_cost(i))
        except NoPathError:
            return -1
        return int(path[0]) if path.size else -1


class OraclePlanner(_Planner):
    """Upper bound on path efficiency: earliest arrival on the true future travel times.

    At every node it solves the time-dependent shortest path (departure-time travel time of
    each road from ``env.true_edge_cost``; roads closed or holding an obstacle at the
    departure time are impassable) over the traffic intervals ahead and takes the first road.
    It knows the future but cannot change it: a bound, not a competitor.
    """

    def _next_edge(self, i, node, goal, time_s, mask, env) -> int:
        g = self.graph
        interval, n_bins = float(env.world.interval_s), int(env.world.n_intervals)
        b0 = min(int(time_s // interval), n_bins - 1)
        nb = 8
        while True:
            last = min(b0 + nb, n_bins)
            table = np.stack([env.true_edge_cost(i, max(b * interval, time_s), obstacles=True)
                              for b in range(b0, last)])
            arrival, path, more = _earliest_arrival(g.indptr, g.edge_u, g.edge_v, table, time_s, interval, b0,
                                                    last >= n_bins, node, goal)
            if not more:
                break
            nb *= 2
        return int(path[0]) if np.isfinite(arrival) and path.size else -1
