"""Navigation tasks and their difficulty: goal pool, shortest routes, D(g) (paper Eq. 7–9).

A task is a (start node, goal node) pair on a :class:`~unav_core.maps.graph.RoadGraph`. Goals
come from a bounded :class:`GoalPool` (at most :attr:`DifficultyConfig.max_goals` per city)
so that the graph shortest-path distance from *every* node to each goal, ``d_geo``, can be
precomputed once (one Dijkstra per goal on the reversed graph) and looked up by the env in
O(1) per step.

Difficulty (Eq. 7) of a task is ``D = α·d + β·c + η·o + δ·m`` over four terms measured on
the task's shortest route (by length), each min–max normalised to ``[0, 1]`` over the
city's candidate tasks (so the weights are comparable and ``D ∈ [0, 1]`` when the weights
sum to one):

``d``  shortest-path distance in metres.
``c``  path complexity: decision points along the route — intermediate nodes with
       ``degree >= 3`` (intersections crossed) plus turns sharper than
       :attr:`DifficultyConfig.turn_deg` between consecutive route edges.
``o``  expected obstacle density: expected number of obstacles or closures met per km of
       the route, ``Σ_e p(e) / (len/1000)`` with ``p(e)`` the share of (realisation,
       interval) samples of the events model in which edge ``e`` holds an obstacle or is
       closed.
``m``  topological bottleneck: ``max`` over route edges of a bottleneck score ``b(e)``,
       ``b = 1`` for bridges of the undirected street graph (cut edges: removing one
       disconnects the network), otherwise the edge's betweenness — the number of
       shortest routes from every node to ``betweenness_samples`` pool goals that use it —
       divided by the city maximum (in ``[0, 1]``).

Levels (Eq. 8–9): thresholds ``T_k`` are the ``k/K`` quantiles of D over the tasks, so the
levels partition the tasks into ``K`` near-equal groups, ``T_k ≤ D < T_{k+1}`` (the top
level includes the maximum).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse.csgraph as csgraph

from ..maps.graph import RoadGraph

if TYPE_CHECKING:
    import pandas as pd

TERMS = ("d", "c", "o", "m")
"""The four difficulty terms of Eq. 7, in weight order (α, β, η, δ)."""


@dataclass(frozen=True)
class DifficultyConfig:
    """Knobs of task generation and of D(g).

    Parameters
    ----------
    weights
        ``(α, β, η, δ)`` of Eq. 7 for ``(d, c, o, m)``. The paper gives no values; equal
        weights (each term equally important) are our default. ``(1, 0, 0, 0)`` is the
        distance-only variant of Table 8 (:data:`DISTANCE_ONLY`).
    n_levels
        ``K``, the number of curriculum levels (Eq. 8). Not given in the paper; 5.
    max_goals
        Size bound of the goal pool (memory: ``max_goals × n_nodes`` float32 distances).
    min_distance_m
        Trivial-task filter: tasks whose shortest route is shorter are dropped.
    min_hops
        Trivial-task filter: at least this many roads on the shortest route.
    max_distance_m
        Upper bound on the shortest route (``None``: any reachable goal). 3 km: trips inside a
        city core. Without it, routes across the 5 km study circles run to 8–10 km (median
        about 80 roads in Erbil), far beyond what 10,000 training episodes can learn from a
        local view; the planners and every learner get the same tasks.
    turn_deg
        Heading change (degrees) between consecutive route edges that counts as a turn in c.
    betweenness_samples
        Goals of the pool used as targets of the edge-betweenness estimate in m (routes
        from every node to each of them are counted).
    """

    weights: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)
    n_levels: int = 5
    max_goals: int = 512
    min_distance_m: float = 300.0
    min_hops: int = 3
    max_distance_m: float | None = 3000.0
    turn_deg: float = 45.0
    betweenness_samples: int = 256

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=float)
        if w.shape != (4,) or not np.all(np.isfinite(w)):
            raise ValueError(f"DifficultyConfig.weights must be 4 finite numbers (α, β, η, δ), got {self.weights!r}")
        if np.any(w < 0) or w.sum() == 0:
            raise ValueError(
                f"DifficultyConfig.weights {self.weights!r}: weights must be >= 0 and not all zero")
        if int(self.n_levels) < 1:
            raise ValueError(f"DifficultyConfig.n_levels must be >= 1, got {self.n_levels!r}")
        if int(self.max_goals) < 1:
            raise ValueError(f"DifficultyConfig.max_goals must be >= 1, got {self.max_goals!r}")
        for name in ("min_distance_m", "turn_deg"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"DifficultyConfig.{name} must be finite and >= 0, got {v!r}")


DISTANCE_ONLY = (1.0, 0.0, 0.0, 0.0)
"""Weights of the distance-only difficulty (paper Table 8 ablation)."""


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
        _check_nodes(graph, nodes, "goal")
        length = graph.edge_length
        bad = ~np.isfinite(length) | (length <= 0)
        if bad.any():
            e = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{graph.city}: edge {e} has length {length[e]!r}; edge lengths must be positive "
                             "and finite for shortest paths")
        rev = graph.csr().T.tocsr()
        dist, pred = csgraph.dijkstra(rev, directed=True, indices=nodes, return_predecessors=True)
        # pred[p, v] is v's parent in the reversed tree, i.e. the next node from v toward goal p.
        next_edge = np.full(pred.shape, -1, dtype=np.int32)
        for p in range(len(nodes)):
            v = np.flatnonzero(pred[p] >= 0)
            next_edge[p, v] = edges_between(graph, v, pred[p, v])
        return cls(nodes, dist.astype(np.float32), next_edge)


def edges_between(graph: RoadGraph, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Edge id ``u -> v`` for arrays of node pairs known to be adjacent."""
    cand = graph.out_edges[u]
    hit = (cand >= 0) & (graph.edge_v[np.maximum(cand, 0)] == v[:, None])
    return cand[np.arange(len(u)), hit.argmax(axis=1)]


