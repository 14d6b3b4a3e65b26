"""What the env simulates: graph, tasks, and per-scenario SUMO traffic and events."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from ..maps.graph import RoadGraph
from ..tasks.difficulty import DifficultyConfig, event_occupancy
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


def load_world(city: str, *, radius_m: float | None = None, profile: str = "quick", seed: int = 0,
               difficulty: DifficultyConfig | None = None) -> NavWorld:
    """Build the world of ``city``: graph, SUMO traffic per level, events per scenario, tasks.

    Uses :func:`unav_core.traffic.load_traffic` (both levels, ``profile.sumo_seconds``),
    :func:`unav_core.traffic.events.sample_events` (per scenario, with its rate multipliers) and
    :func:`unav_core.tasks.scenarios.load_task_set` (``profile.n_tasks``, ``profile.n_eval_tasks``);
    all cached on disk. ``radius_m`` defaults to the profile's.
    """
    from ..config import get_profile
    from ..maps.graph import load_city_graph
    from ..tasks.scenarios import load_task_set
    from ..traffic import load_traffic
    from ..traffic.events import EventsConfig, sample_events

    prof = get_profile(profile)
    graph, _ = load_city_graph(city, radius_m=radius_m if radius_m is not None else prof.radius_m)
    traffic = {lv: load_traffic(graph, lv, sim_seconds=prof.sumo_seconds, seed=seed)
               for lv in sorted({s.traffic_level for s in SCENARIOS})}
    by_condition: dict[tuple, EventTimeline] = {}
    for sc in SCENARIOS:
        if sc.condition not in by_condition:
            cfg = replace(EventsConfig(), obstacle_rate_scale=sc.obstacle_rate_scale,
                          closure_rate_scale=sc.closure_rate_scale, minor_rate_scale=sc.minor_rate_scale)
            by_condition[sc.condition] = sample_events(graph, traffic[sc.traffic_level], config=cfg, seed=seed)
    events = {sc.key: by_condition[sc.condition] for sc in SCENARIOS}
    tasks = load_task_set(graph, n_tasks=prof.n_tasks, n_eval=prof.n_eval_tasks,
                          horizon_s=traffic["offpeak"].horizon_s, seed=seed,
                          occupancy={k: event_occupancy(ev) for k, ev in events.items()}, config=difficulty)
    return NavWorld(graph, tasks, traffic=traffic, events=events)
