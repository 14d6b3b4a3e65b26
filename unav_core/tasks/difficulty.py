"""Goal difficulty D(g) of paper Eq. 7 and the curriculum levels of Eq. 8–9, as functions of arrays.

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
       closed (:func:`event_occupancy`).
``m``  topological bottleneck: ``max`` over route edges of a bottleneck score ``b(e)``,
       ``b = 1`` for bridges of the undirected street graph (cut edges: removing one
       disconnects the network), otherwise the edge's betweenness — the number of
       shortest routes from every node to ``betweenness_samples`` pool goals that use it —
       divided by the city maximum (in ``[0, 1]``;
       :func:`~unav_core.maps.routes.bottleneck_scores`).

Levels (Eq. 8–9): thresholds ``T_k`` are the ``k/K`` quantiles of D over the tasks, so the
levels partition the tasks into ``K`` near-equal groups, ``T_k ≤ D < T_{k+1}`` (the top
level includes the maximum).

The routes, goal pool and task containers these functions are applied to live in
:mod:`unav_core.maps.routes` and :mod:`unav_core.tasks.tasksets`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maps.graph import RoadGraph
from ..validation import check_fields

TERMS = ("d", "c", "o", "m")
"""The four difficulty terms of Eq. 7, in weight order (α, β, η, δ)."""

TERM_UNITS = {"d": "m", "c": "decision points", "o": "obstacles per km", "m": "bottleneck score"}
"""Unit of each raw term (``raw_d``, ``raw_c``, ``raw_o``, ``raw_m``)."""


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
        check_fields(self, non_negative=("min_distance_m", "turn_deg"), at_least={"n_levels": 1, "max_goals": 1})


DISTANCE_ONLY = (1.0, 0.0, 0.0, 0.0)
"""Weights of the distance-only difficulty (paper Table 8 ablation)."""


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
