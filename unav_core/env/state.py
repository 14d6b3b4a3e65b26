"""The named state of :class:`~unav_core.env.core.NavCore`: its read-only lookup tables and its per-vehicle arrays.

Shapes use ``m`` (edges), ``n`` (nodes), ``N`` (vehicles), ``K`` (road slots,
``EnvConfig.max_actions_roads``), ``C`` (closures per episode, ``len(EnvConfig.route_closure_at)``),
``T`` (traffic intervals), ``R`` (event realisations), ``L`` (distinct traffic series of the world)
and ``V`` (distinct event timelines). Edge id ``m`` is the *padding edge* (an empty slot, or the
wait action): every table has a zero entry for it, so a lookup needs no branch.

The time-varying tables are flat, so that a lookup for all vehicles is one ``take``:
``travel_time`` and ``congestion`` at ``(series * T + interval) * (m + 1) + edge`` and
``event_code`` at ``((timeline * R + realisation) * T + interval) * (m + 1) + edge``
(:meth:`CoreTables.traffic_row`, :meth:`CoreTables.event_row`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..tasks.scenario_types import SCENARIOS
from .config import EnvConfig
from .observation import ObservationBuilder
from .world import NavWorld

OBSTACLE_BITS = 7
"""Low 3 bits of an event code: the obstacle type on the edge (0 none)."""
CLOSED_BIT = 8
"""Bit 3 of an event code: the edge is closed."""


@dataclass(frozen=True, eq=False)
class CoreTables:
    """Lookup tables of the core on one world and settings; read-only, shared by every core built
    on them (:func:`core_tables` caches them in :attr:`NavWorld.table_cache`)."""

    builder: ObservationBuilder
    """Static road features and the assembly of the observation dict."""
    pad_edge: int
    """``m``: the id of the padding edge."""
    n_intervals: int
    """``T``: traffic intervals of the recorded horizon."""
    n_realisations: int
    """``R``: seeded realisations of the events model."""
    interval_s: float
    """Seconds per traffic interval (also the duration of a wait)."""
    edge_length: np.ndarray
    """``(m + 1,)`` float64 road length in metres (0 for the padding edge)."""
    edge_end: np.ndarray
    """``(m + 1,)`` int64 end node of each road (−2 for the padding edge: never a node, never ``prev_node``)."""
    heading_cos: np.ndarray
    """``(m + 1,)`` float32 cosine of each road's heading (0 for the padding edge)."""
    heading_sin: np.ndarray
    """``(m + 1,)`` float32 sine of each road's heading (0 for the padding edge)."""
    node_x: np.ndarray
    """``(n,)`` node east coordinate in metres, centred on the graph's mean."""
    node_y: np.ndarray
    """``(n,)`` node north coordinate in metres, centred on the graph's mean."""
    tail_x: np.ndarray
    """``(m,)`` centred east coordinate of each road's start node (for the sensor range)."""
    tail_y: np.ndarray
    """``(m,)`` centred north coordinate of each road's start node."""
    travel_time: np.ndarray
    """``(L · T · (m + 1),)`` float32 seconds to drive each road entered in each interval:
    ``edge_length / max(speed, min_speed_mps)`` of the recorded series."""
    congestion: np.ndarray
    """``(L · T · (m + 1),)`` float32 recorded / free-flow speed, in ``[0, 1]``."""
    event_code: np.ndarray
    """``(V · R · T · (m + 1),)`` int8 obstacle type (:data:`OBSTACLE_BITS`) | closure (:data:`CLOSED_BIT`)."""
    collision_prob: np.ndarray
    """``(V, 8)`` probability that entering a road with obstacle code ``k`` of timeline ``v`` collides."""
    task_step_limit: np.ndarray
    """``(n_tasks,)`` int64 step limit ``max(min_step_limit, ceil(step_limit_factor · hops))``."""
    goal_distance: np.ndarray
    """``(n_goals · n,)`` d_geo: shortest-path metres from each node to each pooled goal, flat
    (``tasks.dist_to_goal``)."""
    next_edge: np.ndarray
    """``(n_goals · n,)`` next road on the shortest route from each node to each pooled goal
    (−1 at the goal), flat (``tasks.next_edge``)."""
    scenario_route_closures: np.ndarray
    """``(n_scenarios,)`` bool: the scenario has the env place closures on the route ahead."""

    @property
    def edges_per_row(self) -> int:
        """``m + 1``: entries per (series or timeline, interval) row of a flat table."""
        return self.pad_edge + 1

    def traffic_row(self, series: np.ndarray, interval: np.ndarray) -> np.ndarray:
        """Flat index of edge 0 of ``travel_time`` / ``congestion`` for traffic ``series`` in ``interval``."""
        return (series * self.n_intervals + interval) * self.edges_per_row

    def event_row(self, timeline: np.ndarray, realisation: np.ndarray, interval: np.ndarray) -> np.ndarray:
        """Flat index of edge 0 of ``event_code`` for an event ``timeline``'s ``realisation`` in ``interval``."""
        return ((timeline * self.n_realisations + realisation) * self.n_intervals + interval) * self.edges_per_row


