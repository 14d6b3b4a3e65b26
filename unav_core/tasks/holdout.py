"""Spatial hold-out inside one city: train on one area of the road network, test on a disjoint one.

The held-out area is the *cap* of the city's study area cut off by a straight line: with the
unit vector ``u`` of a direction ``θ`` (degrees, 0 = east, counter-clockwise, as
:attr:`~unav_core.maps.graph.RoadGraph.edge_heading`), every node is projected on ``u`` and the
nodes whose projection is at or beyond the ``1 - held_out_fraction`` quantile form the held-out
area; all other nodes form the training area. The two areas partition the nodes (disjoint by
construction) and the held-out one holds ``held_out_fraction`` of them (25 % by default).
``θ`` is drawn uniformly from ``[0, 360)`` by ``numpy.random.default_rng(seed)`` unless given,
so a seed names one area and different seeds give differently placed areas.

A task belongs to an area when its start AND its goal lie in it (its route may cross the
line). :func:`spatial_split` keeps

- ``train``: training-split tasks of the training area (what the learner trains on),
- ``test``: evaluation-split tasks of the held-out area (unseen area),
- ``seen``: evaluation-split tasks of the training area (seen area, the comparison),

and drops the tasks with one end in each area.

The held-out cap is small, so its tasks are shorter on average than the training area's: a
comparison of ``test`` with all of ``seen`` would mix "unseen area" with "easier tasks". So the
split also pairs each test task with a seen-area task of the same scenario and difficulty level
(D(g) of Eq. 7) and the nearest shortest-route length, each seen task used at most once
(``test_matched``, ``seen_matched``, equal length, pair i = element i of both; where no seen
task of that scenario and level is left, one of the same level, else any, see
:func:`match_by_difficulty`).

An unseen area must also be unseen in training: :func:`training_graph` is the city graph with
every road that touches the held-out area removed, reduced to its largest strongly connected
part (the roads a vehicle can drive between any two of its nodes). A second test area lies
outside the study circle altogether (:func:`outer_area`): of :data:`OUTER_DIRECTIONS` evenly
spaced candidate discs just beyond the circle, the one holding the most road nodes, a choice
made from the road file alone, never from results.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np

from ..maps.graph import RoadGraph, graph_from_networkx
from ..maps.routes import check_nodes
from ..maps.sources import ROAD_CLASSES
from .tasksets import TaskSet

OUTER_DIRECTIONS = 16
"""Candidate directions of the outer test area (every 22.5°, starting east)."""
OUTER_RADIUS_M = 750.0
"""Radius of the outer test area (a 1.5-km disc)."""
OUTER_MARGIN_M = 250.0
"""Gap between the study circle and the outer test area."""


@dataclass(frozen=True, eq=False)
class SpatialSplit:
    """A spatial hold-out of one city's task set (see the module docstring).

    Parameters
    ----------
    direction_deg
        Direction ``θ`` the held-out cap lies in, seen from the rest of the city.
    cut_m
        Where the cut line crosses ``u``: metres from the centre of the nodes' bounding box.
    held_out_nodes
        ``(n_nodes,)`` bool, the node lies in the held-out area.
    train, test, seen
        Task indices (sorted) of the training tasks of the training area, the evaluation tasks
        of the held-out area and the evaluation tasks of the training area.
    test_matched, seen_matched
        The difficulty-matched pairs (see the module docstring): ``test_matched`` in the order of
        ``test``, ``seen_matched[i]`` the partner of ``test_matched[i]``.
    """

    direction_deg: float
    cut_m: float
    held_out_nodes: np.ndarray
    train: np.ndarray
    test: np.ndarray
    seen: np.ndarray
    test_matched: np.ndarray
    seen_matched: np.ndarray

    def counts(self) -> dict[str, int]:
        """Nodes per area, tasks per group and matched pairs."""
        held = int(self.held_out_nodes.sum())
        return {"train_area_nodes": int(self.held_out_nodes.size - held), "held_out_nodes": held,
                "train_tasks": int(self.train.size), "test_tasks": int(self.test.size),
                "seen_tasks": int(self.seen.size), "matched_pairs": int(self.test_matched.size)}


def match_by_difficulty(tasks: TaskSet, test: np.ndarray, pool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair each task of ``test`` (in order) with an unused task of ``pool``: of the same scenario and
    difficulty level if one is left, else of the same level, else any; among those the nearest
    ``shortest_m`` (ties: the lower index). Returns ``(test_paired, partners)``; test tasks stay
    unpaired only once the pool is used up."""
    free = np.ones(len(pool), dtype=bool)
    same_level = tasks.level[pool][None, :] == tasks.level[test][:, None]
    same_scenario = tasks.scenario[pool][None, :] == tasks.scenario[test][:, None]
    paired, partners = [], []
    for t, level_ok, scenario_ok in zip(test, same_level, same_scenario):
        if not free.any():
            break  # the pool is used up
        tiers = (level_ok & scenario_ok, level_ok, True)  # same scenario and level, same level, any
        options = next(o for o in (np.flatnonzero(free & tier) for tier in tiers) if len(o))
        best = options[np.argmin(np.abs(tasks.shortest_m[pool[options]] - tasks.shortest_m[t]))]
        free[best] = False
        paired.append(t)
        partners.append(pool[best])
    return np.asarray(paired, dtype=np.int64), np.asarray(partners, dtype=np.int64)


