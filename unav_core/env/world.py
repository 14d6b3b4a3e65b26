"""What the env simulates: graph, tasks, and per-scenario SUMO traffic and events."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..maps.graph import RoadGraph
from ..tasks.scenario_types import SCENARIOS
from ..tasks.tasksets import TaskSet
from ..traffic import TrafficSeries
from ..traffic.events import OBSTACLE_TYPES, EventTimeline


def no_events(traffic: TrafficSeries, *, realisations: int = 1) -> EventTimeline:
    """An event timeline with no obstacles and no closures over ``traffic``'s intervals
    (the explicit "no events" condition for hand-built graphs and ablations)."""
    shape = (realisations, traffic.n_intervals, traffic.speed.shape[1])
    return EventTimeline(traffic.interval_s, np.zeros(shape, np.int8), np.zeros(shape, bool),
                         np.zeros(len(OBSTACLE_TYPES)))


class NavWorld:
    """Everything the env simulates: graph, tasks, and per-scenario traffic and events.

    Parameters
    ----------
    graph, tasks
        The road graph and its task set (built on that graph).
    traffic
        One :class:`TrafficSeries` for every scenario, or a mapping from traffic level
        (``"offpeak"``, ``"peak"``) to series; each scenario uses its ``traffic_level``.
    events
        One :class:`EventTimeline` for every scenario, or a mapping from scenario key to
        timeline (all scenarios the tasks use must be present).

    Raises
    ------
    ValueError
        If shapes or intervals disagree, or a scenario used by the tasks lacks traffic/events.
    """

    def __init__(self, graph: RoadGraph, tasks: TaskSet, *,
                 traffic: TrafficSeries | Mapping[str, TrafficSeries],
                 events: EventTimeline | Mapping[str, EventTimeline]) -> None:
        self.graph, self.tasks = graph, tasks
        m = graph.n_edges
        if tasks.dist_to_goal.shape[1] != graph.n_nodes:
            raise ValueError(f"task set of {tasks.city!r} has {tasks.dist_to_goal.shape[1]} nodes but the graph "
                             f"of {graph.city!r} has {graph.n_nodes}: build the tasks on this graph")
        used = set(np.unique(tasks.scenario).tolist())
        t_list: list[TrafficSeries] = []
        e_list: list[EventTimeline] = []
        self.scenario_traffic = np.zeros(len(SCENARIOS), dtype=np.int64)
        self.scenario_events = np.zeros(len(SCENARIOS), dtype=np.int64)
        for code, sc in enumerate(SCENARIOS):
            ts = traffic if isinstance(traffic, TrafficSeries) else traffic.get(sc.traffic_level)
            ev = events if isinstance(events, EventTimeline) else events.get(sc.key)
            if ts is None or ev is None:
                if code in used:
                    raise ValueError(f"{graph.city}: tasks use scenario {sc.key!r} but no "
                                     f"{'traffic level ' + repr(sc.traffic_level) if ts is None else 'events'} "
                                     "was given for it")
                continue
            self.scenario_traffic[code] = _index_of(t_list, ts)
            self.scenario_events[code] = _index_of(e_list, ev)
        self.interval_s = float(t_list[0].interval_s)
        T = t_list[0].n_intervals
        for ts in t_list:
            if ts.speed.shape != (T, m) or ts.interval_s != self.interval_s:
                raise ValueError(f"{graph.city}: traffic series {ts.level!r} has shape {ts.speed.shape} and interval "
                                 f"{ts.interval_s} s; expected {(T, m)} and {self.interval_s} s")
            if not np.all(np.isfinite(ts.speed)) or np.any(ts.speed < 0):
                raise ValueError(f"{graph.city}: traffic series {ts.level!r} has non-finite or negative speeds")
        R = e_list[0].n_realisations
        for ev in e_list:
            if ev.obstacle.shape != (R, T, m) or ev.closed.shape != (R, T, m) or ev.interval_s != self.interval_s:
                raise ValueError(f"{graph.city}: event timeline of shape {ev.obstacle.shape}, interval "
                                 f"{ev.interval_s} s does not match the traffic ({(R, T, m)}, {self.interval_s} s)")
            cp = np.asarray(ev.collision_prob)
            if not np.all(np.isfinite(cp)) or np.any((cp < 0) | (cp > 1)):
                raise ValueError(f"{graph.city}: collision probabilities must be in [0, 1], got {cp.tolist()}")
        self.n_intervals, self.n_realisations = T, R
        self.table_cache: dict[tuple, dict[str, np.ndarray]] = {}
        """Lookup tables of the env cores on this world, by the settings they depend on."""
        self.traffic = tuple(t_list)
        self.events = tuple(e_list)
        self._given = (traffic, events)

    def with_tasks(self, tasks: TaskSet) -> NavWorld:
        """The same graph, traffic and events with another task set (e.g. ``tasks.reweighted(...)``)."""
        traffic, events = self._given
        return NavWorld(self.graph, tasks, traffic=traffic, events=events)


def _index_of(items: list, obj) -> int:
    for i, x in enumerate(items):
        if x is obj:
            return i
    items.append(obj)
    return len(items) - 1