def core_tables(world: NavWorld, config: EnvConfig) -> CoreTables:
    """The lookup tables of ``world`` under ``config``, built once per world and the settings they use."""
    key = config  # the observation builder reads the whole config (scales, position, local map)
    if key not in world.table_cache:
        world.table_cache[key] = _build_tables(world, config)
    return world.table_cache[key]


def _build_tables(world: NavWorld, config: EnvConfig) -> CoreTables:
    g = world.graph
    builder = ObservationBuilder(g, config)
    pad = np.zeros((world.n_intervals, 1))
    travel = np.concatenate([np.concatenate(
        [g.edge_length[None, :] / np.maximum(ts.speed, config.min_speed_mps), pad], axis=1) for ts in world.traffic])
    congestion = np.concatenate([np.concatenate([ts.congestion(g.edge_speed), pad], axis=1) for ts in world.traffic])
    code = np.concatenate([
        np.pad(np.asarray(ev.obstacle, np.int8) | (np.asarray(ev.closed, np.int8) * CLOSED_BIT),
               ((0, 0), (0, 0), (0, 1))) for ev in world.events])
    collision_prob = np.zeros((len(world.events), OBSTACLE_BITS + 1))
    for i, ev in enumerate(world.events):
        collision_prob[i, :len(ev.collision_prob)] = ev.collision_prob
    heading = np.ascontiguousarray(builder.geo[:, :2].T)
    arrays = {
        "edge_length": np.append(g.edge_length, 0.0), "edge_end": builder.edge_v.copy(),
        "heading_cos": heading[0], "heading_sin": heading[1], "node_x": builder.x.copy(), "node_y": builder.y.copy(),
        "tail_x": builder.x[g.edge_u], "tail_y": builder.y[g.edge_u],
        "travel_time": travel.astype(np.float32).ravel(), "congestion": congestion.astype(np.float32).ravel(),
        "event_code": code.ravel(), "collision_prob": collision_prob,
        "task_step_limit": np.maximum(config.min_step_limit,
                                      np.ceil(config.step_limit_factor * world.tasks.hops)).astype(np.int64),
        "goal_distance": world.tasks.dist_to_goal.reshape(-1), "next_edge": world.tasks.next_edge.reshape(-1),
        "scenario_route_closures": np.array([s.route_closures for s in SCENARIOS]),
    }
    for arr in arrays.values():
        arr.setflags(write=False)
    return CoreTables(builder=builder, pad_edge=g.n_edges, n_intervals=world.n_intervals,
                      n_realisations=world.n_realisations, interval_s=world.interval_s, **arrays)