def spatial_split(graph: RoadGraph, tasks: TaskSet, *, held_out_fraction: float = 0.25, seed: int = 0,
                  direction_deg: float | None = None, min_tasks: int = 1) -> SpatialSplit:
    """Split ``tasks`` into a training area and a disjoint held-out area of ``graph``.

    Parameters
    ----------
    graph
        The city graph the tasks were built on.
    tasks
        The city's task set (its ``split`` column says train or eval).
    held_out_fraction
        Share of the nodes in the held-out area, in ``(0, 1)``.
    seed
        Picks the direction of the held-out area when ``direction_deg`` is not given.
    direction_deg
        Direction of the held-out area (degrees, 0 = east, counter-clockwise).
    min_tasks
        Fewest training tasks and fewest test tasks accepted.

    Raises
    ------
    ValueError
        If the fraction is not in ``(0, 1)``, the tasks belong to another graph, or the
        training or test group has fewer than ``min_tasks`` tasks.
    """
    if not 0.0 < float(held_out_fraction) < 1.0:
        raise ValueError(f"held_out_fraction must be in (0, 1), got {held_out_fraction!r}")
    if tasks.city != graph.city:
        raise ValueError(f"the tasks are of city {tasks.city!r}, the graph of {graph.city!r}")
    check_nodes(graph, np.concatenate([tasks.start, tasks.goal]), "task")
    if direction_deg is None:
        direction_deg = float(np.random.default_rng(seed).uniform(0.0, 360.0))
    if not np.isfinite(direction_deg):
        raise ValueError(f"direction_deg must be finite, got {direction_deg!r}")
    theta = np.deg2rad(direction_deg)
    cx, cy = (graph.x.min() + graph.x.max()) / 2, (graph.y.min() + graph.y.max()) / 2
    along = (graph.x - cx) * np.cos(theta) + (graph.y - cy) * np.sin(theta)
    cut = float(np.quantile(along, 1.0 - float(held_out_fraction)))
    held = along >= cut
    inside = held[tasks.start] & held[tasks.goal]
    outside = ~held[tasks.start] & ~held[tasks.goal]
    train = np.flatnonzero(outside & (tasks.split == "train"))
    test = np.flatnonzero(inside & (tasks.split == "eval"))
    seen = np.flatnonzero(outside & (tasks.split == "eval"))
    for name, idx, where, split in (("training", train, "outside", "train"), ("test", test, "inside", "eval")):
        if len(idx) < int(min_tasks):
            raise ValueError(
                f"{graph.city}: spatial hold-out at {direction_deg:.1f}° (held-out fraction {held_out_fraction}) "
                f"leaves {len(idx)} {name} tasks ({split} tasks with start and goal {where} the held-out area), "
                f"fewer than min_tasks={min_tasks}; build more tasks (profile n_tasks / n_eval_tasks), "
                "raise held_out_fraction or choose another seed or direction_deg")
    test_matched, seen_matched = match_by_difficulty(tasks, test, seen)
    return SpatialSplit(direction_deg=float(direction_deg), cut_m=cut, held_out_nodes=held,
                        train=train, test=test, seen=seen, test_matched=test_matched, seen_matched=seen_matched)


