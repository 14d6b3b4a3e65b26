"""A city's navigation tasks: the goal pool, the task set and its persistence.

A task is a (start node, goal node) pair on a :class:`~unav_core.maps.graph.RoadGraph`. Goals
come from a bounded :class:`GoalPool` (at most
:attr:`~unav_core.tasks.difficulty.DifficultyConfig.max_goals` per city) so that the graph
shortest-path distance from *every* node to each goal, ``d_geo``, can be precomputed once (one
Dijkstra per goal on the reversed graph) and looked up by the env in O(1) per step.

:func:`assemble_tasks` scores (start, goal) pairs with the difficulty of paper Eq. 7–9
(:mod:`unav_core.tasks.difficulty`) and bundles them as a :class:`TaskSet`, which
:meth:`TaskSet.save` writes as a parquet table plus an ``.npz`` of the goal pool.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..cache import atomic_path
from ..maps.graph import RoadGraph
from ..maps.routes import check_nodes, route_edges, shortest_route_tree
from .difficulty import TERMS, DifficultyConfig, assign_levels, difficulty, level_thresholds, normalise, raw_terms
from .scenario_types import scenario_code

SPLITS = ("train", "eval")
"""The two task splits: training tasks and held-out evaluation tasks."""


@dataclass(frozen=True, eq=False)
class GoalPool:
    """Goal nodes with precomputed shortest routes from every node.

    Parameters
    ----------
    nodes
        ``(P,)`` goal node ids.
    dist
        ``(P, n)`` float32 shortest-path metres from each node to each goal (inf: unreachable).
    next_edge
        ``(P, n)`` int32 first edge of the shortest route from each node to each goal
        (-1 at the goal itself and where unreachable).
    """

    nodes: np.ndarray
    dist: np.ndarray
    next_edge: np.ndarray

    @property
    def size(self) -> int:
        return int(self.nodes.shape[0])

    @classmethod
    def build(cls, graph: RoadGraph, nodes: np.ndarray) -> GoalPool:
        """Run one Dijkstra per goal on the reversed graph (edge lengths as weights).

        Raises
        ------
        ValueError
            If a goal is not a node of ``graph`` or an edge length is not positive and finite.
        """
        nodes = np.asarray(nodes, dtype=np.int64)
        check_nodes(graph, nodes, "goal")
        dist, next_edge = shortest_route_tree(graph, nodes)
        return cls(nodes, dist, next_edge)


@dataclass(frozen=True, eq=False)
class TaskSet:
    """A city's navigation tasks with difficulty, level and scenario.

    Per-task arrays (length ``n``): ``start``, ``goal`` (node ids), ``goal_index`` (row in
    :attr:`dist_to_goal`), ``hops`` (roads on the shortest route), ``shortest_m``, the four
    normalised terms ``d``, ``c``, ``o``, ``m`` and their raw values ``raw_d`` (m),
    ``raw_c`` (count), ``raw_o`` (per km), ``raw_m`` (score), ``D`` (Eq. 7), ``level``
    (0-based, Eq. 9), ``scenario`` (index into :data:`unav_core.tasks.scenario_types.SCENARIO_KEYS`),
    ``traffic_time_s`` (simulated time the episode starts at), ``split`` (one of :data:`SPLITS`).
    """

    city: str
    start: np.ndarray
    goal: np.ndarray
    goal_index: np.ndarray
    hops: np.ndarray
    shortest_m: np.ndarray
    raw_d: np.ndarray
    raw_c: np.ndarray
    raw_o: np.ndarray
    raw_m: np.ndarray
    d: np.ndarray
    c: np.ndarray
    o: np.ndarray
    m: np.ndarray
    D: np.ndarray
    level: np.ndarray
    scenario: np.ndarray
    traffic_time_s: np.ndarray
    split: np.ndarray
    goal_pool: np.ndarray
    dist_to_goal: np.ndarray
    next_edge: np.ndarray
    thresholds: np.ndarray
    """``(K+1,)`` level boundaries ``T_0..T_K`` of Eq. 9 (``T_K`` is +inf)."""
    weights: tuple[float, float, float, float] = field(default=(0.25, 0.25, 0.25, 0.25))

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def n_levels(self) -> int:
        return int(self.thresholds.shape[0] - 1)

    @property
    def pool(self) -> GoalPool:
        """The goal pool the tasks were built on."""
        return GoalPool(self.goal_pool, self.dist_to_goal, self.next_edge)

    def reweighted(self, weights: tuple[float, float, float, float], *, n_levels: int | None = None) -> TaskSet:
        """The same tasks with D (Eq. 7) and levels (Eq. 8–9) recomputed for other weights,
        e.g. :data:`~unav_core.tasks.difficulty.DISTANCE_ONLY` for the Table 8 ablation."""
        D = difficulty({t: getattr(self, t) for t in TERMS}, weights)
        thresholds = level_thresholds(D, self.n_levels if n_levels is None else n_levels)
        return replace(self, D=D, level=assign_levels(D, thresholds), thresholds=thresholds,
                       weights=tuple(float(w) for w in weights))

    def indices(self, *, split: str | None = None, scenario: str | None = None) -> np.ndarray:
        """Task indices of one split and/or scenario (all tasks by default)."""
        keep = np.ones(len(self), dtype=bool)
        if split is not None:
            if split not in SPLITS:
                raise ValueError(f"unknown split {split!r}: expected one of {', '.join(SPLITS)}")
            keep &= self.split == split
        if scenario is not None:
            keep &= self.scenario == scenario_code(scenario)
        return np.flatnonzero(keep)

    def task_columns(self) -> dict[str, np.ndarray]:
        """The per-task arrays by name (the parquet table's columns)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)
                and f.name not in ("goal_pool", "dist_to_goal", "next_edge", "thresholds")}

    def save(self, path: Path) -> None:
        """Write the task table as ``path`` (parquet) and the goal pool beside it (``.npz``)."""
        path = Path(path)
        with atomic_path(path.with_suffix(".npz")) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, goal_pool=self.goal_pool, dist_to_goal=self.dist_to_goal,
                     next_edge=self.next_edge, thresholds=self.thresholds,
                     weights=np.asarray(self.weights), city=np.asarray(self.city))
        with atomic_path(path) as tmp:
            pd.DataFrame(self.task_columns()).to_parquet(tmp, index=False)

    @classmethod
    def load(cls, path: Path) -> TaskSet:
        """Read a task set written by :meth:`save`."""
        path = Path(path)
        df = pd.read_parquet(path)
        with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
            extra = {k: z[k] for k in ("goal_pool", "dist_to_goal", "next_edge", "thresholds")}
            weights = tuple(float(w) for w in z["weights"])
            city = str(z["city"])
        cols = {c: (df[c].to_numpy().astype(str) if c == "split" else df[c].to_numpy()) for c in df.columns}
        return cls(city=city, weights=weights, **cols, **extra)


