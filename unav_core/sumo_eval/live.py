"""What the ego vehicles read from, and the events model does to, a running libsumo network.

:class:`LiveNetwork` turns SUMO edge mean speeds into graph-edge speeds (the recorded series'
aggregation, :class:`~unav_core.traffic.EdgePieces`: travel times of a graph edge's SUMO pieces
add up), knows which SUMO edges follow which, and joins route pieces that SUMO does not connect directly.

:class:`EventRealiser` plays one realisation of an :class:`~unav_core.traffic.events.EventTimeline`
in SUMO: an obstacle of type ``k`` on graph edge ``e`` during interval ``t`` is a stopped
vehicle of type ``unav_obstacle_k`` on one lane of ``e``'s middle SUMO piece (inserted when
SUMO's insertion checks allow, i.e. not inside another vehicle's braking distance, removed
when the interval ends without it); a closure closes every lane of every piece of ``e`` to
all vehicle classes (``lane.setDisallowed(["all"])``) and reroutes the background vehicles
whose remaining route crosses it. Events on graph edges without a SUMO edge (inside joined
junctions, about 2% of road length) cannot be realised and are dropped.
"""

from __future__ import annotations

import contextlib

import numpy as np

from ..maps.graph import RoadGraph
from ..traffic import EdgePieces
from ..traffic.events import OBSTACLE_TYPES
from .config import ClosedLoopConfig

EGO_PREFIX = "unav_ego_"
OBSTACLE_PREFIX = "unav_obs_"
OBSTACLE_TYPE = "unav_obstacle_{}"


class LiveNetwork:
    """Graph-edge view of the running SUMO network.

    Parameters
    ----------
    traci
        The ``libsumo`` module (started).
    graph
        The road graph.
    graph_to_sumo, sumo_length
        :attr:`~unav_core.traffic.SumoNetwork.graph_to_sumo` and ``sumo_length``.
    min_speed_mps
        Floor on speeds (the env's :attr:`~unav_core.env.EnvConfig.min_speed_mps`).
    """

    def __init__(self, traci, graph: RoadGraph, graph_to_sumo: list[list[str]], sumo_length: dict[str, float],
                 *, min_speed_mps: float) -> None:
        self.ts, self.graph = traci, graph
        self.graph_to_sumo, self.sumo_length = graph_to_sumo, sumo_length
        self.min_speed = float(min_speed_mps)
        self.pieces = EdgePieces(graph_to_sumo, sumo_length)
        self.covered = self.pieces.covered
        self._succ: dict[str, frozenset[str]] = {}
        self._all: np.ndarray | None = None

    def new_step(self) -> None:
        """Forget the speeds read in the previous simulation step."""
        self._all = None

    def speeds(self, edges: np.ndarray) -> np.ndarray:
        """Live mean speed (m/s) of graph ``edges``: ``ΣL_i / Σ(L_i / v_i)`` over their SUMO pieces,
        each ``v_i`` in ``[min_speed, free flow]``; free flow on edges without a SUMO edge."""
        if self._all is not None:
            return self._all[edges]
        g, get = self.graph, self.ts.edge.getLastStepMeanSpeed
        out = g.edge_speed[edges].astype(np.float64)
        for j, e in enumerate(np.asarray(edges).tolist()):
            pieces = self.graph_to_sumo[e]
            if pieces:
                vf = g.edge_speed[e]
                tt = sum(self.sumo_length[s] / min(max(get(s), self.min_speed), vf) for s in pieces)
                out[j] = sum(self.sumo_length[s] for s in pieces) / tt
        return out

    def all_speeds(self) -> np.ndarray:
        """``(m,)`` :meth:`speeds` of every graph edge (read once per simulation step)."""
        if self._all is None:
            get, pieces = self.ts.edge.getLastStepMeanSpeed, self.pieces
            v = np.clip(np.fromiter((get(s) for s in pieces.ids), float, len(pieces.ids)),
                        self.min_speed, self.graph.edge_speed[pieces.edge])
            self._all = pieces.edge_speed(v, self.graph.edge_speed)
        return self._all

    def successors(self, sid: str) -> frozenset[str]:
        """Normal SUMO edges reachable from the end of edge ``sid`` through one junction."""
        if sid not in self._succ:
            out = set()
            for i in range(self.ts.edge.getLaneNumber(sid)):
                out.update(link[0].rsplit("_", 1)[0] for link in self.ts.lane.getLinks(f"{sid}_{i}"))
            self._succ[sid] = frozenset(out)
        return self._succ[sid]

    def join(self, last: str | None, pieces: list[str], vtype: str) -> tuple[list[str], int] | None:
        """SUMO edges to append to a route ending in ``last`` so that it drives ``pieces`` next.

        Consecutive edges that SUMO does not connect directly (a turn netconvert did not build,
        pieces split by junction joining) are bridged by SUMO's own fastest route between them.
        Returns ``(edges, bridged)`` with the number of bridging edges, or ``None`` if SUMO has no
        route (a closed edge, or a turn that no detour can make).
        """
        out: list[str] = []
        bridged = 0
        for sid in pieces:
            if last is not None and sid not in self.successors(last):
                stage = self.ts.simulation.findRoute(last, sid, vType=vtype)
                if len(stage.edges) < 2:
                    return None
                out.extend(stage.edges[1:-1])
                bridged += len(stage.edges) - 2
            out.append(sid)
            last = sid
        return out, bridged


