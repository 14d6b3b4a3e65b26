"""Drawing the tasks of the six scenario types and building a city's task dataset.

Each scenario (:mod:`unav_core.tasks.scenario_types`) has a sampler
(:func:`sample_scenario_pairs`) that draws (start, goal) pairs meeting the scenario's
measurable definition (:func:`meets_definition`, on the shortest route by length):

=========================  ==================================================================
dense_intersections        start and goal in the top quartile of intersection density
                           (intersections within :data:`LOCAL_RADIUS_M` = 300 m)
narrow_roads               >= :data:`MINOR_SHARE` (80%) of the route length on minor roads;
                           obstacle rates on minor roads x1.5
road_closures              route >= :data:`MIN_CLOSURE_HOPS` roads; the env closes roads on the
                           vehicle's current shortest route during the episode
congestion                 peak-hour SUMO demand (the only scenario run at peak)
sparse_connectivity        goal in the bottom quartile of local mean node degree and the route
                           crosses a bridge (cut edge) of the street graph
mixed_urban_village        core (radial <= 0.4) to periphery (radial >= 0.7) or back, radial =
                           distance from the study-area centre / farthest node
=========================  ==================================================================

:func:`build_task_set` splits a city's tasks evenly over the six scenarios;
:func:`scenario_characteristics` re-measures each scenario's tasks for the tables.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from ..cache import cache_dir, config_key
from ..maps.graph import RoadGraph
from ..maps.routes import bottleneck_scores, bridge_edges, route_edges
from ..maps.sources import ROAD_CLASSES
from ..traffic import TrafficSeries, graph_digest
from .difficulty import DifficultyConfig
from .scenario_types import SCENARIOS, get_scenario
from .tasksets import GoalPool, TaskSet, assemble_tasks

# --------------------------------------------------------------------------------------------
# Measurable node and route properties the definitions use
# --------------------------------------------------------------------------------------------

LOCAL_RADIUS_M = 300.0
"""Radius of the neighbourhood for intersection density and local mean degree."""

MINOR_SHARE = 0.8
"""``narrow_roads``: minimum share of route length on minor roads."""

MIN_CLOSURE_HOPS = 6
"""``road_closures``: minimum roads on the route, so a closure can fall ahead of the vehicle."""

CORE_FRAC, PERIPHERY_FRAC = 0.4, 0.7
"""``mixed_urban_village``: core within 40% of the study radius, periphery beyond 70%."""


@dataclass(frozen=True, eq=False)
class AreaFeatures:
    """Per-node measurements of a graph used by the scenario definitions.

    Parameters
    ----------
    intersection_density
        Intersections (degree >= 3) within :data:`LOCAL_RADIUS_M` of the node.
    mean_degree
        Mean street count of the nodes within :data:`LOCAL_RADIUS_M`.
    radial
        Distance from the study-area centre (bounding-box midpoint of the nodes) divided by
        the distance of the farthest node.
    edge_bridge_cut
        ``(m,)`` the edge is a bridge (cut edge) of the undirected street graph.
    """

    intersection_density: np.ndarray
    mean_degree: np.ndarray
    radial: np.ndarray
    edge_bridge_cut: np.ndarray

    @classmethod
    def compute(cls, graph: RoadGraph, bridges: np.ndarray) -> AreaFeatures:
        xy = np.column_stack([graph.x, graph.y])
        tree = cKDTree(xy)
        hood = tree.query_ball_point(xy, LOCAL_RADIUS_M)
        inter = graph.is_intersection.astype(float)
        deg = graph.degree.astype(float)
        density = np.array([inter[h].sum() for h in hood])
        mean_deg = np.array([deg[h].mean() for h in hood])
        centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
        r = np.hypot(*(xy - centre).T)
        return cls(density, mean_deg, r / max(r.max(), 1e-9), bridges)

    def dense(self) -> np.ndarray:
        """Nodes in the top quartile of intersection density."""
        return self.intersection_density >= np.quantile(self.intersection_density, 0.75)

    def sparse(self) -> np.ndarray:
        """Nodes in the bottom quartile of local mean degree."""
        return self.mean_degree <= np.quantile(self.mean_degree, 0.25)

    def core(self) -> np.ndarray:
        return self.radial <= CORE_FRAC

    def periphery(self) -> np.ndarray:
        return self.radial >= PERIPHERY_FRAC


def minor_share(graph: RoadGraph, route: np.ndarray) -> np.ndarray:
    """Share of each route's length on minor roads."""
    valid = route >= 0
    e = np.maximum(route, 0)
    length = np.where(valid, graph.edge_length[e], 0.0)
    minor = length * (graph.edge_class[e] == ROAD_CLASSES.index("minor"))
    return minor.sum(axis=1) / np.maximum(length.sum(axis=1), 1e-9)


