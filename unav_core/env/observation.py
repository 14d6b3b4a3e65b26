"""The observation of :mod:`unav_core.env` built from per-slot live quantities.

One builder for every producer of observations: the graph env (:class:`~unav_core.env.core.NavCore`
reads congestion and events from its recorded tables) and the closed-loop SUMO evaluation
(:mod:`unav_core.sumo_eval` reads them from the running simulation). The geometry, road-class
and goal features come from the graph here; the caller supplies, per env and slot, congestion,
obstacle seen and closure seen, and per env the ego quantities.
"""

from __future__ import annotations

import numpy as np

from ..maps.graph import RoadGraph
from ..maps.sources import ROAD_CLASSES
from .config import EGO_FEATURES, GOAL_FEATURES, ROAD_FEATURES, EnvConfig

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
        for arr in (self.out, self.x, self.y, self.geo, self.edge_v, self.node_roads, self.node_geo, self.node_next):
            arr.setflags(write=False)

    def slots(self, node: np.ndarray) -> np.ndarray:
        """``(N, K)`` edge ids of the out-road slots of each ``node`` (``m`` for an empty slot)."""
        return self.out.take(node, axis=0)

    def build(self, node: np.ndarray, goal: np.ndarray, prev: np.ndarray, *, congestion: np.ndarray,
              obstacle_seen: np.ndarray, closure_seen: np.ndarray, speed: np.ndarray, heading_cos: np.ndarray,
              heading_sin: np.ndarray, time_frac: np.ndarray, last_wait: np.ndarray,
              ) -> tuple[dict[str, np.ndarray], np.ndarray]:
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
        gd = np.sqrt(ex * ex + ey * ey) * np.float32(1.0 / cfg.dist_scale_m)
        roads[:, :, _F["end_goal_dist"]] = np.minimum(gd, cfg.obs_clip) * valid
        mask = np.empty((n, K + 1), dtype=bool)
        mask[:, :K] = (valid > 0) & ~closure_seen
        mask[:, K] = True
        ego = np.empty((n, len(EGO_FEATURES)), dtype=np.float32)
        ego[:, 0] = np.minimum(speed * (1.0 / cfg.speed_scale_mps), cfg.obs_clip)
        ego[:, 1], ego[:, 2] = heading_cos, heading_sin
        ego[:, 3] = time_frac
        ego[:, 4] = last_wait
        sc, clip = 1.0 / cfg.dist_scale_m, cfg.obs_clip
        gl = np.empty((n, len(GOAL_FEATURES)), dtype=np.float32)
        gl[:, 0] = np.clip(dx * sc, -clip, clip)
        gl[:, 1] = np.clip(dy * sc, -clip, clip)
        gl[:, 2] = np.minimum(dist * sc, clip)
        return {"roads": roads, "ego": ego, "goal": gl, "action_mask": mask.astype(np.float32)}, mask