class EventRealiser:
    """Obstacles and closures of one event realisation, applied to SUMO interval by interval.

    Parameters
    ----------
    traci, live
        The started ``libsumo`` module and its :class:`LiveNetwork`.
    obstacle, closed
        ``(T, m)`` obstacle type codes and closures of the realisation.
    interval_s, t_offset_s
        Interval length and the SUMO time of interval 0's start (the background run's warm-up);
        before it interval 0 holds, after the last interval the last one holds (as in the env).
    config
        Obstacle sizes.
    seed
        Seed of obstacle lanes and positions.
    """

    def __init__(self, traci, live: LiveNetwork, obstacle: np.ndarray, closed: np.ndarray, *, interval_s: float,
                 t_offset_s: float, config: ClosedLoopConfig, seed: int) -> None:
        self.ts, self.live = traci, live
        self.obstacle, self.closed_tl = obstacle, closed
        self.interval_s, self.t_offset = float(interval_s), float(t_offset_s)
        self.rng = np.random.default_rng(seed)
        self.k = -1
        self.obst_vehicle: dict[int, tuple[str, int]] = {}  # graph edge -> (vehicle id, type)
        self._edge_of: dict[str, int] = {}  # obstacle vehicle id -> graph edge
        self.present: set[int] = set()  # graph edges whose obstacle vehicle is on the road now
        self.closed: set[int] = set()
        self._allowed: dict[str, tuple[str, ...]] = {}
        self._routes: set[str] = set()
        self._n = 0
        self.stats = {"obstacles_placed": 0, "obstacles_dropped": 0, "closures": 0, "reroutes": 0}
        for code in range(1, len(OBSTACLE_TYPES)):
            vt = OBSTACLE_TYPE.format(code)
            traci.vehicletype.copy("DEFAULT_VEHTYPE", vt)
            traci.vehicletype.setVehicleClass(vt, "ignoring")
            traci.vehicletype.setLength(vt, config.obstacle_length_m[code])
            traci.vehicletype.setWidth(vt, config.obstacle_width_m[code])
            traci.vehicletype.setMinGap(vt, 0.0)

    def interval(self, t: float) -> int:
        """Event interval of SUMO time ``t``."""
        k = int((t - self.t_offset) // self.interval_s)
        return min(max(k, 0), self.obstacle.shape[0] - 1)

    def departed(self, ids: set[str]) -> None:
        """Note obstacle vehicles SUMO inserted this step."""
        for vid in ids.intersection(self._edge_of):
            self.present.add(self._edge_of[vid])

    def update(self, t: float) -> set[int]:
        """Apply the events of SUMO time ``t``; returns the graph edges closed by this call."""
        k = self.interval(t)
        if k == self.k:
            return set()
        self.k = k
        self._set_obstacles(k)
        want = set(np.flatnonzero(self.closed_tl[k] & self.live.covered).tolist())
        opened, closing = self.closed - want, want - self.closed
        self._set_closed(closing, opened)
        return closing

    def _set_obstacles(self, k: int) -> None:
        ts = self.ts
        codes = self.obstacle[k]
        want = {int(e): int(codes[e]) for e in np.flatnonzero((codes > 0) & self.live.covered)}
        for e, (vid, code) in list(self.obst_vehicle.items()):
            if want.get(e) != code:
                with contextlib.suppress(ts.TraCIException):  # already gone (teleported)
                    ts.vehicle.remove(vid)
                del self.obst_vehicle[e], self._edge_of[vid]
                self.present.discard(e)
        for e, code in want.items():
            if e not in self.obst_vehicle:
                self._place_obstacle(e, code)

    def _place_obstacle(self, e: int, code: int) -> None:
        ts = self.ts
        pieces = self.live.graph_to_sumo[e]
        sid = pieces[len(pieces) // 2]
        length = self.live.sumo_length[sid]
        size = ts.vehicletype.getLength(OBSTACLE_TYPE.format(code))
        if length < size + 1.0:
            self.stats["obstacles_dropped"] += 1
            return
        lane = int(self.rng.integers(ts.edge.getLaneNumber(sid)))
        pos = size + float(self.rng.uniform(0.25, 0.75)) * (length - size)
        vid = f"{OBSTACLE_PREFIX}{e}_{self._n}"
        self._n += 1
        route = f"{OBSTACLE_PREFIX}route_{sid}"
        if route not in self._routes:
            ts.route.add(route, [sid])
            self._routes.add(route)
        try:
            ts.vehicle.add(vid, route, typeID=OBSTACLE_TYPE.format(code), depart="now", departLane=str(lane),
                           departPos=f"{pos - 0.5:.2f}", departSpeed="0")
            ts.vehicle.setStop(vid, sid, pos=pos, laneIndex=lane, duration=1e9)
        except ts.TraCIException:
            with contextlib.suppress(ts.TraCIException):
                ts.vehicle.remove(vid)
            self.stats["obstacles_dropped"] += 1
            return
        self.obst_vehicle[e] = (vid, code)
        self._edge_of[vid] = e
        self.stats["obstacles_placed"] += 1

    def _set_closed(self, closing: set[int], opened: set[int]) -> None:
        ts = self.ts
        for e in opened:
            for sid in self.live.graph_to_sumo[e]:
                for i in range(ts.edge.getLaneNumber(sid)):
                    lane = f"{sid}_{i}"
                    ts.lane.setAllowed(lane, list(self._allowed[lane]))
            self.closed.discard(e)
        if not closing:
            return
        shut: set[str] = set()
        for e in closing:
            for sid in self.live.graph_to_sumo[e]:
                shut.add(sid)
                for i in range(ts.edge.getLaneNumber(sid)):
                    lane = f"{sid}_{i}"
                    self._allowed.setdefault(lane, ts.lane.getAllowed(lane))
                    ts.lane.setDisallowed(lane, ["all"])
            self.closed.add(e)
            self.stats["closures"] += 1
        # Background vehicles heading into a closed edge take SUMO's fastest route around it.
        for vid in ts.vehicle.getIDList():
            if vid.startswith((EGO_PREFIX, OBSTACLE_PREFIX)):
                continue
            route = ts.vehicle.getRoute(vid)
            if not shut.isdisjoint(route[ts.vehicle.getRouteIndex(vid) + 1:]):
                try:
                    ts.vehicle.rerouteTraveltime(vid)
                    self.stats["reroutes"] += 1
                except ts.TraCIException:
                    pass  # its destination is closed: it waits, and SUMO teleports it if stuck
