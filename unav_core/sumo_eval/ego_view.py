"""The graph env's planner view of one closed-loop ego, computed from the live simulation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..maps.graph import RoadGraph


@dataclass
class EgoView:
    """The graph env's planner view (CONTRACTS: ``planner_state``, ``sensed_edge_cost``,
    ``free_flow_cost``) of one ego, computed from the live simulation; a batch of one env."""

    ego: Any
    """The :class:`~unav_core.sumo_eval.ego.Ego` viewed (it builds its own view, so it is not imported here)."""
    num_envs: int = field(default=1, init=False)

    @property
    def graph(self) -> RoadGraph:
        return self.ego.w.graph

    @property
    def vehicle_id(self) -> str:
        """The ego's SUMO vehicle id."""
        return self.ego.vid

    def planner_state(self) -> dict[str, np.ndarray]:
        """``node``, ``goal`` and ``time_s`` (on the traffic series' clock) of the ego."""
        ego = self.ego
        t = ego.w.ts.simulation.getTime() - ego.w.t_offset_s
        return {"node": np.array([ego.node]), "goal": np.array([ego.task.goal]), "time_s": np.array([t])}

    def sensed_edge_cost(self, i: int = 0) -> np.ndarray:
        """``(m,)`` live travel seconds (``length / max(live speed, min_speed)``), inf on the roads
        within ``sensor_range_m`` of the node (and its out-roads) where the ego senses an obstacle
        or a closure, and on roads that turned it back at this node."""
        self._check(i)
        ego = self.ego
        w, g = ego.w, ego.w.graph
        cost = g.edge_length / np.maximum(w.live.all_speeds(), w.env.min_speed_mps)
        x0, y0 = g.x[ego.node], g.y[ego.node]
        tail = g.edge_u
        near = np.flatnonzero(np.hypot(g.x[tail] - x0, g.y[tail] - y0) <= w.env.sensor_range_m)
        slots = ego.slot_edges[ego.slot_edges < g.n_edges]
        near = np.union1d(near, slots)
        obstacle, closed = ego._events_seen(near, w.ts.simulation.getTime())
        cost[near[obstacle | closed]] = np.inf
        cost[ego.slot_edges[ego.forced & (ego.slot_edges < g.n_edges)]] = np.inf
        return cost

    def free_flow_cost(self) -> np.ndarray:
        """``(m,)`` free-flow travel seconds."""
        return self.ego.w.graph.free_flow_time()

    def true_edge_cost(self, i: int, t_s: float, *, obstacles: bool = False) -> np.ndarray:
        """Not available: a live simulation does not know future travel times (the oracle needs them)."""
        raise NotImplementedError("true_edge_cost: the closed-loop SUMO run does not know future travel times; "
                                  "the oracle planner can only run in the graph env")

    def _check(self, i: int) -> None:
        if int(i) != 0:
            raise IndexError(f"the closed-loop view holds one ego (env 0), got env {i}")