def assemble_tasks(graph: RoadGraph, pool: GoalPool, start: np.ndarray, goal_index: np.ndarray, *,
                   scenario: np.ndarray, traffic_time_s: np.ndarray, split: np.ndarray,
                   occupancy: np.ndarray, bottleneck: np.ndarray,
                   config: DifficultyConfig | None = None) -> TaskSet:
    """Compute the terms, D and levels of (start, goal) pairs and bundle them as a :class:`TaskSet`.

    ``occupancy`` is ``(m,)`` or, per scenario code, ``(n_scenarios, m)``; ``bottleneck`` is
    ``(m,)`` (:func:`~unav_core.maps.routes.bottleneck_scores`); ``config`` gives the weights,
    levels and turn angle (default :class:`~unav_core.tasks.difficulty.DifficultyConfig`).

    Raises
    ------
    ValueError
        If a start is not a node, a goal is unreachable from its start, or a start equals its goal.
    """
    config = config or DifficultyConfig()
    start = np.asarray(start, dtype=np.int64)
    goal_index = np.asarray(goal_index, dtype=np.int64)
    check_nodes(graph, start, "start")
    dist = pool.dist[goal_index, start]
    if not np.all(np.isfinite(dist)) or np.any(dist <= 0):
        i = int(np.flatnonzero(~np.isfinite(dist) | (dist <= 0))[0])
        raise ValueError(f"{graph.city}: task {i} (start {start[i]}, goal {pool.nodes[goal_index[i]]}) "
                         "has its goal unreachable or equal to its start")
    scenario = np.asarray(scenario, dtype=np.int8)
    occupancy = np.asarray(occupancy, dtype=float)
    raw = raw_terms(graph, route_edges(graph, pool, start, goal_index), occupancy=occupancy,
                    bottleneck=bottleneck, turn_deg=config.turn_deg,
                    occupancy_row=None if occupancy.ndim == 1 else scenario)
    norm = {t: normalise(raw[f"raw_{t}"]) for t in TERMS}
    D = difficulty(norm, config.weights)
    thresholds = level_thresholds(D, config.n_levels)
    return TaskSet(
        city=graph.city, start=start, goal=pool.nodes[goal_index], goal_index=goal_index,
        hops=raw["hops"].astype(np.int32), shortest_m=dist.astype(np.float64),
        raw_d=raw["raw_d"], raw_c=raw["raw_c"], raw_o=raw["raw_o"], raw_m=raw["raw_m"],
        **norm, D=D, level=assign_levels(D, thresholds), scenario=scenario,
        traffic_time_s=np.asarray(traffic_time_s, dtype=np.float64), split=np.asarray(split).astype(str),
        goal_pool=pool.nodes, dist_to_goal=pool.dist, next_edge=pool.next_edge, thresholds=thresholds,
        weights=tuple(float(w) for w in config.weights),
    )
