"""Shortest routes on a :class:`~unav_core.maps.graph.RoadGraph`: route trees, route edges, bridges
and edge bottleneck scores.

A *route tree* toward a set of target nodes holds, for every node and target, the first edge of
the shortest route (by length) from the node to the target (:func:`shortest_route_tree`, one
Dijkstra per target on the reversed graph). Walking it gives whole routes for many
(start, target) pairs at once (:func:`route_edges`), and counting the edges every route uses
gives a target-sampled edge betweenness (:func:`bottleneck_scores`).
"""

from __future__ import annotations

from typing import Protocol

import networkx as nx
import numpy as np
import scipy.sparse.csgraph as csgraph

from .graph import RoadGraph


class RouteTree(Protocol):
    """Anything holding a ``(targets, n_nodes)`` first-edge table (e.g. a task set's goal pool)."""

    @property
    def next_edge(self) -> np.ndarray:
        """``(P, n)`` int first edge of the shortest route from each node to target ``p``
        (-1 at the target itself and where it is unreachable)."""
        ...


def check_nodes(graph: RoadGraph, nodes: np.ndarray, what: str) -> None:
    """Raise ``ValueError`` naming the first of ``nodes`` that is not a node id of ``graph``."""
    bad = (nodes < 0) | (nodes >= graph.n_nodes)
    if bad.any():
        raise ValueError(f"{graph.city}: {what} node {int(nodes[bad][0])} is not in the graph "
                         f"(nodes are 0..{graph.n_nodes - 1})")


def edges_between(graph: RoadGraph, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Edge id ``u -> v`` for arrays of node pairs known to be adjacent."""
    cand = graph.out_edges[u]
    hit = (cand >= 0) & (graph.edge_v[np.maximum(cand, 0)] == v[:, None])
    return cand[np.arange(len(u)), hit.argmax(axis=1)]


def shortest_route_tree(graph: RoadGraph, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest routes (edge lengths as weights) from every node to each of ``targets``.

    Returns
    -------
    dist
        ``(P, n)`` float32 metres from each node to each target (inf: unreachable).
    next_edge
        ``(P, n)`` int32 first edge of that route (-1 at the target and where unreachable).

    Raises
    ------
    ValueError
        If a target is not a node of ``graph`` or an edge length is not positive and finite.
    """
    targets = np.asarray(targets, dtype=np.int64)
    check_nodes(graph, targets, "target")
    length = graph.edge_length
    bad = ~np.isfinite(length) | (length <= 0)
    if bad.any():
        e = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{graph.city}: edge {e} has length {length[e]!r}; edge lengths must be positive "
                         "and finite for shortest paths")
    rev = graph.csr().T.tocsr()
    dist, pred = csgraph.dijkstra(rev, directed=True, indices=targets, return_predecessors=True)
    # pred[p, v] is v's parent in the reversed tree, i.e. the next node from v toward target p.
    next_edge = np.full(pred.shape, -1, dtype=np.int32)
    for p in range(len(targets)):
        v = np.flatnonzero(pred[p] >= 0)
        next_edge[p, v] = edges_between(graph, v, pred[p, v])
    return dist.astype(np.float32), next_edge


def route_edges(graph: RoadGraph, tree: RouteTree, start: np.ndarray, target_row: np.ndarray) -> np.ndarray:
    """Edges of the shortest route from each ``start`` to target ``target_row`` of ``tree``,
    ``(n_routes, H)`` int32 padded with -1.

    All routes are walked at once (one vectorised step per hop).
    """
    cur = np.asarray(start, dtype=np.int64).copy()
    row = np.asarray(target_row, dtype=np.int64)
    cols = []
    while True:
        e = tree.next_edge[row, cur]
        if not (e >= 0).any():
            break
        cols.append(e)
        cur = np.where(e >= 0, graph.edge_v[np.maximum(e, 0)], cur)
    if not cols:
        return np.full((len(cur), 0), -1, dtype=np.int32)
    return np.stack(cols, axis=1).astype(np.int32)


def bridge_edges(graph: RoadGraph) -> np.ndarray:
    """``(m,)`` the edge (either direction) is a bridge of the undirected street graph:
    removing it disconnects the network (networkx ``bridges``)."""
    und = nx.Graph()
    und.add_edges_from(zip(graph.edge_u.tolist(), graph.edge_v.tolist()))
    cut = {frozenset(p) for p in nx.bridges(und)}
    return np.array([frozenset((u, v)) in cut for u, v in zip(graph.edge_u.tolist(), graph.edge_v.tolist())],
                    dtype=bool)


def bottleneck_scores(graph: RoadGraph, tree: RouteTree, *, n_targets: int, bridges: np.ndarray) -> np.ndarray:
    """``(m,)`` bottleneck score ``b(e)`` of each edge, in ``[0, 1]`` (the m term of paper Eq. 7).

    ``b = 1`` for ``bridges`` (from :func:`bridge_edges`); otherwise the number of shortest
    routes from *every* node to the first ``n_targets`` targets of ``tree`` that use the edge
    (all walked at once, i.e. target-sampled edge betweenness), divided by the maximum.
    """
    targets = np.arange(min(int(n_targets), tree.next_edge.shape[0]))
    row = np.repeat(targets, graph.n_nodes)
    cur = np.tile(np.arange(graph.n_nodes), len(targets))
    usage = np.zeros(graph.n_edges)
    while True:
        e = tree.next_edge[row, cur]
        live = e >= 0
        if not live.any():
            break
        usage += np.bincount(e[live], minlength=graph.n_edges)
        cur, row = graph.edge_v[e[live]], row[live]
    score = usage / usage.max() if usage.max() > 0 else usage
    return np.where(bridges, 1.0, score)
