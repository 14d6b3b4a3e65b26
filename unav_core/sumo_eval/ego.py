"""One ego vehicle driven by a policy through the running SUMO network, and its planner view.

The ego lives on the graph and in SUMO at once. On the graph it is at a node (the end of the
last road it committed to) and takes env steps: move to an out-road, wait, or be turned back
from a closed road. In SUMO it is a vehicle whose route is the chain of the committed roads'
SUMO edges. A decision is due when the route still to drive is shorter than the decision
distance (:class:`~unav_core.sumo_eval.ClosedLoopConfig`), when a hold ends, and at the start.

* Start: at the task's start time the policy chooses the first road at the start node; the
  vehicle is inserted at the start of that road (``departSpeed=0``). Roads without a SUMO edge,
  and SUMO pieces shorter than ``min_stop_edge_m`` at the start (inside a joined junction), are
  passed on the graph without moving in SUMO; the vehicle is inserted on the first longer one.
* Move: the road's SUMO edges are appended (``vehicle.setRoute``), joined by SUMO's fastest
  route where SUMO does not connect them directly (counted in ``bridged_edges``).
* Wait: a stop ``hold_gap_m`` before the end of the route's last edge (on the vehicle's lane if
  it is already on that edge, else the rightmost lane; on the last edge at least
  ``min_stop_edge_m`` long if the last ones are shorter, so the vehicle never stands across a
  junction); ``interval_s`` seconds after the vehicle stands, the next decision is taken and
  ``vehicle.resume`` lets it go. A wait chosen before the vehicle is on the road delays its
  insertion instead.
* Closed road (true state, whether or not the sensor saw it): the env's turn-back — the road is
  shown closed from then on at this node and the ego holds ``closure_turnback_s`` at the node.
  A road SUMO cannot reach from the route (no turn, no detour) is treated the same way; if no
  out-road of the node can be reached the episode fails (``"dead end in SUMO"``). A road that
  closes after the ego committed to it but before it entered it is taken back the same way.
* ``road_closures`` scenario: the env's closures on the vehicle's shortest route close the road
  for this ego only (the env places them per vehicle; closing SUMO lanes would close them for
  every episode of the batch), so SUMO traffic is not affected by them.
* Goal: once the goal's road is committed no more decisions are taken; success when SUMO
  reports the vehicle arrived at the end of its route.
* Ends: SUMO collision involving the ego (collision), the env's step limit (truncated), the
  time cap, or a SUMO fault (teleport, vehicle gone, insertion impossible, TraCI error), which
  fails the episode with the reason.

The observation is built by the env's own :class:`~unav_core.env.observation.ObservationBuilder` from
live quantities: congestion = live graph-edge speed / free-flow speed (``edge.getLastStepMeanSpeed``
over the road's SUMO pieces), obstacle seen = an obstacle vehicle of the events model stands on
the road now, closure seen = the road's lanes are closed now (or it turned the ego back), each
missed by the sensor with the env's ``sensor_miss_rate`` per (road, interval). Ego speed = mean
speed since the previous decision (decisions are one road apart), 0 after a hold and at the start.

What an ego shares with its SUMO run (:class:`~unav_core.sumo_eval.episode.World`, the
:class:`~unav_core.sumo_eval.episode.Task` it drives, the run's
:class:`~unav_core.sumo_eval.episode.StepEvents`) is in :mod:`unav_core.sumo_eval.episode`; its planner
view for planners is :class:`~unav_core.sumo_eval.ego_view.EgoView`.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..maps.routes import route_edges
from .ego_sensing import EgoSensing
from .ego_view import EgoView
from .episode import EGO_TYPE, Outcome, StepEvents, Task, World
from .live import EGO_PREFIX

_HOLD_S = 1e9  # stop duration; holds are ended by vehicle.resume


@dataclass
class _Commit:
    """Graph state before a committed move, to take it back if its road closes before entry."""

    edge: int
    route_pos: int
    node: int
    prev: int
    steps: int
    path: float
    hc: float
    hs: float
    has_h: bool


@dataclass
class _Hold:
    kind: str  # "wait" or "turnback"
    duration: float
    since: float | None = None  # SUMO time the vehicle stood still (None: not yet)


class Ego(EgoSensing):
    """One episode: the policy's decisions turned into a SUMO route (what it senses: :class:`EgoSensing`)."""

    def __init__(self, world: World, task: Task, policy: Any, uid: int) -> None:
        self.w, self.task, self.policy = world, task, policy
        self.vid = f"{EGO_PREFIX}{uid}_{task.index}"
        self.view = EgoView(self)
        self.uid = uid
        self.node, self.prev = task.start, -1
        self.steps, self.ret = 0, 0.0
        self.speed, self.hc, self.hs, self.has_h, self.last_wait = 0.0, 0.0, 0.0, False, False
        self.moved_last = False
        K = world.builder.K
        self.forced = np.zeros(K, dtype=bool)
        self.slot_edges = np.full(K, world.graph.n_edges, dtype=np.int64)
        self.mask = np.zeros(K + 1, dtype=bool)
        self.path = 0.0
        self.entered: list[int] = []  # graph edges entered, in order
        self.commits: list[_Commit] = []  # committed moves not yet entered
        self.route: list[str] = []  # SUMO edges of the route since insertion
        self.route_base = 0  # index in self.route of the vehicle's SUMO route index 0
        self.added_at: float | None = None
        self.uid_routes = 0
        self.inserted = False
        self.hold: _Hold | None = None
        self.goal_committed = False
        self.decided_at, self.decided_odo = task.start_s, 0.0
        self.odo, self.remaining, self.route_pos = 0.0, 0.0, 0
        self.waits = self.turnbacks = self.bridged = 0
        self.follow_s = 0.0  # seconds another ego was this one's leader
        self.trace: list[tuple[float, float]] = []
        self.outcome: Outcome | None = None
        self.end_s = task.start_s
        self._miss_k, self._miss = -1, np.zeros(0, dtype=bool)
        self.route_closed: dict[int, float] = {}  # road_closures scenario: graph edge -> SUMO end time
        if hasattr(policy, "reset"):
            policy.reset(1)

    # ---------------------------------------------------------------- simulation
    def after_step(self, t: float, step: StepEvents) -> None:
        """Read what SUMO did to the ego in the step that ended at ``t``."""
        ts, vid = self.w.ts, self.vid
        if self.added_at is None:
            return
        if vid in step.collided:
            self.abort(t, Outcome(collision=True, reason=f"collision with {step.collided[vid]}"))
            return
        if vid in step.teleported:
            self.abort(t, Outcome(failed=True, reason="teleport"))
            return
        if vid in step.arrived:
            self.odo += self.remaining
            if self.goal_committed:
                self.entered.extend(c.edge for c in self.commits)
                self.commits.clear()
                self.finish(t, Outcome(success=True))
            else:
                self.finish(t, Outcome(failed=True, reason="route ended"))
            return
        if vid in step.departed:
            self.inserted = True
        if not self.inserted:
            if vid not in step.pending or t - self.added_at > self.w.config.max_depart_delay_s:
                self.abort(t, Outcome(failed=True, reason="insertion failed"))
            return
        try:
            self.odo = ts.vehicle.getDistance(vid)
        except ts.TraCIException:  # not known to SUMO any more
            self.finish(t, Outcome(failed=True, reason="ego removed"))
            return
        self.route_pos = self.route_base + ts.vehicle.getRouteIndex(vid)
        if step.egos > 1:
            leader = ts.vehicle.getLeader(vid, self.w.config.ego_follow_m)
            if leader and leader[0].startswith(EGO_PREFIX):
                self.follow_s += self.w.config.step_length_s
        self.remaining = self._remaining()
        if int(t) % 5 == 0:
            x, y = ts.vehicle.getPosition(vid)
            self.trace.append(ts.simulation.convertGeo(x, y))
        self._entered_roads()
        if step.newly_closed:
            self._take_back(t, step.newly_closed)
        if self.hold is not None and self.hold.since is None and ts.vehicle.isStopped(vid):
            self.hold.since = t

    def _remaining(self) -> float:
        """Metres left to the end of the vehicle's route."""
        ts, vid = self.w.ts, self.vid
        pos = self.route_pos
        rest = sum(self.w.live.sumo_length[s] for s in self.route[pos + 1:])
        if ts.vehicle.getRoadID(vid).startswith(":"):
            return rest
        return rest + max(self.w.live.sumo_length[self.route[pos]] - ts.vehicle.getLanePosition(vid), 0.0)

    def _entered_roads(self) -> None:
        while self.commits and self.route_pos >= self.commits[0].route_pos:
            c = self.commits.pop(0)
            self.entered.append(c.edge)

    def _take_back(self, t: float, closed: set[int]) -> None:
        """A committed road closed before the ego entered it: back to its start node, turned back.

        A road the vehicle is already driving into (on the junction before it) is kept: it is
        entered, as in the env once a move has started.
        """
        hit = next((i for i, c in enumerate(self.commits) if c.edge in closed), None)
        if hit is None:
            return
        c = self.commits[hit]
        ts = self.w.ts
        if self.inserted and (self.route_pos >= c.route_pos or (
                self.route_pos + 1 == c.route_pos and ts.vehicle.getRoadID(self.vid).startswith(":"))):
            return
        self.commits = self.commits[:hit]
        self.route = self.route[:c.route_pos]
        if self.added_at is not None and not self.route:  # the first road, not on it yet: out, start again
            self._remove()
            self.added_at, self.inserted = None, False
        elif self.added_at is not None:
            self._set_route()
        self.node, self.prev, self.steps, self.path = c.node, c.prev, c.steps, c.path
        self.hc, self.hs, self.has_h = c.hc, c.hs, c.has_h
        self.goal_committed = False
        self.remaining = self._remaining() if self.inserted else self._route_length()
        self.forced[:] = False
        self.observe(t)
        self.forced[self.slot_edges == c.edge] = True
        self.steps += 1
        self._turned_back(t)

    def _set_route(self) -> None:
        """Give SUMO the route from the vehicle's current edge on (SUMO keeps the part already
        driven in its route list; ``route_base`` is where SUMO's list starts in ours)."""
        ts = self.w.ts
        ts.vehicle.setRoute(self.vid, self.route[self.route_pos:])
        self.route_base = len(self.route) - len(ts.vehicle.getRoute(self.vid))

    def _route_length(self) -> float:
        return sum(self.w.live.sumo_length[s] for s in self.route)

    def _remove(self) -> None:
        with contextlib.suppress(self.w.ts.TraCIException):  # already gone
            self.w.ts.vehicle.remove(self.vid)

    def finish(self, t: float, outcome: Outcome) -> None:
        rw = self.w.reward
        self.ret += rw.goal_bonus * outcome.success - rw.collision_penalty * outcome.collision
        self.outcome, self.end_s = outcome, t

    def abort(self, t: float, outcome: Outcome) -> None:
        """End the episode now (SUMO error, caps) and take the vehicle out of the simulation."""
        if self.added_at is not None:
            self._remove()
        self.finish(t, outcome)

    # ------------------------------------------------------------------ decisions
    def decision_due(self, t: float) -> bool:
        if self.outcome is not None or self.goal_committed:
            return False
        if self.hold is not None:
            return self.hold.since is not None and t - self.hold.since >= self.hold.duration - 1e-9
        if self.added_at is None:
            return True
        cfg = self.w.config
        speed = self.w.ts.vehicle.getSpeed(self.vid) if self.inserted else 0.0
        return self.remaining < cfg.decision_min_m + cfg.decision_time_s * speed

    def drive(self, t: float) -> None:
        """Take every decision due at SUMO time ``t``."""
        while self.outcome is None and self.decision_due(t):
            self._decide(t)
        if self.outcome is None and self.goal_committed and self.added_at is None:
            self.entered.extend(c.edge for c in self.commits)  # the goal lies in the start's junction cluster
            self.commits.clear()
            self.finish(t, Outcome(success=True))

    def _decide(self, t: float) -> None:
        w, K = self.w, self.w.builder.K
        if not self.moved_last:
            self.speed = 0.0  # after a wait, a turn-back and at the start (as in the env)
        elif t > self.decided_at:
            self.speed = (self.odo - self.decided_odo) / (t - self.decided_at)
        obs = self.observe(t)
        a = int(np.asarray(self.policy.act(obs, self.view)).reshape(-1)[0])
        if not (0 <= a <= K) or not self.mask[a]:
            raise ValueError(f"task {self.task.index}: action {a} is not allowed at node {self.node} "
                             f"(allowed: {np.flatnonzero(self.mask).tolist()}); use obs['action_mask']")
        resume = self.hold is not None and self.hold.since is not None
        node, heading = self.node, (self.hc, self.hs, self.has_h)
        self.decided_at, self.decided_odo = t, self.odo
        self.moved_last = False
        if a == K:
            reward = self._step_reward(node, node, moved=False, wait=True, heading=heading)
            self.steps += 1
            self.waits += 1
            self.last_wait = True
            self.speed = 0.0
            self._hold(t, _Hold("wait", w.interval_s), resume)
        else:
            e = int(self.slot_edges[a])
            closed = self._closed(e, t)
            joined = None if closed else self._join(e)
            if joined is None:
                reward = self._step_reward(node, node, moved=False, wait=False, heading=heading)
                self.forced[a] = True
                self.steps += 1
                if not closed and self._stranded(t):
                    self.abort(t, Outcome(failed=True, reason="dead end in SUMO"))
                    return
                self._turned_back(t, resume)
            else:
                reward = self._step_reward(node, int(w.graph.edge_v[e]), moved=True, wait=False, heading=heading,
                                           edge=e)
                self._move(e, joined, t, resume)
        self.ret += reward
        truncated = self.steps >= self.task.limit and not self.goal_committed
        if hasattr(self.policy, "observe"):
            self.policy.observe(np.array([reward], np.float32), np.array([False]), np.array([truncated]))
        if truncated:
            self.abort(t, Outcome(truncated=True, reason="step limit"))
            return
        if self.task.closure_steps and self.steps in self.task.closure_steps:
            self._close_route_ahead(t)

    def _join(self, e: int) -> list[str] | None:
        pieces = self.w.live.graph_to_sumo[e]
        if not pieces:
            return []
        joined = self.w.live.join(self.route[-1] if self.route else None, pieces, EGO_TYPE)
        if joined is None:
            return None
        edges, bridged = joined
        self.bridged += bridged
        return edges

    def _stop_edge(self) -> str:
        """Where a hold stands: the end of the route's last edge, or of the last edge ahead of the
        vehicle long enough to hold it (``min_stop_edge_m``) when the last ones are shorter (pieces
        inside junction clusters), so the vehicle never stands across a junction."""
        ahead = self.route[self.route_pos:] if self.inserted else self.route
        long = [s for s in ahead if self.w.live.sumo_length[s] >= self.w.config.min_stop_edge_m]
        return long[-1] if long else self.route[-1]

    def _stranded(self, t: float) -> bool:
        """No out-road of the node can ever be driven in SUMO from the route's end (none is merely
        closed, none is reachable): the graph continues where the SUMO network does not."""
        last = self.route[-1] if self.route else None
        for f in self.slot_edges[self.slot_edges < self.w.graph.n_edges].tolist():
            pieces = self.w.live.graph_to_sumo[f]
            if self._closed(f, t) or not pieces or self.w.live.join(last, pieces, EGO_TYPE) is not None:
                return False
        return True

    def _move(self, e: int, edges: list[str], t: float, resume: bool) -> None:
        w, ts = self.w, self.w.ts
        self.commits.append(_Commit(e, len(self.route), self.node, self.prev, self.steps, self.path,
                                    self.hc, self.hs, self.has_h))
        self.prev, self.node = self.node, int(w.graph.edge_v[e])
        self.steps += 1
        self.path += float(w.graph.edge_length[e])
        self.hc, self.hs, self.has_h = math.cos(w.graph.edge_heading[e]), math.sin(w.graph.edge_heading[e]), True
        self.last_wait = False
        self.moved_last = True
        self.forced[:] = False
        self.hold = None
        self.goal_committed = self.node == self.task.goal
        self.route.extend(edges)
        if self.added_at is None:
            self._insert(t)
        elif edges:
            self._set_route()
            self.remaining += sum(w.live.sumo_length[s] for s in edges)
            if resume:
                ts.vehicle.resume(self.vid)

    def _insert(self, t: float) -> None:
        """Put the vehicle on the road once its route has an edge it fits on (``min_stop_edge_m``);
        the pieces before that one lie inside the start's junction cluster and are passed on the graph
        (a car inserted on them would stand across the junction)."""
        w, ts = self.w, self.w.ts
        first = next((i for i, s in enumerate(self.route) if w.live.sumo_length[s] >= w.config.min_stop_edge_m), None)
        if first is None:
            return
        self.route = self.route[first:]
        for c in self.commits:
            c.route_pos = max(0, c.route_pos - first)
        route_id = f"{self.vid}_route{self.uid_routes}"
        self.uid_routes += 1
        ts.route.add(route_id, self.route)
        ts.vehicle.add(self.vid, route_id, typeID=EGO_TYPE, depart="now", departLane="best", departPos="base",
                       departSpeed="0")
        self.added_at = t
        self.remaining = self._route_length()

    def _turned_back(self, t: float, resume: bool = False) -> None:
        self.turnbacks += 1
        self.last_wait = False
        self.speed = 0.0
        self._hold(t, _Hold("turnback", self.w.env.closure_turnback_s), resume)

    def _hold(self, t: float, hold: _Hold, standing: bool) -> None:
        """Stand at the current node for ``hold.duration`` (a stop at the end of the route)."""
        ts = self.w.ts
        if standing or self.added_at is None:  # already standing, or not yet on the road: the clock starts now
            hold.since = t
        else:
            sid = self._stop_edge()
            on_it = self.inserted and self.route[self.route_pos] == sid
            lane = ts.vehicle.getLaneIndex(self.vid) if on_it and not ts.vehicle.getRoadID(self.vid).startswith(":") \
                else 0
            try:
                length = self.w.live.sumo_length[sid]
                pos = max(length - self.w.config.hold_gap_m, min(length, self.w.config.min_stop_edge_m))
                ts.vehicle.setStop(self.vid, sid, pos=pos, laneIndex=lane, duration=_HOLD_S)
            except ts.TraCIException:
                if hold.kind == "wait":
                    raise
                hold = None  # too close to brake for a turn-back: no time lost, decide again at once
        self.hold = hold

    def _step_reward(self, old: int, new: int, *, moved: bool, wait: bool, heading: tuple, edge: int = -1) -> float:
        """The env's reward (:meth:`RewardConfig.reward`, Eq. 5–6) of this decision; the goal bonus
        and the collision penalty are added when SUMO decides them (:meth:`finish`)."""
        rw, d = self.w.reward, self.w.goals.dist[self.task.goal_row]
        weight = float(np.asarray(rw.shaping_weight(1.0, np.array([self.task.level]), self.w.n_levels)).reshape(-1)[0])
        uturn = moved and new == self.prev
        hc, hs, has_h = heading
        cos_turn = 1.0
        if moved and has_h and not uturn:
            h = self.w.graph.edge_heading[edge]
            cos_turn = math.cos(h) * hc + math.sin(h) * hs
        return float(rw.reward(success=False, collision=False, d_old=float(d[old]), d_new=float(d[new]),
                               terminated=moved and new == self.task.goal, weight=weight, cos_turn=cos_turn,
                               uturn=float(uturn), stop_go=float(self.steps > 0 and self.last_wait != wait),
                               wait=float(wait)))

    def _close_route_ahead(self, t: float) -> None:
        """``road_closures`` scenario: close the road ``route_closure_ahead`` hops ahead on the
        current shortest route for ``route_closure_s``, for this ego only (as in the env, where these
        closures are placed per vehicle; closing the lanes in SUMO would close them for the other
        episodes of the batch too). The ego treats it like a closed road; SUMO traffic is unaffected."""
        route = route_edges(self.w.graph, self.w.goals, np.array([self.node]), np.array([self.task.goal_row]))[0]
        route = route[route >= 0]
        if len(route):
            e = int(route[min(self.w.env.route_closure_ahead, len(route) - 1)])
            self.route_closed[e] = t + self.w.env.route_closure_s
            self._take_back(t, {e})

    # ------------------------------------------------------------------- results
    def record(self) -> dict:
        o = self.outcome
        return {"policy": self.task.policy, "task_index": self.task.index, "scenario": self.task.scenario,
                "level": self.task.level, "realisation": self.task.realisation, "success": o.success,
                "collision": o.collision, "truncated": o.truncated, "failed": o.failed, "reason": o.reason,
                "travel_time_s": self.end_s - self.task.start_s, "path_length_m": self.odo,
                "graph_path_m": float(sum(self.w.graph.edge_length[e] for e in self.entered)),
                "shortest_length_m": self.task.shortest_m, "steps": self.steps, "return": self.ret,
                "waits": self.waits, "turnbacks": self.turnbacks, "bridged_edges": self.bridged,
                "ego_follow_s": self.follow_s,
                "start_s": self.task.start_s, "end_s": self.end_s,
                "graph_edges": [int(e) for e in self.entered], "trace_lonlat": [list(p) for p in self.trace]}