def _check_nodes(graph: RoadGraph, nodes: np.ndarray, what: str) -> None:
    bad = (nodes < 0) | (nodes >= graph.n_nodes)
    if bad.any():
        raise ValueError(f"{graph.city}: {what} node {int(nodes[bad][0])} is not in the graph "
                         f"(nodes are 0..{graph.n_nodes - 1})")


def route_edges(graph: RoadGraph, pool: GoalPool, start: np.ndarray, goal_index: np.ndarray) -> np.ndarray:
    """Edges of the shortest route of each task, ``(n_tasks, H)`` int32 padded with -1.

    All routes are walked at once (one vectorised step per hop).
    """
    cur = np.asarray(start, dtype=np.int64).copy()
    gi = np.asarray(goal_index, dtype=np.int64)
    cols = []
    while True:
        e = pool.next_edge[gi, cur]
        if not (e >= 0).any():
            break
        cols.append(e)
        cur = np.where(e >= 0, graph.edge_v[np.maximum(e, 0)], cur)
    if not cols:
        return np.full((len(cur), 0), -1, dtype=np.int32)
    return np.stack(cols, axis=1).astype(np.int32)


@dataclass(frozen=True, eq=False)
class TaskSet:
    """A city's navigation tasks with difficulty, level and scenario.

    Per-task arrays (length ``n``): ``start``, ``goal`` (node ids), ``goal_index`` (row in
    :attr:`dist_to_goal`), ``hops`` (roads on the shortest route), ``shortest_m``, the four
    normalised terms ``d``, ``c``, ``o``, ``m`` and their raw values ``raw_d`` (m),
    ``raw_c`` (count), ``raw_o`` (per km), ``raw_m`` (score), ``D`` (Eq. 7), ``level``
    (0-based, Eq. 9), ``scenario`` (index into :data:`unav_core.tasks.scenarios.SCENARIO_KEYS`),
    ``traffic_time_s`` (simulated time the episode starts at), ``split`` (``"train"`` or
    ``"eval"``).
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
        e.g. :data:`DISTANCE_ONLY` for the Table 8 ablation."""
        from dataclasses import replace

        D = difficulty({t: getattr(self, t) for t in TERMS}, weights)
        thresholds = level_thresholds(D, self.n_levels if n_levels is None else n_levels)
        return replace(self, D=D, level=assign_levels(D, thresholds), thresholds=thresholds,
                       weights=tuple(float(w) for w in weights))

    def indices(self, *, split: str | None = None, scenario: str | None = None) -> np.ndarray:
        """Task indices of one split and/or scenario (all tasks by default)."""
        from .scenarios import scenario_code

        keep = np.ones(len(self), dtype=bool)
        if split is not None:
            if split not in ("train", "eval"):
                raise ValueError(f"unknown split {split!r}: expected 'train' or 'eval'")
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
        import pandas as pd

        from ..cache import atomic_path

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
        import pandas as pd

        path = Path(path)
        df = pd.read_parquet(path)
        with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
            extra = {k: z[k] for k in ("goal_pool", "dist_to_goal", "next_edge", "thresholds")}
            weights = tuple(float(w) for w in z["weights"])
            city = str(z["city"])
        cols = {c: (df[c].to_numpy().astype(str) if c == "split" else df[c].to_numpy()) for c in df.columns}
        return cls(city=city, weights=weights, **cols, **extra)


