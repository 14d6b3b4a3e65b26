"""Closed-loop evaluation inside SUMO: a policy drives an ego vehicle among simulated traffic.

The graph env replays recorded SUMO traffic; here the policy drives a vehicle inside a running
libsumo simulation of the city network (:func:`unav_core.traffic.sumo_network`) with the
background demand its traffic series was recorded with, and the events of the env's events model
realised in SUMO (obstacles as stopped vehicles, closures as closed lanes). SUMO does the car
following, traffic lights, right of way and the other vehicles; the policy chooses the next road
at every junction from the *same* observation the graph env gives it (built by the env's own
:class:`~unav_core.env.observation.ObservationBuilder` from live quantities), and planners get
the same planner view (``planner_state``, ``sensed_edge_cost``, ``free_flow_cost``). See
:mod:`unav_core.sumo_eval.ego` for how decisions, waits and turn-backs map onto SUMO and
:class:`ClosedLoopConfig` for the SUMO settings (collision detection included).

Collisions are SUMO's own: ``--collision.action warn`` (recorded, the evaluator removes the ego),
``--collision.check-junctions true``, ``--collision.mingap-factor 0`` (physical overlap only). SUMO's
car-following model keeps a safe gap by construction, so the env's stochastic collision
probability per obstacle type has no counterpart here: a SUMO vehicle meeting an obstacle stops
behind it or changes lane. The transfer gap shows what that difference does to each method.

Entry point: :func:`evaluate_closed_loop` (one row per policy and task; several policies share the
SUMO runs; notebook ``12_sumo_closed_loop``).
"""

from __future__ import annotations

from .closed_loop import ClosedLoopError, Policies, PolicyFactory, demand_routes, evaluate_closed_loop
from .config import EPISODE_COLUMNS, REASONS, ClosedLoopConfig
from .ego_view import EgoView

__all__ = ["EPISODE_COLUMNS", "REASONS", "ClosedLoopConfig", "ClosedLoopError", "EgoView", "Policies", "PolicyFactory",
           "demand_routes", "evaluate_closed_loop"]
