"""The observation of :mod:`unav_core.env` built from per-slot live quantities.

One builder for every producer of observations: the graph env (:class:`~unav_core.env.core.NavCore`
reads congestion and events from its recorded tables) and the closed-loop SUMO evaluation
(:mod:`unav_core.sumo_eval` reads them from the running simulation). The geometry, road-class
and goal features come from the graph here; the caller supplies, per env and slot, congestion,
obstacle seen and closure seen, and per env the ego quantities. With ``EnvConfig.local_map`` the
caller also supplies those three quantities on the roads of each slot's ahead tree
(:class:`~unav_core.env.local_map.EgoGraph`, edges from :meth:`ObservationBuilder.ahead`); with
``EnvConfig.observe_position`` the builder appends Eq. 2's position to the ego features.
"""

from __future__ import annotations

import numpy as np

from ..maps.graph import RoadGraph
from ..maps.sources import ROAD_CLASSES
from .config import EGO_FEATURES, GOAL_FEATURES, ROAD_FEATURES, EnvConfig
from .local_map import EgoGraph

_F = {name: i for i, name in enumerate(ROAD_FEATURES)}
_G_COS, _G_SIN, _G_VX, _G_VY = 0, 1, 2, 3
"""Rows of ``node_geo`` (n, 4, K): heading cos/sin of each slot's road and its end node (centred)."""