def bridge_edges(graph: RoadGraph) -> np.ndarray:
    """``(m,)`` the edge (either direction) is a bridge of the undirected street graph:
    removing it disconnects the network (networkx ``bridges``)."""
    import networkx as nx

    und = nx.Graph()
    und.add_edges_from(zip(graph.edge_u.tolist(), graph.edge_v.tolist()))
    cut = {frozenset(p) for p in nx.bridges(und)}
    return np.array([frozenset((u, v)) in cut for u, v in zip(graph.edge_u.tolist(), graph.edge_v.tolist())],
                    dtype=bool)


def bottleneck_scores(graph: RoadGraph, pool: GoalPool, *, n_targets: int, bridges: np.ndarray) -> np.ndarray:
    """``(m,)`` bottleneck score ``b(e)`` of the m term (see the module docstring).

    Betweenness is estimated from the shortest routes of *every* node to the first
    ``n_targets`` goals of the pool (all walked at once), i.e. target-sampled edge
    betweenness; ``bridges`` (from :func:`bridge_edges`) score 1.
    """
    targets = np.arange(min(int(n_targets), pool.size))
    gi = np.repeat(targets, graph.n_nodes)
    cur = np.tile(np.arange(graph.n_nodes), len(targets))
    usage = np.zeros(graph.n_edges)
    while True:
        e = pool.next_edge[gi, cur]
        live = e >= 0
        if not live.any():
            break
        usage += np.bincount(e[live], minlength=graph.n_edges)
        cur, gi = graph.edge_v[e[live]], gi[live]
    score = usage / usage.max() if usage.max() > 0 else usage
    return np.where(bridges, 1.0, score)


def event_occupancy(events) -> np.ndarray:
    """``(m,)`` share of (realisation, interval) samples in which each edge holds an obstacle
    or is closed: ``p(e)`` of the o term."""
    return ((events.obstacle != 0) | events.closed).mean(axis=(0, 1))


