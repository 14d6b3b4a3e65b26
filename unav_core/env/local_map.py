"""The local map of Algorithm 1 step 5 as an ego graph: the roads beyond each out-road slot.

For the road in slot ``j`` of the current node, its *ahead tree* is every road reachable from its
end node in 1 .. ``hops − 1`` further roads (hops 2 .. ``hops`` from the vehicle), without
immediate U-turns: ``K`` roads at hop 2, ``K²`` at hop 3, ... (``EnvConfig.local_map_roads``
per slot, empty places padded). Each road of the tree has the features of
:data:`~unav_core.env.config.LOCAL_MAP_FEATURES`:

=================  ===================================================================
``rel_cos/sin``    cos/sin of (road heading − bearing from the vehicle's node to the goal)
``length``         road length / ``length_scale_m`` (clipped)
``congestion``     recorded speed / free-flow speed now (the traffic feed, any distance)
``obstacle_seen``  an obstacle is sensed on it (its start within ``sensor_range_m``; misses apply)
``closure_seen``   it is sensed closed (same sensor)
``dead_end``       its end node has no road onward except back (a cul-de-sac)
``end_goal_dist``  straight-line distance from its end node to the goal / ``dist_scale_m``
``depth``          its hop count from the vehicle / ``hops``
``valid``          1 for a real road in this place
=================  ===================================================================

A graph (not a raster): the world is a road graph, the trees stay aligned with the action slots
(the policy's slot ``j`` embedding sees what lies beyond road ``j``), and building them is a few
gathers per step (a raster would be rasterised per env step and its CNN would re-learn the
connectivity from pixels). The network side is :class:`unav_core.agents.nets.LocalMapEncoder`.
Static tables are built once per graph and settings; the dynamic columns come from the caller
(the env core or the closed-loop SUMO ego), one array per quantity over all envs.
"""

from __future__ import annotations

import numpy as np

from ..maps.graph import RoadGraph
from .config import LOCAL_MAP_FEATURES, EnvConfig

_L = {name: i for i, name in enumerate(LOCAL_MAP_FEATURES)}


class EgoGraph:
    """Ahead trees of every road and the static columns of their features.

    Parameters
    ----------
    graph
        The road graph.
    config
        The env's settings (``K``, ``local_map_hops``, scales).
    out
        ``(n, K)`` out-road slots of every node (padding edge ``m``), as the observation builder lays them out.
    """

    def __init__(self, graph: RoadGraph, config: EnvConfig, out: np.ndarray) -> None:
        g, m, n = graph, graph.n_edges, graph.n_nodes
        self.cfg = config
        out_ext = np.vstack([out, np.full((1, out.shape[1]), m, dtype=np.int64)])  # row n: the padding node
        end = np.append(g.edge_v, n)  # the padding edge ends at the padding node
        tail = np.append(g.edge_u, n)
        level = np.arange(m + 1)[:, None]
        parts, depth = [], []
        for hop in range(2, int(config.local_map_hops) + 1):
            child = out_ext[end[level]]  # (m+1, width, K): the roads leaving each road of the last level
            child = np.where(end[child] == tail[level][..., None], m, child)  # no immediate U-turn
            level = child.reshape(m + 1, -1)
            parts.append(level)
            depth.append(np.full(level.shape[1], hop))
        self.ahead = np.concatenate(parts, axis=1)
        """``(m+1, S)`` edge ids of each road's ahead tree (padding ``m``); row ``m`` is all padding."""
        kids = out_ext[end[:m]]
        dead = ~((kids < m) & (end[kids] != tail[:m, None])).any(axis=1)
        static = np.zeros((m + 1, len(LOCAL_MAP_FEATURES)), dtype=np.float32)
        static[:m, _L["length"]] = np.minimum(g.edge_length / config.length_scale_m, config.obs_clip)
        static[:m, _L["dead_end"]] = dead
        static[:m, _L["valid"]] = 1.0
        self.static = static
        self.depth = (np.concatenate(depth) / float(config.local_map_hops)).astype(np.float32)
        for arr in (self.ahead, self.static, self.depth):
            arr.setflags(write=False)

    def edges(self, slots: np.ndarray) -> np.ndarray:
        """``(N, K, S)`` edge ids of the ahead trees of the ``(N, K)`` slot edges (padding ``m``)."""
        return self.ahead.take(slots, axis=0)

    def features(self, ahead: np.ndarray, geo: np.ndarray, bearing: tuple[np.ndarray, np.ndarray],
                 goal_xy: tuple[np.ndarray, np.ndarray], *, congestion: np.ndarray, obstacle_seen: np.ndarray,
                 closure_seen: np.ndarray) -> np.ndarray:
        """``(N, K, S, F)`` local-map features (module docstring).

        Parameters
        ----------
        ahead
            ``(N, K, S)`` from :meth:`edges`.
        geo
            ``(m+1, 4)`` per-edge heading cos, sin and end-node x, y (centred), the observation
            builder's table.
        bearing
            ``(N, 1)`` cos and sin of the bearing from each vehicle's node to its goal.
        goal_xy
            ``(N,)`` goal coordinates (centred).
        congestion, obstacle_seen, closure_seen
            ``(N, K, S)`` dynamic values on the ahead roads (ignored on padding).
        """
        cfg = self.cfg
        feats = self.static.take(ahead, axis=0)
        valid = feats[..., _L["valid"]]
        g = geo.take(ahead, axis=0)
        cb, sb = bearing[0][:, :, None], bearing[1][:, :, None]
        c, s = g[..., 0], g[..., 1]
        feats[..., _L["rel_cos"]] = (c * cb + s * sb) * valid
        feats[..., _L["rel_sin"]] = (s * cb - c * sb) * valid
        feats[..., _L["congestion"]] = congestion * valid
        feats[..., _L["obstacle_seen"]] = obstacle_seen * valid
        feats[..., _L["closure_seen"]] = closure_seen * valid
        ex = g[..., 2] - goal_xy[0][:, None, None].astype(np.float32)
        ey = g[..., 3] - goal_xy[1][:, None, None].astype(np.float32)
        gd = np.sqrt(ex * ex + ey * ey) * np.float32(1.0 / cfg.dist_scale_m)
        feats[..., _L["end_goal_dist"]] = np.minimum(gd, cfg.obs_clip) * valid
        feats[..., _L["depth"]] = self.depth * valid
        return feats