class ObservationBuilder:
    """Static per-(graph, config) tables and the assembly of the observation dict.

    Parameters
    ----------
    graph
        The road graph.
    config
        The env's settings (``K``, scales, clip).

    Raises
    ------
    ValueError
        If a node has more out-roads than ``K``.
    """

    def __init__(self, graph: RoadGraph, config: EnvConfig) -> None:
        K = int(config.max_actions_roads)
        if graph.max_out_degree > K:
            raise ValueError(f"{graph.city}: a node has {graph.max_out_degree} out-roads but "
                             f"EnvConfig.max_actions_roads is {K}; raise K")
        self.graph, self.cfg, self.K = graph, config, K
        g, n, m = graph, graph.n_nodes, graph.n_edges
        out = np.full((n, K), m, dtype=np.int64)
        out[:, :g.max_out_degree] = np.where(g.out_edges >= 0, g.out_edges, m)
        x, y = g.x - g.x.mean(), g.y - g.y.mean()  # centred: float32 keeps mm precision
        # Road features that do not change, laid out as the observation (dynamic columns 0).
        rs = np.zeros((m + 1, len(ROAD_FEATURES)), dtype=np.float32)
        rs[:m, _F["length"]] = np.minimum(g.edge_length / config.length_scale_m, config.obs_clip)
        rs[np.arange(m), _F[ROAD_CLASSES[0]] + g.edge_class.astype(np.int64)] = 1.0
        rs[:m, _F["next_degree"]] = g.degree[g.edge_v] / K
        rs[:m, _F["valid"]] = 1.0
        geo = np.zeros((m + 1, 4), dtype=np.float32)
        geo[:m, _G_COS], geo[:m, _G_SIN] = np.cos(g.edge_heading), np.sin(g.edge_heading)
        geo[:m, _G_VX], geo[:m, _G_VY] = x[g.edge_v], y[g.edge_v]
        self.out, self.x, self.y, self.geo = out, x, y, geo
        self.edge_v = np.append(g.edge_v, -2)  # padding end node never equals a node or prev = -1
        self.node_roads = rs[out]
        self.node_geo = np.ascontiguousarray(geo[out].transpose(0, 2, 1))
        self.node_next = self.edge_v[out]
        # Eq. 2's X_t, Y_t: node coordinates normalised to [0, 1] within the study area's bounding box.
        span = np.maximum(np.array([np.ptp(g.x), np.ptp(g.y)]), 1e-9)
        self.position = ((np.stack([g.x, g.y], axis=1) - [g.x.min(), g.y.min()]) / span).astype(np.float32)
        self.ego_graph = EgoGraph(g, config, out) if config.local_map != "none" else None
        for arr in (self.out, self.x, self.y, self.geo, self.edge_v, self.node_roads, self.node_geo, self.node_next,
                    self.position):
            arr.setflags(write=False)

    def slots(self, node: np.ndarray) -> np.ndarray:
        """``(N, K)`` edge ids of the out-road slots of each ``node`` (``m`` for an empty slot)."""
        return self.out.take(node, axis=0)

    def ahead(self, slots: np.ndarray) -> np.ndarray:
        """``(N, K, S)`` edge ids of the local map's roads beyond each of the ``(N, K)`` ``slots``
        (padding ``m``).

        Raises
        ------
        ValueError
            If the env has no local map (``EnvConfig.local_map == "none"``).
        """
        if self.ego_graph is None:
            raise ValueError("ObservationBuilder.ahead: EnvConfig.local_map is 'none'; there is no local map")
        return self.ego_graph.edges(slots)

    def build(self, node: np.ndarray, goal: np.ndarray, prev: np.ndarray, *, congestion: np.ndarray,
              obstacle_seen: np.ndarray, closure_seen: np.ndarray, speed: np.ndarray, heading_cos: np.ndarray,
              heading_sin: np.ndarray, time_frac: np.ndarray, last_wait: np.ndarray,
              local_map: dict[str, np.ndarray] | None = None, visited: np.ndarray | None = None,
              route_length_m: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The observation (module docstring of :mod:`unav_core.env`) and the ``(N, K+1)`` action mask.

        Parameters
        ----------
        node, goal, prev
            ``(N,)`` current node, goal node and previous node (-1 at the start).
        congestion, obstacle_seen, closure_seen
            ``(N, K)`` per slot of :meth:`slots`: speed / free-flow speed in [0, 1], obstacle
            sensed, road sensed closed (masked); values on empty slots are ignored.
        speed, heading_cos, heading_sin, time_frac, last_wait
            ``(N,)`` ego features: mean speed on the last road (m/s), heading of the last road,
            steps / step limit, whether the last action was wait.
        local_map
            With ``EnvConfig.local_map``: ``edges`` (from :meth:`ahead`), ``congestion``,
            ``obstacle_seen`` and ``closure_seen``, each ``(N, K, S)``, on the ahead roads.
        visited
            With ``EnvConfig.observe_visited``: ``(N, K)`` the slot road's end node was visited
            in this episode.
        route_length_m
            With ``EnvConfig.privileged_route_length``: ``(N, K)`` graph shortest-path metres
            from each slot road's end to the goal; it replaces ``end_goal_dist``'s value.

        Raises
        ------
        ValueError
            If ``local_map``, ``visited`` or ``route_length_m`` is given without its switch in
            the config, or missing with it.
        """
        cfg, K = self.cfg, self.K
        n = len(node)
        roads = self.node_roads.take(node, axis=0)
        geo = self.node_geo.take(node, axis=0)
        gx, gy = self.x[goal], self.y[goal]
        dx, dy = gx - self.x[node], gy - self.y[node]
        dist = np.sqrt(dx * dx + dy * dy)
        inv = 1.0 / np.maximum(dist, 1e-9)
        cb = np.where(dist > 0, dx * inv, 1.0).astype(np.float32)[:, None]
        sb = (dy * inv).astype(np.float32)[:, None]
        valid = roads[:, :, _F["valid"]]
        c, s = geo[:, _G_COS], geo[:, _G_SIN]
        roads[:, :, _F["rel_cos"]] = c * cb + s * sb
        roads[:, :, _F["rel_sin"]] = s * cb - c * sb
        roads[:, :, _F["congestion"]] = congestion * valid
        roads[:, :, _F["obstacle_seen"]] = obstacle_seen * valid
        roads[:, :, _F["closure_seen"]] = closure_seen * valid
        roads[:, :, _F["u_turn"]] = self.node_next.take(node, axis=0) == prev[:, None]
        ex, ey = geo[:, _G_VX] - gx[:, None].astype(np.float32), geo[:, _G_VY] - gy[:, None].astype(np.float32)
        _check_given("privileged_route_length", cfg.privileged_route_length, "route_length_m", route_length_m)
        if cfg.privileged_route_length:  # privileged map knowledge (issue 21): d_geo from the road's end
            gd = np.asarray(route_length_m, dtype=np.float32) * np.float32(1.0 / cfg.dist_scale_m)
        else:
            gd = np.sqrt(ex * ex + ey * ey) * np.float32(1.0 / cfg.dist_scale_m)
        roads[:, :, _F["end_goal_dist"]] = np.minimum(gd, cfg.obs_clip) * valid
        _check_given("observe_visited", cfg.observe_visited, "visited", visited)
        if cfg.observe_visited:
            roads = np.concatenate([roads, (np.asarray(visited, dtype=np.float32) * valid)[:, :, None]], axis=-1)
        mask = np.empty((n, K + 1), dtype=bool)
        mask[:, :K] = (valid > 0) & ~closure_seen
        mask[:, K] = True
        if (local_map is None) != (self.ego_graph is None):
            raise ValueError(f"ObservationBuilder.build: EnvConfig.local_map is {cfg.local_map!r} but the local "
                             f"map's values were {'not ' if local_map is None else ''}given")
        if self.ego_graph is not None:
            lm = self.ego_graph.features(local_map["edges"], self.geo, (cb, sb), (gx, gy),
                                         congestion=local_map["congestion"],
                                         obstacle_seen=local_map["obstacle_seen"],
                                         closure_seen=local_map["closure_seen"])
            roads = np.concatenate([roads, lm.reshape(n, K, -1)], axis=-1)
        ego = np.empty((n, len(cfg.ego_features)), dtype=np.float32)
        ego[:, 0] = np.minimum(speed * (1.0 / cfg.speed_scale_mps), cfg.obs_clip)
        ego[:, 1], ego[:, 2] = heading_cos, heading_sin
        ego[:, 3] = time_frac
        ego[:, 4] = last_wait
        if cfg.observe_position:
            ego[:, len(EGO_FEATURES):] = self.position.take(node, axis=0)  # Eq. 2: X_t, Y_t (V_t is ego[:, 0])
        sc, clip = 1.0 / cfg.dist_scale_m, cfg.obs_clip
        gl = np.empty((n, len(GOAL_FEATURES)), dtype=np.float32)
        gl[:, 0] = np.clip(dx * sc, -clip, clip)
        gl[:, 1] = np.clip(dy * sc, -clip, clip)
        gl[:, 2] = np.minimum(dist * sc, clip)
        return {"roads": roads, "ego": ego, "goal": gl, "action_mask": mask.astype(np.float32)}, mask


def _check_given(switch: str, on: bool, name: str, value: np.ndarray | None) -> None:
    """``ValueError`` unless ``value`` is given exactly when ``EnvConfig.<switch>`` is on."""
    if on != (value is not None):
        raise ValueError(f"ObservationBuilder.build: EnvConfig.{switch} is {on} but {name} was "
                         f"{'not ' if value is None else ''}given")