def raw_terms(graph: RoadGraph, route: np.ndarray, *, occupancy: np.ndarray, bottleneck: np.ndarray,
              turn_deg: float, occupancy_row: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Raw Eq. 7 terms of each route in ``route`` (``(n, H)`` edges padded with -1).

    ``occupancy`` is ``(m,)``, or ``(rows, m)`` with ``occupancy_row`` giving each route's row
    (the events of the task's scenario).

    Returns ``raw_d`` (m), ``raw_c`` (decision points), ``raw_o`` (expected obstacles per
    km), ``raw_m`` (max bottleneck score) and ``hops``.
    """
    valid = route >= 0
    e = np.maximum(route, 0)
    length = np.where(valid, graph.edge_length[e], 0.0)
    raw_d = length.sum(axis=1)
    hops = valid.sum(axis=1)
    # c: intermediate nodes are the heads of every route edge but the last.
    inner = valid[:, 1:]
    crossings = (inner & graph.is_intersection[graph.edge_v[e[:, :-1]]]).sum(axis=1)
    dh = np.angle(np.exp(1j * (graph.edge_heading[e[:, 1:]] - graph.edge_heading[e[:, :-1]])))
    turns = (inner & (np.abs(dh) > np.deg2rad(turn_deg))).sum(axis=1)
    raw_c = (crossings + turns).astype(float)
    occ = occupancy[e] if occupancy_row is None else occupancy[np.asarray(occupancy_row)[:, None], e]
    raw_o = np.where(valid, occ, 0.0).sum(axis=1) / np.maximum(raw_d / 1000.0, 1e-9)
    raw_m = np.where(valid, bottleneck[e], 0.0).max(axis=1, initial=0.0)
    return {"raw_d": raw_d, "raw_c": raw_c, "raw_o": raw_o, "raw_m": raw_m, "hops": hops}


def normalise(x: np.ndarray) -> np.ndarray:
    """Min–max scale to ``[0, 1]`` (all zeros if ``x`` is constant)."""
    lo, hi = float(np.min(x)), float(np.max(x))
    return np.zeros_like(x, dtype=float) if hi <= lo else (x - lo) / (hi - lo)


def difficulty(terms: dict[str, np.ndarray], weights: tuple[float, float, float, float]) -> np.ndarray:
    """Eq. 7: ``D = α·d + β·c + η·o + δ·m`` over normalised terms, weights rescaled to sum 1."""
    w = np.asarray(weights, dtype=float)
    if w.shape != (4,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() == 0:
        raise ValueError(f"difficulty weights {weights!r} must be 4 finite numbers >= 0, not all zero")
    w = w / w.sum()
    return sum(wi * terms[t] for wi, t in zip(w, TERMS))


def level_thresholds(D: np.ndarray, n_levels: int) -> np.ndarray:
    """Eq. 8–9 thresholds ``T_0..T_K``: the ``k/K`` quantiles of D, with ``T_K = +inf``."""
    if int(n_levels) < 1:
        raise ValueError(f"number of curriculum levels K must be >= 1, got {n_levels!r}")
    if len(D) == 0 or not np.all(np.isfinite(D)):
        raise ValueError("difficulty values must be a non-empty array of finite numbers")
    t = np.quantile(D, np.arange(n_levels) / n_levels)
    return np.append(t, np.inf)


def assign_levels(D: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Eq. 9: level ``k`` (0-based) with ``T_k ≤ D < T_{k+1}``; values below ``T_0`` go to level 0."""
    return np.clip(np.searchsorted(thresholds, D, side="right") - 1, 0, len(thresholds) - 2).astype(np.int16)


def assemble_tasks(graph: RoadGraph, pool: GoalPool, start: np.ndarray, goal_index: np.ndarray, *,
                   scenario: np.ndarray, traffic_time_s: np.ndarray, split: np.ndarray,
                   occupancy: np.ndarray, bottleneck: np.ndarray,
                   config: DifficultyConfig = DifficultyConfig()) -> TaskSet:
    """Compute the terms, D and levels of (start, goal) pairs and bundle them as a :class:`TaskSet`.

    ``occupancy`` is ``(m,)`` or, per scenario code, ``(n_scenarios, m)``; ``bottleneck`` is
    ``(m,)`` (:func:`bottleneck_scores`).

    Raises
    ------
    ValueError
        If a start is not a node, a goal is unreachable from its start, or a start equals its goal.
    """
    start = np.asarray(start, dtype=np.int64)
    goal_index = np.asarray(goal_index, dtype=np.int64)
    _check_nodes(graph, start, "start")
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


# --------------------------------------------------------------------------------------------
# Tables of a task set (notebook 03)
# --------------------------------------------------------------------------------------------

TERM_UNITS = {"d": "m", "c": "decision points", "o": "obstacles per km", "m": "bottleneck score"}


def term_summary(tasks: TaskSet) -> pd.DataFrame:
    """Distribution of each raw Eq. 7 term and of D: mean, std and quantiles."""
    import pandas as pd

    rows = []
    for name, x, unit in [*((t, getattr(tasks, f"raw_{t}"), TERM_UNITS[t]) for t in TERMS), ("D", tasks.D, "")]:
        q = np.quantile(x, [0.1, 0.5, 0.9])
        rows.append({"city": tasks.city, "term": name, "unit": unit, "mean": float(x.mean()), "std": float(x.std()),
                     "p10": q[0], "median": q[1], "p90": q[2]})
    return pd.DataFrame(rows)


def level_table(tasks: TaskSet) -> pd.DataFrame:
    """Per curriculum level: Eq. 9 bounds, task counts (train/eval) and mean D, route length, hops."""
    import pandas as pd

    rows = []
    for k in range(tasks.n_levels):
        sel = tasks.level == k
        rows.append({"city": tasks.city, "level": k + 1, "T_low": tasks.thresholds[k],
                     "T_high": tasks.thresholds[k + 1],
                     "tasks": int(sel.sum()), "train": int((sel & (tasks.split == "train")).sum()),
                     "eval": int((sel & (tasks.split == "eval")).sum()),
                     "mean_D": float(tasks.D[sel].mean()) if sel.any() else np.nan,
                     "mean_route_m": float(tasks.shortest_m[sel].mean()) if sel.any() else np.nan,
                     "mean_hops": float(tasks.hops[sel].mean()) if sel.any() else np.nan})
    return pd.DataFrame(rows)


def term_correlations(tasks: TaskSet) -> pd.DataFrame:
    """Spearman rank correlations between the four terms and D (a square table)."""
    import pandas as pd

    df = pd.DataFrame({t: getattr(tasks, f"raw_{t}") for t in TERMS} | {"D": tasks.D})
    corr = df.corr(method="spearman")
    corr.insert(0, "term", corr.index)
    corr.insert(0, "city", tasks.city)
    return corr.reset_index(drop=True)


def dataset_states(entries: list[tuple[str, TaskSet | None, str]]) -> pd.DataFrame:
    """The navigation-task dataset per city (``(city, tasks or None, reason)`` each) and in total.

    ``route_states`` counts the navigation states on the tasks' shortest routes (nodes
    visited, start and goal included); the paper reports "more than 60,000 navigation
    states" without defining them.
    """
    import pandas as pd

    rows = []
    for city, tasks, reason in entries:
        if tasks is None:
            rows.append({"city": city, "status": "no data", "reason": reason})
            continue
        rows.append({"city": city, "status": "ok", "reason": "", "tasks": len(tasks),
                     "train_tasks": int((tasks.split == "train").sum()),
                     "eval_tasks": int((tasks.split == "eval").sum()),
                     "goal_pool": int(tasks.goal_pool.shape[0]), "start_nodes": int(np.unique(tasks.start).size),
                     "route_states": int((tasks.hops + 1).sum()), "mean_route_m": float(tasks.shortest_m.mean()),
                     "median_hops": float(np.median(tasks.hops)), "mean_D": float(tasks.D.mean())})
    df = pd.DataFrame(rows)
    ok = df[df["status"] == "ok"]
    if len(ok):
        total = {"city": "all", "status": "ok", "reason": ""}
        for col in ("tasks", "train_tasks", "eval_tasks", "goal_pool", "start_nodes", "route_states"):
            total[col] = int(ok[col].sum())
        df = pd.concat([df, pd.DataFrame([total])], ignore_index=True)
    for col in ("tasks", "train_tasks", "eval_tasks", "goal_pool", "start_nodes", "route_states"):
        if col in df:
            df[col] = df[col].astype("Int64")  # counts stay integers beside "no data" rows
    return df