def meets_definition(key: str, graph: RoadGraph, area: AreaFeatures, start: np.ndarray, goal: np.ndarray,
                     route: np.ndarray) -> np.ndarray:
    """Whether each task (start, goal node, shortest route) meets scenario ``key``'s definition.

    The definition of a scenario's *conditions* (peak traffic, obstacle rates, closures on
    the route) is carried by the :class:`~unav_core.tasks.scenario_types.Scenario` fields;
    this checks the task geometry.
    """
    get_scenario(key)
    hops = (route >= 0).sum(axis=1)
    if key == "dense_intersections":
        dense = area.dense()
        return dense[start] & dense[goal]
    if key == "narrow_roads":
        return minor_share(graph, route) >= MINOR_SHARE
    if key == "road_closures":
        return hops >= MIN_CLOSURE_HOPS
    if key == "congestion":
        return hops >= 1
    if key == "sparse_connectivity":
        crosses = (area.edge_bridge_cut[np.maximum(route, 0)] & (route >= 0)).any(axis=1)
        return area.sparse()[goal] & crosses
    core, far = area.core(), area.periphery()
    return (core[start] & far[goal]) | (far[start] & core[goal])


def _region(key: str, area: AreaFeatures, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes allowed as (start, goal) by the scenario (necessary conditions, before routes)."""
    every = np.ones(n, dtype=bool)
    if key == "dense_intersections":
        return area.dense(), area.dense()
    if key == "sparse_connectivity":
        return every, area.sparse()
    if key == "mixed_urban_village":
        return area.core() | area.periphery(), area.core() | area.periphery()
    return every, every


def goal_pool_nodes(graph: RoadGraph, area: AreaFeatures, *, size: int, rng: np.random.Generator) -> np.ndarray:
    """Goal pool of at most ``size`` nodes: an equal share from every scenario's goal region
    (so each scenario has goals to draw from), sorted, without repeats."""
    n = graph.n_nodes
    share = max(1, size // len(SCENARIOS))
    picked: list[np.ndarray] = []
    for sc in SCENARIOS:
        cand = np.flatnonzero(_region(sc.key, area, n)[1])
        picked.append(rng.choice(cand, size=min(share, len(cand)), replace=False))
    pool = np.unique(np.concatenate(picked))
    rest = np.setdiff1d(np.arange(n), pool)
    extra = min(size - len(pool), len(rest))
    if extra > 0:
        pool = np.union1d(pool, rng.choice(rest, size=extra, replace=False))
    return pool.astype(np.int64)


def sample_scenario_pairs(key: str, graph: RoadGraph, pool: GoalPool, area: AreaFeatures, *, n: int,
                          rng: np.random.Generator, config: DifficultyConfig | None = None,
                          exclude: set[tuple[int, int]] | None = None, max_rounds: int = 50,
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Draw up to ``n`` distinct (start, goal-pool index) pairs meeting scenario ``key``.

    Rejection sampling: starts and goals are drawn from the scenario's regions, then the
    trivial/unreachable filter (``config.min_distance_m``, ``min_hops``, ``max_distance_m``)
    and :func:`meets_definition` on the shortest route are applied. Pairs in ``exclude``
    (already used by another scenario) are skipped. Fewer than ``n`` come back only if the
    graph has no more such pairs within ``max_rounds`` rounds.
    """
    config = config or DifficultyConfig()
    start_ok, goal_ok = _region(key, area, graph.n_nodes)
    starts = np.flatnonzero(start_ok)
    goals = np.flatnonzero(goal_ok[pool.nodes])
    if len(starts) == 0 or len(goals) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    seen = set() if exclude is None else set(exclude)
    out_s: list[int] = []
    out_g: list[int] = []
    for _ in range(max_rounds):
        need = n - len(out_s)
        if need <= 0:
            break
        k = max(4 * need, 256)
        s, gi = rng.choice(starts, size=k), rng.choice(goals, size=k)
        d = pool.dist[gi, s]
        ok = np.isfinite(d) & (d >= config.min_distance_m) & (s != pool.nodes[gi])
        if config.max_distance_m is not None:
            ok &= d <= config.max_distance_m
        s, gi = s[ok], gi[ok]
        route = route_edges(graph, pool, s, gi)
        ok = ((route >= 0).sum(axis=1) >= config.min_hops) & meets_definition(
            key, graph, area, s, pool.nodes[gi], route)
        for a, b in zip(s[ok].tolist(), gi[ok].tolist()):
            pair = (a, int(pool.nodes[b]))
            if pair not in seen and len(out_s) < n:
                seen.add(pair)
                out_s.append(a)
                out_g.append(b)
    return np.asarray(out_s, dtype=np.int64), np.asarray(out_g, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# The task dataset of a city
# --------------------------------------------------------------------------------------------

TASKS_VERSION = 1
"""Bump when task generation changes: it is part of every task-set cache key."""


def build_task_set(graph: RoadGraph, *, n_tasks: int, n_eval: int, horizon_s: float, seed: int,
                   occupancy: Mapping[str, np.ndarray] | None = None,
                   config: DifficultyConfig | None = None) -> TaskSet:
    """Generate a city's task dataset: ``n_tasks`` tasks split evenly over the six scenarios.

    Parameters
    ----------
    graph
        The city graph.
    n_tasks
        Tasks in total (training and evaluation).
    n_eval
        Held-out evaluation tasks per scenario (split ``"eval"``); the rest are ``"train"``.
        No (start, goal) pair appears twice in the set, so the splits are disjoint.
    horizon_s
        Recorded traffic horizon; each task's start time is uniform in ``[0, horizon_s)``.
    seed
        Seed of goal pool, pairs and start times.
    occupancy
        Per scenario key, ``(m,)`` obstacle/closure occupancy of the scenario's events
        (:func:`~unav_core.tasks.difficulty.event_occupancy`) for the o term; zeros if omitted.
    config
        Difficulty weights, levels and task filters.

    Raises
    ------
    ValueError
        If ``n_eval`` leaves no training tasks in a scenario, or counts are not positive.
    """
    config = config or DifficultyConfig()
    n_tasks, n_eval = int(n_tasks), int(n_eval)
    per = n_tasks // len(SCENARIOS)
    if per < 2 or n_eval < 1 or n_eval >= per:
        raise ValueError(f"{graph.city}: n_tasks={n_tasks} gives {per} tasks per scenario; need n_eval={n_eval} "
                         f"in [1, {per - 1}]")
    if not np.isfinite(horizon_s) or horizon_s <= 0:
        raise ValueError(f"{graph.city}: horizon_s must be positive and finite, got {horizon_s!r}")
    rng = np.random.default_rng(seed)
    bridges = bridge_edges(graph)
    area = AreaFeatures.compute(graph, bridges)
    pool = GoalPool.build(graph, goal_pool_nodes(graph, area, size=config.max_goals, rng=rng))
    used: set[tuple[int, int]] = set()
    parts = []
    for code, sc in enumerate(SCENARIOS):
        want = per + (1 if code < n_tasks - per * len(SCENARIOS) else 0)
        s, gi = sample_scenario_pairs(sc.key, graph, pool, area, n=want, rng=rng, config=config, exclude=used)
        used.update(zip(s.tolist(), pool.nodes[gi].tolist()))
        if len(s) < want:
            warnings.warn(f"{graph.city}: scenario {sc.key!r} has only {len(s)} distinct tasks meeting its "
                          f"definition (wanted {want})", stacklevel=2)
        ev = min(n_eval, len(s) // 2)
        split = np.where(np.arange(len(s)) < ev, "eval", "train")
        parts.append((s, gi, np.full(len(s), code), split))
    start, goal_index, scenario, split = (np.concatenate(x) for x in zip(*parts))
    if len(start) == 0:
        raise ValueError(f"{graph.city}: no task meets any scenario definition (graph too small?)")
    occ = np.zeros((len(SCENARIOS), graph.n_edges))
    for code, sc in enumerate(SCENARIOS):
        if occupancy is not None and sc.key in occupancy:
            occ[code] = occupancy[sc.key]
    bottleneck = bottleneck_scores(graph, pool, n_targets=config.betweenness_samples, bridges=bridges)
    # o term: each task's route against its own scenario's events.
    tasks = assemble_tasks(graph, pool, start, goal_index, scenario=scenario,
                           traffic_time_s=rng.uniform(0.0, horizon_s, size=len(start)), split=split,
                           occupancy=occ, bottleneck=bottleneck, config=config)
    return tasks


def load_task_set(graph: RoadGraph, *, n_tasks: int, n_eval: int, horizon_s: float, seed: int,
                  occupancy: Mapping[str, np.ndarray] | None = None,
                  config: DifficultyConfig | None = None) -> TaskSet:
    """:func:`build_task_set`, cached as parquet (+ goal-pool ``.npz``) under ``cache/tasks``,
    keyed by the graph's content, the occupancy, all arguments and :data:`TASKS_VERSION`."""
    config = config or DifficultyConfig()
    occ_key = None if occupancy is None else {k: np.asarray(v, dtype=np.float64).round(9)
                                              for k, v in sorted(occupancy.items())}
    key = config_key(graph_digest(graph), n_tasks, n_eval, float(horizon_s), int(seed), config, TASKS_VERSION,
                     None if occ_key is None else config_key(occ_key))
    target = cache_dir("tasks") / f"{graph.city}-{key}.parquet"
    if target.exists() and target.with_suffix(".npz").exists():
        return TaskSet.load(target)
    tasks = build_task_set(graph, n_tasks=n_tasks, n_eval=n_eval, horizon_s=horizon_s, seed=seed,
                           occupancy=occupancy, config=config)
    tasks.save(target)
    return tasks


def scenario_characteristics(graph: RoadGraph, tasks: TaskSet, *,
                             traffic: Mapping[str, TrafficSeries] | None = None) -> pd.DataFrame:
    """Measured characteristics of each scenario's tasks (one row per scenario).

    Columns: task count, share meeting the definition (re-measured on the shortest routes),
    mean route length, mean minor-road share, share crossing a bridge, mean intersection
    density at start and goal, share running core to periphery, the event settings, and —
    when ``traffic`` is given — the mean recorded/free-flow speed ratio along the routes at
    the tasks' start times under the scenario's traffic level.
    """
    area = AreaFeatures.compute(graph, bridge_edges(graph))
    route = route_edges(graph, tasks.pool, tasks.start, tasks.goal_index)
    valid, e = route >= 0, np.maximum(route, 0)
    core, far = area.core(), area.periphery()
    rows = []
    for code, sc in enumerate(SCENARIOS):
        sel = np.flatnonzero(tasks.scenario == code)
        r, s, g = route[sel], tasks.start[sel], tasks.goal[sel]
        row = {
            "scenario": sc.key, "name": sc.name, "tasks": len(sel),
            "meets_definition": float(meets_definition(sc.key, graph, area, s, g, r).mean()) if len(sel) else np.nan,
            "route_m": float(tasks.shortest_m[sel].mean()) if len(sel) else np.nan,
            "minor_share": float(minor_share(graph, r).mean()) if len(sel) else np.nan,
            "crosses_bridge": float((area.edge_bridge_cut[e[sel]] & valid[sel]).any(axis=1).mean())
            if len(sel) else np.nan,
            "intersection_density": float(area.intersection_density[np.concatenate([s, g])].mean())
            if len(sel) else np.nan,
            "core_to_periphery": float(((core[s] & far[g]) | (far[s] & core[g])).mean()) if len(sel) else np.nan,
            "traffic_level": sc.traffic_level, "obstacle_rate_scale": sc.obstacle_rate_scale,
            "closure_rate_scale": sc.closure_rate_scale, "minor_rate_scale": sc.minor_rate_scale,
            "route_closures": sc.route_closures,
        }
        if traffic is not None and sc.traffic_level in traffic and len(sel):
            ts = traffic[sc.traffic_level]
            tb = np.minimum((tasks.traffic_time_s[sel] // ts.interval_s).astype(int), ts.n_intervals - 1)
            ratio = ts.congestion(graph.edge_speed)[tb[:, None], e[sel]]
            row["speed_ratio"] = float((ratio * valid[sel]).sum() / valid[sel].sum())
        rows.append(row)
    return pd.DataFrame(rows)