def training_graph(graph: RoadGraph, held_out_nodes: np.ndarray) -> tuple[RoadGraph, np.ndarray]:
    """``graph`` without the held-out area's roads: what a spatial hold-out may train on.

    Every edge with an end in ``held_out_nodes`` is removed, then the largest strongly connected
    part of the rest is kept (ties: the part holding the lowest node).

    Returns
    -------
    tuple
        The new graph and ``kept``: for each of its nodes, the node's index in ``graph``.

    Raises
    ------
    ValueError
        If ``held_out_nodes`` is not one bool per node, or fewer than two nodes stay connected.
    """
    held = np.asarray(held_out_nodes)
    if held.shape != (graph.n_nodes,) or held.dtype != bool:
        raise ValueError(f"held_out_nodes must be a bool array of shape ({graph.n_nodes},), got "
                         f"{held.dtype} {held.shape}")
    keep = ~held[graph.edge_u] & ~held[graph.edge_v]
    G = nx.MultiDiGraph(crs=graph.crs)
    G.add_nodes_from((int(i), {"x": float(graph.x[i]), "y": float(graph.y[i]), "lon": float(graph.lon[i]),
                                "lat": float(graph.lat[i])}) for i in np.flatnonzero(~held))
    for e in np.flatnonzero(keep):
        G.add_edge(int(graph.edge_u[e]), int(graph.edge_v[e]), **_edge_attributes(graph, int(e)))
    parts = sorted(nx.strongly_connected_components(G), key=lambda c: (-len(c), min(c)))
    if not parts or len(parts[0]) < 2:
        raise ValueError(f"{graph.city}: removing the held-out area's roads leaves no two connected nodes; "
                         "hold out a smaller share")
    kept = np.array(sorted(parts[0]), dtype=np.int64)
    sub = G.subgraph(kept.tolist()).copy()
    return graph_from_networkx(sub, city=graph.city, source_digest=graph.source_digest), kept


def _edge_attributes(graph: RoadGraph, e: int) -> dict:
    """An edge of ``graph`` as :func:`~unav_core.maps.graph.graph_from_networkx` reads it back."""
    from shapely.geometry import LineString

    a, b = graph.geom_offsets[e], graph.geom_offsets[e + 1]
    return {"length": float(graph.edge_length[e]), "road_class": ROAD_CLASSES[int(graph.edge_class[e])],
            "bridge": bool(graph.edge_bridge[e]), "tunnel": bool(graph.edge_tunnel[e]),
            "name": str(graph.edge_name[e]), "geometry": LineString(np.c_[graph.geom_x[a:b], graph.geom_y[a:b]])}


@dataclass(frozen=True)
class OuterArea:
    """A test area outside the study circle: centre (metres, the graph's CRS), radius, and the
    direction (degrees, 0 = east, counter-clockwise) it lies in from the circle's centre."""

    x: float
    y: float
    radius_m: float
    direction_deg: float
    n_nodes: int

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point lies in the area."""
        return np.hypot(np.asarray(x) - self.x, np.asarray(y) - self.y) <= self.radius_m


def outer_area(x: np.ndarray, y: np.ndarray, *, centre: tuple[float, float], study_radius_m: float,
               radius_m: float = OUTER_RADIUS_M, margin_m: float = OUTER_MARGIN_M,
               n_directions: int = OUTER_DIRECTIONS) -> OuterArea:
    """Choose the outer test area from the road nodes ``(x, y)`` of a road file wider than the study circle.

    Candidates are discs of ``radius_m`` centred ``study_radius_m + margin_m + radius_m`` from
    ``centre`` (so they lie wholly outside the circle) in ``n_directions`` evenly spaced
    directions starting east; the one with the most nodes wins (ties: the first direction).

    Raises
    ------
    ValueError
        If no candidate holds a node (the road file does not reach beyond the circle).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    distance = study_radius_m + margin_m + radius_m
    angles = np.arange(n_directions) * 360.0 / n_directions
    cx = centre[0] + distance * np.cos(np.deg2rad(angles))
    cy = centre[1] + distance * np.sin(np.deg2rad(angles))
    counts = [int((np.hypot(x - a, y - b) <= radius_m).sum()) for a, b in zip(cx, cy)]
    best = int(np.argmax(counts))
    if counts[best] == 0:
        raise ValueError(f"no road node lies {study_radius_m + margin_m:.0f}-{distance + radius_m:.0f} m from the "
                         "centre: the road file does not reach beyond the study circle")
    return OuterArea(float(cx[best]), float(cy[best]), float(radius_m), float(angles[best]), counts[best])