@dataclass(frozen=True, eq=False)
class Vehicles:
    """Per-vehicle arrays of the core, updated in place (row ``i`` is env ``i``); what a checkpoint saves."""

    node: np.ndarray
    """``(N,)`` int64 node the vehicle is at."""
    prev_node: np.ndarray
    """``(N,)`` int64 node it came from on its last road (−1 before the first road)."""
    goal: np.ndarray
    """``(N,)`` int64 goal node of the episode."""
    goal_index: np.ndarray
    """``(N,)`` int64 row of the goal in the task set's goal pool (``tasks.goal_index``)."""
    task: np.ndarray
    """``(N,)`` int64 task index of the episode."""
    task_level: np.ndarray
    """``(N,)`` int64 curriculum difficulty level of the task."""
    scenario: np.ndarray
    """``(N,)`` int64 scenario code of the task."""
    traffic_series: np.ndarray
    """``(N,)`` int64 index into ``world.traffic`` of the scenario's recorded series."""
    event_timeline: np.ndarray
    """``(N,)`` int64 index into ``world.events`` of the scenario's event timeline."""
    realisation: np.ndarray
    """``(N,)`` int64 realisation of the events model drawn for the episode."""
    episode_id: np.ndarray
    """``(N,)`` int64 running episode number (seeds the sensor-miss hash)."""
    step_limit: np.ndarray
    """``(N,)`` int64 steps after which the episode is truncated."""
    steps: np.ndarray
    """``(N,)`` int64 steps taken in the episode."""
    waits: np.ndarray
    """``(N,)`` int64 wait actions taken in the episode."""
    time_s: np.ndarray
    """``(N,)`` float64 simulated time in seconds."""
    start_time_s: np.ndarray
    """``(N,)`` float64 simulated time at the episode's start."""
    episode_return: np.ndarray
    """``(N,)`` float64 sum of the episode's rewards."""
    path_m: np.ndarray
    """``(N,)`` float64 metres driven in the episode."""
    speed_mps: np.ndarray
    """``(N,)`` float64 mean speed on the last road (0 after a wait or a turn-back)."""
    heading_cos: np.ndarray
    """``(N,)`` float32 cosine of the last road's heading (0 before the first road)."""
    heading_sin: np.ndarray
    """``(N,)`` float32 sine of the last road's heading."""
    has_heading: np.ndarray
    """``(N,)`` bool: a road was driven in the episode (the turn term needs a previous heading)."""
    last_wait: np.ndarray
    """``(N,)`` bool: the last action was wait."""
    goal_distance_m: np.ndarray
    """``(N,)`` float64 d_geo of the current node to the goal."""
    event_row: np.ndarray
    """``(N,)`` int64 :meth:`CoreTables.event_row` at the last observation (a road is entered at that time)."""
    traffic_row: np.ndarray
    """``(N,)`` int64 :meth:`CoreTables.traffic_row` at the last observation."""
    slot_edge: np.ndarray
    """``(N, K)`` int64 road in each slot of the current node (padding edge for empty slots)."""
    action_mask: np.ndarray
    """``(N, K + 1)`` bool actions allowed now (the last column is wait)."""
    turned_back: np.ndarray
    """``(N, K)`` bool slots the vehicle was turned back from at this node (shown closed until it leaves)."""
    closure_edge: np.ndarray
    """``(N, C)`` int64 road of each env-placed closure (padding edge while none is placed)."""
    closure_until_s: np.ndarray
    """``(N, C)`` float64 time each env-placed closure ends."""
    closure_step: np.ndarray
    """``(N, C)`` int64 step at which each closure is placed (−1 outside the ``road_closures`` scenario)."""
    closure_last_end_s: np.ndarray
    """``(N,)`` float64 latest end time of the episode's placed closures."""
    closure_next_step: np.ndarray
    """``(N,)`` int64 next step at which a closure is placed (−1 for none)."""
    visited: np.ndarray
    """``(N, n)`` bool nodes visited in the episode (``(N, 0)`` without ``EnvConfig.observe_visited``)."""

    @classmethod
    def zeros(cls, num_envs: int, n_slots: int, n_closures: int, pad_edge: int, visited_nodes: int = 0) -> Vehicles:
        """The arrays of ``num_envs`` vehicles before their first episode (``visited_nodes``: the
        graph's node count where visits are tracked, else 0)."""
        N, K, C = num_envs, n_slots, n_closures
        shapes = {"slot_edge": (N, K), "action_mask": (N, K + 1), "turned_back": (N, K),
                  "closure_edge": (N, C), "closure_until_s": (N, C), "closure_step": (N, C),
                  "visited": (N, visited_nodes)}
        fill = {"slot_edge": pad_edge, "closure_edge": pad_edge, "closure_step": -1, "closure_next_step": -1}
        dtypes = {"heading_cos": np.float32, "heading_sin": np.float32, "has_heading": bool, "last_wait": bool,
                  "action_mask": bool, "turned_back": bool, "visited": bool}
        floats = {"time_s", "start_time_s", "episode_return", "path_m", "speed_mps", "goal_distance_m",
                  "closure_until_s", "closure_last_end_s"}
        return cls(**{f.name: np.full(shapes.get(f.name, (N,)), fill.get(f.name, 0),
                                      dtype=dtypes.get(f.name, np.float64 if f.name in floats else np.int64))
                      for f in fields(cls)})

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field by name (the arrays themselves, not copies)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}
