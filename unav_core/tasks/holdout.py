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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maps.graph import RoadGraph
from ..maps.routes import check_nodes
from .tasksets import TaskSet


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
