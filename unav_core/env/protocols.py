"""What a planner may ask of the world it drives in: the contract between planners and the two
places they drive — the graph env (:class:`~unav_core.env.NavVectorEnv`) and a live SUMO
simulation (:class:`unav_core.sumo_eval.ego_view.EgoView`)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..maps.graph import RoadGraph


@runtime_checkable
class PlannerView(Protocol):
    """The planner's view of the world: where each vehicle is, and edge costs as known to it.

    Planners of :mod:`unav_core.agents.astar` use ``planner_state`` and ``free_flow_cost``
    (A*), ``sensed_edge_cost`` (replanning A*); only the oracle also needs ``true_edge_cost``
    (the graph env has it; a live SUMO run does not).
    """

    graph: RoadGraph

    def planner_state(self) -> dict[str, np.ndarray]:
        """``node``, ``goal`` (node ids) and simulated ``time_s`` of every vehicle, ``(N,)`` each."""
        ...

    def free_flow_cost(self) -> np.ndarray:
        """``(m,)`` free-flow travel seconds of every edge."""
        ...

    def sensed_edge_cost(self, i: int = 0) -> np.ndarray:
        """``(m,)`` travel seconds as vehicle ``i`` senses them now (inf where it sees a blocked road)."""
        ...
