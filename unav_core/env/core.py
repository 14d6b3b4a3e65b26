"""State and vectorised dynamics of N vehicles, shared by the single and the batched env.

Every per-step quantity is one numpy operation over all envs. The core's state has two named
parts (:mod:`unav_core.env.state`): the read-only :class:`CoreTables` of its world and settings,
and the :class:`Vehicles` arrays updated in place; :meth:`NavCore.step` runs four stages in order
(enter the road, reward, advance, events).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..tasks.curriculum import TaskSampler, UniformSampler
from .config import EnvConfig, RewardConfig
from .state import CLOSED_BIT, OBSTACLE_BITS, CoreTables, Vehicles, core_tables
from .world import NavWorld


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@dataclass(frozen=True, eq=False)
class RoadEntry:
    """What each vehicle's action did at the road it chose this step: ``(N,)`` arrays."""

    move: np.ndarray
    """bool: the action drives a road (not a wait)."""
    edge: np.ndarray
    """int64: the road taken (the padding edge for a wait)."""
    turned: np.ndarray
    """bool: the road was closed though not sensed so; the vehicle turned back to its node."""
    collide: np.ndarray
    """bool: the road held an obstacle and the vehicle collided on entering it."""
    arrive: np.ndarray
    """bool: the vehicle drove the road to its end node."""
    node: np.ndarray
    """int64: node after the step (the end node where ``arrive``, else the current node)."""
    dt: np.ndarray
    """float64: seconds the step took (travel, turn-back or wait)."""
    goal_distance_m: np.ndarray
    """float64: d_geo of ``node`` to the goal (graph shortest-path metres, precomputed)."""


class NavCore:
    """N vehicles on one :class:`NavWorld` (see :mod:`unav_core.env` for the MDP).

    Attributes
    ----------
    tables
        The read-only lookup tables of the world under ``config`` (shared between cores).
    vehicles
        The per-vehicle arrays, updated in place.
    rng, salt, next_episode_id, any_turned_back, progress
        The scalar state: episode RNG, the sensor-miss hash's salt, the next episode id, whether
        any vehicle was ever turned back (skips the turn-back bookkeeping until then) and the
        training progress of the shaping schedule.
    """

    def __init__(self, world: NavWorld, num_envs: int, sampler: TaskSampler | None,
                 config: EnvConfig, reward: RewardConfig) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
        self.world, self.graph, self.tasks = world, world.graph, world.tasks
        self.cfg, self.rew = config, reward
        self.num_envs, self.n_slots = int(num_envs), int(config.max_actions_roads)
        self.n_closures = len(config.route_closure_at)
        self.sampler = sampler if sampler is not None else UniformSampler(world.tasks.indices(split="train"))
        self.tables: CoreTables = core_tables(world, config)
        self.builder = self.tables.builder
        self.vehicles = Vehicles.zeros(self.num_envs, self.n_slots, self.n_closures, self.tables.pad_edge,
                                       visited_nodes=self.graph.n_nodes if config.observe_visited else 0)
        self.horizon_s = self.tables.n_intervals * world.interval_s
        self.all_rows = np.arange(self.num_envs)
        self.rng = np.random.default_rng()
        self.salt = np.uint64(0)
        self.next_episode_id = 0
        self.any_turned_back = False
        self.progress = 1.0

    # ----------------------------------------------------------------- episodes
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)
        self.salt = np.uint64(self.rng.integers(0, 2**63))
        self.next_episode_id = 0

    def start(self, envs: np.ndarray, task_idx: np.ndarray | None = None) -> None:
        """Begin new episodes in ``envs`` (tasks from the sampler unless given)."""
        k = len(envs)
        if k == 0:
            return
        t, v, tab = self.tasks, self.vehicles, self.tables
        if task_idx is None:
            task_idx = self.sampler.sample(self.rng, k)
        task_idx = np.asarray(task_idx)
        if task_idx.shape != (k,) or not np.issubdtype(task_idx.dtype, np.integer) \
                or np.any((task_idx < 0) | (task_idx >= len(t))):
            raise ValueError(f"task indices must be {k} integers in 0..{len(t) - 1}, got {task_idx!r}")
        v.task[envs] = task_idx
        v.node[envs] = t.start[task_idx]
        v.goal[envs] = t.goal[task_idx]
        v.goal_index[envs] = t.goal_index[task_idx]
        v.prev_node[envs] = -1
        if self.cfg.start_time == "random":
            v.time_s[envs] = v.start_time_s[envs] = self.rng.uniform(0.0, self.horizon_s, size=k)
        else:
            v.time_s[envs] = v.start_time_s[envs] = np.mod(t.traffic_time_s[task_idx], self.horizon_s)
        v.realisation[envs] = self.rng.integers(0, tab.n_realisations, size=k)
        scenario = t.scenario[task_idx].astype(np.int64)
        v.scenario[envs] = scenario
        v.traffic_series[envs] = self.world.scenario_traffic[scenario]
        v.event_timeline[envs] = self.world.scenario_events[scenario]
        v.task_level[envs] = t.level[task_idx]
        v.step_limit[envs] = tab.task_step_limit[task_idx]
        for arr in (v.steps, v.waits, v.episode_return, v.path_m, v.speed_mps, v.heading_cos, v.heading_sin,
                    v.has_heading, v.last_wait):
            arr[envs] = 0
        v.episode_id[envs] = self.next_episode_id + np.arange(k)
        self.next_episode_id += k
        v.closure_edge[envs] = tab.pad_edge
        v.closure_until_s[envs] = 0.0
        v.closure_last_end_s[envs] = 0.0
        at = np.ceil(np.asarray(self.cfg.route_closure_at)[None, :] * t.hops[task_idx, None]).astype(np.int64)
        route = tab.scenario_route_closures[scenario]
        v.closure_step[envs] = np.where(route[:, None], np.maximum(at, 1), -1)
        v.closure_next_step[envs] = np.where(route, v.closure_step[envs].min(axis=1, initial=2**62), -1)
        v.goal_distance_m[envs] = t.dist_to_goal[t.goal_index[task_idx], t.start[task_idx]]
        if self.any_turned_back:
            v.turned_back[envs] = False
        if self.cfg.observe_visited:
            v.visited[envs] = False
            v.visited[envs, v.node[envs]] = True

    def _interval(self, t: np.ndarray) -> np.ndarray:
        """Traffic interval of simulated times ``t`` (the last interval holds after the horizon)."""
        return np.minimum((t * (1.0 / self.tables.interval_s)).astype(np.int64), self.tables.n_intervals - 1)

    def _event_row(self, rows, interval: np.ndarray) -> np.ndarray:
        v = self.vehicles
        return self.tables.event_row(v.event_timeline[rows], v.realisation[rows], interval)

    def _miss_clock(self, rows, interval: np.ndarray) -> np.ndarray:
        """What a sensor miss is redrawn on (``EnvConfig.sensor_miss_redraw``): the traffic
        ``interval``, or the episode's step count of ``rows``."""
        return self.vehicles.steps[rows] if self.cfg.sensor_miss_redraw == "step" else interval

    def _missed(self, episode_id: np.ndarray, e: np.ndarray, interval: np.ndarray) -> np.ndarray:
        """Sensor misses, a deterministic hash of (episode, edge, ``interval``: the miss clock of
        :meth:`_miss_clock`) — the same in obs and planner view."""
        if self.cfg.sensor_miss_rate == 0:
            return np.zeros(np.broadcast_shapes(np.shape(episode_id), np.shape(e), np.shape(interval)), dtype=bool)
        z = (np.asarray(episode_id).astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
             + np.asarray(e).astype(np.uint64) * np.uint64(0xD6E8FEB86659FD93)
             + np.asarray(interval).astype(np.uint64) * np.uint64(0xA0761D6478BD642F) + self.salt)
        return (_mix64(z) >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53) < self.cfg.sensor_miss_rate

    def _route_closed(self, rows: np.ndarray, e: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Env-placed closures (``road_closures`` scenario) on edges ``e`` (k, j) of ``rows`` at times ``t``."""
        v = self.vehicles
        active = v.closure_until_s[rows] > t[:, None]
        return ((e[:, :, None] == v.closure_edge[rows][:, None, :]) & active[:, None, :]).any(axis=2)

    def _closure_rows(self, rows) -> np.ndarray:
        """Positions within ``rows`` whose env has an active env-placed closure."""
        return np.flatnonzero(self.vehicles.closure_last_end_s[rows] > self.vehicles.time_s[rows])

    # ------------------------------------------------------------- observation
    def observe(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Observation of ``rows`` (all envs by default); also refreshes their action masks."""
        v, tab = self.vehicles, self.tables
        ridx = self.all_rows if rows is None else rows
        rows = slice(None) if rows is None else rows
        node, t = v.node[rows], v.time_s[rows]
        slot_edge = self.builder.slots(node)
        interval = self._interval(t)
        event_row = self._event_row(rows, interval)
        traffic_row = tab.traffic_row(v.traffic_series[rows], interval)
        v.event_row[rows], v.traffic_row[rows] = event_row, traffic_row
        clock = self._miss_clock(rows, interval)
        obstacle_seen, closure_seen = self._sensed(ridx, rows, slot_edge, event_row, clock)
        if self.any_turned_back:
            closure_seen |= v.turned_back[rows]
        local_map = None
        if self.builder.ego_graph is not None:
            local_map = self._local_map(ridx, rows, node, slot_edge, event_row, traffic_row, clock)
        obs, mask = self.builder.build(
            node, v.goal[rows], v.prev_node[rows], congestion=tab.congestion.take(traffic_row[:, None] + slot_edge),
            obstacle_seen=obstacle_seen, closure_seen=closure_seen, speed=v.speed_mps[rows],
            heading_cos=v.heading_cos[rows], heading_sin=v.heading_sin[rows],
            time_frac=v.steps[rows] / v.step_limit[rows], last_wait=v.last_wait[rows], local_map=local_map,
            **self._beyond_paper_views(rows, slot_edge))
        v.slot_edge[rows] = slot_edge
        v.action_mask[rows] = mask
        return obs

    def _beyond_paper_views(self, rows, slot_edge: np.ndarray) -> dict[str, np.ndarray]:
        """The mechanism ladders' extra views (issue 21), where switched on: ``visited`` (the slot
        road's end node visited in the episode) and ``route_length_m`` (d_geo from its end)."""
        v, tab, out = self.vehicles, self.tables, {}
        if not (self.cfg.observe_visited or self.cfg.privileged_route_length):
            return out
        end = tab.edge_end.take(slot_edge)
        real = end >= 0  # the padding edge ends at −2
        end = np.where(real, end, 0)
        if self.cfg.observe_visited:
            out["visited"] = np.take_along_axis(v.visited[rows], end, axis=1) & real
        if self.cfg.privileged_route_length:
            out["route_length_m"] = np.where(
                real, tab.goal_distance.take(v.goal_index[rows][:, None] * self.graph.n_nodes + end), 0.0)
        return out

    def _sensed(self, ridx: np.ndarray, rows, edges: np.ndarray, event_row: np.ndarray, clock: np.ndarray,
                in_range: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle and closure sensed now on ``edges`` ``(k, J)`` of ``rows`` (``ridx``: their env
        indices): the events and env-placed closures, where ``in_range`` (default: everywhere),
        less the sensor's misses (drawn on the miss ``clock``, :meth:`_miss_clock`)."""
        v, tab = self.vehicles, self.tables
        code = tab.event_code.take(event_row[:, None] + edges)
        obstacle_seen = (code & OBSTACLE_BITS) != 0
        closure_seen = (code & CLOSED_BIT) != 0
        cr = self._closure_rows(rows)
        if len(cr):
            closure_seen[cr] |= self._route_closed(ridx[cr], edges[cr], v.time_s[rows][cr])
        if in_range is not None:
            obstacle_seen &= in_range
            closure_seen &= in_range
        present = obstacle_seen | closure_seen
        if present.any():
            i, j = np.nonzero(present)
            hit = self._missed(v.episode_id[ridx[i]], edges[i, j], clock[i])
            obstacle_seen[i[hit], j[hit]] = False
            closure_seen[i[hit], j[hit]] = False
        return obstacle_seen, closure_seen

    def _local_map(self, ridx: np.ndarray, rows, node: np.ndarray, slot_edge: np.ndarray, event_row: np.ndarray,
                   traffic_row: np.ndarray, clock: np.ndarray) -> dict[str, np.ndarray]:
        """The local map's live values on the roads ahead of each slot (``EnvConfig.local_map``):
        congestion from the traffic feed; obstacles and closures sensed on the roads that start
        within ``sensor_range_m`` of the vehicle (the planner view's sensor, misses included)."""
        tab = self.tables
        ahead = self.builder.ahead(slot_edge)  # (k, K, S)
        flat = ahead.reshape(len(node), -1)
        real = flat < tab.pad_edge
        tail = np.where(real, flat, 0)
        dx = tab.tail_x.take(tail) - tab.node_x.take(node)[:, None]
        dy = tab.tail_y.take(tail) - tab.node_y.take(node)[:, None]
        in_range = real & (dx * dx + dy * dy <= self.cfg.sensor_range_m ** 2)
        obstacle_seen, closure_seen = self._sensed(ridx, rows, flat, event_row, clock, in_range)
        return {"edges": ahead, "congestion": tab.congestion.take(traffic_row[:, None] + flat).reshape(ahead.shape),
                "obstacle_seen": obstacle_seen.reshape(ahead.shape), "closure_seen": closure_seen.reshape(ahead.shape)}

    # -------------------------------------------------------------------- step
    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every vehicle by one action; returns reward, terminated, truncated, stats."""
        a = self._checked_actions(actions)
        entry = self._enter_road(a)
        reward, success, terminated = self._reward(entry)
        self._advance(entry, reward)
        truncated = ~terminated & (self.vehicles.steps >= self.vehicles.step_limit)
        self._events(a, entry, live=~(terminated | truncated))
        return reward.astype(np.float32), terminated, truncated, {"success": success, "collision": entry.collide}

    def _checked_actions(self, actions) -> np.ndarray:
        """``actions`` as an array, or ``ValueError`` naming the first env whose action is not allowed."""
        N, K, mask = self.num_envs, self.n_slots, self.vehicles.action_mask
        a = np.asarray(actions)
        if a.shape != (N,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be an integer array of shape ({N},), got shape {a.shape} dtype {a.dtype}")
        bad = (a < 0) | (a > K)
        if not bad.any():
            bad = ~mask.reshape(-1).take(self.all_rows * (K + 1) + a)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"env {i}: action {int(a[i])} is not allowed at node {int(self.vehicles.node[i])} "
                             f"(allowed: {np.flatnonzero(mask[i]).tolist()}); use info['action_mask']")
        return a

    def _enter_road(self, a: np.ndarray) -> RoadEntry:
        """Stage 1: each vehicle enters the road of its action's slot at the time of its last
        observation — turned back if the road is closed, colliding with the obstacle's
        probability, else driving it at the recorded travel time; a wait lasts one interval."""
        v, tab, K, rows = self.vehicles, self.tables, self.n_slots, self.all_rows
        move = a < K
        e = np.where(move, v.slot_edge.reshape(-1).take(rows * K + np.minimum(a, K - 1)), tab.pad_edge)
        code = tab.event_code.take(v.event_row + e)  # entry time = time of the last observation
        closed = (code & CLOSED_BIT) != 0
        cr = self._closure_rows(rows)
        if len(cr):
            closed[cr] |= self._route_closed(cr, e[cr, None], v.time_s[cr])[:, 0]
        turned = move & closed
        go = move & ~closed
        p_col = tab.collision_prob.reshape(-1).take(v.event_timeline * (OBSTACLE_BITS + 1) + (code & OBSTACLE_BITS))
        collide = go & (self.rng.random(self.num_envs) < p_col)
        arrive = go & ~collide
        travel = tab.travel_time.take(v.traffic_row + e)
        dt = np.where(go, travel, np.where(turned, self.cfg.closure_turnback_s, self.world.interval_s))
        node = np.where(arrive, tab.edge_end.take(e), v.node)
        d_new = tab.goal_distance.take(v.goal_index * self.graph.n_nodes + node).astype(np.float64)
        return RoadEntry(move=move, edge=e, turned=turned, collide=collide, arrive=arrive, node=node, dt=dt,
                         goal_distance_m=d_new)

    def _reward(self, entry: RoadEntry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stage 2: the Eq. 5–6 reward of the step (from the state before it); also returns
        success and terminated."""
        v, tab, arrive, rw = self.vehicles, self.tables, entry.arrive, self.rew
        uturn = arrive & (entry.node == v.prev_node)
        # R_smooth: heading change against the previous road, U-turns, stop-go switches.
        hc, hs = tab.heading_cos.take(entry.edge), tab.heading_sin.take(entry.edge)  # heading of the road taken
        cos_turn = np.where(arrive & v.has_heading & ~uturn, hc * v.heading_cos + hs * v.heading_sin, 1.0)
        stop_go = (v.steps > 0) & (v.last_wait == entry.move)
        success = arrive & (entry.node == v.goal)
        terminated = success | entry.collide
        # Eq. 5: shaping on d_geo, the graph shortest-path distance to the goal (precomputed).
        w = rw.shaping_weight(self.progress, v.task_level, self.tasks.n_levels)
        reward = rw.reward(success=success, collision=entry.collide, d_old=v.goal_distance_m,
                           d_new=entry.goal_distance_m, terminated=terminated, weight=w, cos_turn=cos_turn,
                           uturn=uturn, stop_go=stop_go, wait=~entry.move, dt_s=entry.dt)
        return reward, success, terminated

    def _advance(self, entry: RoadEntry, reward: np.ndarray) -> None:
        """Stage 3: move each vehicle to its node after the step; advance its d_geo, clock,
        counters, path, speed, heading and return."""
        v, tab, arrive = self.vehicles, self.tables, entry.arrive
        v.prev_node[:] = np.where(arrive, v.node, v.prev_node)
        v.node[:] = entry.node
        if self.cfg.observe_visited:
            v.visited[self.all_rows, entry.node] = True
        v.goal_distance_m[:] = entry.goal_distance_m
        v.time_s[:] = v.time_s + entry.dt
        v.steps[:] = v.steps + 1
        v.waits[:] = v.waits + ~entry.move
        length = tab.edge_length.take(entry.edge)
        v.path_m[:] = v.path_m + np.where(arrive, length, 0.0)
        v.speed_mps[:] = np.where(arrive, length / np.maximum(entry.dt, 1e-9), 0.0)
        v.heading_cos[:] = np.where(arrive, tab.heading_cos.take(entry.edge), v.heading_cos)
        v.heading_sin[:] = np.where(arrive, tab.heading_sin.take(entry.edge), v.heading_sin)
        v.has_heading[:] = v.has_heading | arrive
        v.last_wait[:] = ~entry.move
        v.episode_return[:] = v.episode_return + reward

    def _events(self, a: np.ndarray, entry: RoadEntry, live: np.ndarray) -> None:
        """Stage 4: remember the roads vehicles were turned back from (shown closed until they
        leave the node) and place the ``road_closures`` scenario's closures on the live episodes."""
        v = self.vehicles
        if self.any_turned_back:
            v.turned_back[:] &= ~entry.arrive[:, None]
        if entry.turned.any():
            v.turned_back[self.all_rows[entry.turned], a[entry.turned]] = True
            self.any_turned_back = True
        if self.n_closures:
            self._place_route_closures(live)

    def _place_route_closures(self, live: np.ndarray) -> None:
        """``road_closures`` scenario: close the road ``route_closure_ahead`` hops ahead on the
        vehicle's current shortest route (the goal's shortest-path tree) for ``route_closure_s``."""
        v, tab = self.vehicles, self.tables
        due = np.flatnonzero((v.closure_next_step == v.steps) & live)
        if not len(due):
            return
        hit = v.closure_step[due] == v.steps[due, None]
        envs, slots = due[np.nonzero(hit)[0]], np.nonzero(hit)[1]
        later = np.where(v.closure_step[due] > v.steps[due, None], v.closure_step[due], np.iinfo(np.int64).max)
        v.closure_next_step[due] = later.min(axis=1)
        cur, gi, n = v.node[envs], v.goal_index[envs], self.graph.n_nodes
        e = np.full(len(envs), -1, dtype=np.int64)
        for _ in range(self.cfg.route_closure_ahead + 1):
            nxt = tab.next_edge.take(gi * n + cur).astype(np.int64)
            ok = nxt >= 0
            e = np.where(ok, nxt, e)
            cur = np.where(ok, tab.edge_end[np.maximum(nxt, 0)], cur)
        place = e >= 0
        v.closure_edge[envs[place], slots[place]] = e[place]
        v.closure_until_s[envs[place], slots[place]] = v.time_s[envs[place]] + self.cfg.route_closure_s
        v.closure_last_end_s[envs[place]] = v.time_s[envs[place]] + self.cfg.route_closure_s

    def episode_stats(self, done: np.ndarray, stats: dict[str, np.ndarray], truncated: np.ndarray) -> dict:
        """``info["episode"]``: (N,) arrays, valid where ``done``."""
        v = self.vehicles
        return {
            "done": done, "success": stats["success"] & done, "collision": stats["collision"] & done,
            "truncated": truncated & done, "return": v.episode_return.copy(), "steps": v.steps.copy(),
            "waits": v.waits.copy(),
            "path_length_m": v.path_m.copy(), "shortest_length_m": self.tasks.shortest_m[v.task],
            "travel_time_s": v.time_s - v.start_time_s, "task_index": v.task.copy(),
            "level": v.task_level.copy(), "scenario": v.scenario.copy(), "episode_id": v.episode_id.copy(),
        }

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        """The mutable state (copies): the vehicle arrays (empty ones left out: the weights-only
        checkpoint loader refuses them), the scalar state and the task sampler."""
        vehicles = {k: a.copy() for k, a in self.vehicles.arrays().items() if a.size}  # empty: nothing to keep
        return {"num_envs": self.num_envs, "vehicles": vehicles,
                "rng": self.rng, "salt": self.salt, "next_episode_id": self.next_episode_id,
                "any_turned_back": self.any_turned_back, "progress": self.progress, "sampler": self.sampler}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        Raises
        ------
        ValueError
            If the state was saved from a core with another number of vehicles.
        """
        if state["num_envs"] != self.num_envs:
            raise ValueError(f"checkpoint has {state['num_envs']} envs, this env has {self.num_envs}")
        for name, arr in self.vehicles.arrays().items():
            if arr.size:
                arr[...] = state["vehicles"][name]
        self.rng, self.salt, self.next_episode_id = state["rng"], state["salt"], state["next_episode_id"]
        self.any_turned_back, self.progress = state["any_turned_back"], state["progress"]
        self.sampler = state["sampler"]

    # ------------------------------------------------------------ planner view
    def sensed_edge_cost(self, i: int) -> np.ndarray:
        """Travel seconds now on every edge, inf where env ``i``'s sensor sees an obstacle or closure."""
        v, tab, m, row = self.vehicles, self.tables, self.tables.pad_edge, np.array([i])
        interval = int(self._interval(v.time_s[row])[0])
        clock = int(self._miss_clock(row, np.array([interval]))[0])
        cost = tab.travel_time[tab.traffic_row(v.traffic_series[i], interval):][:m].astype(np.float64)
        x0, y0 = tab.node_x[v.node[i]], tab.node_y[v.node[i]]
        near = np.flatnonzero(np.hypot(tab.tail_x - x0, tab.tail_y - y0) <= self.cfg.sensor_range_m)
        near = np.union1d(near, v.slot_edge[i][v.slot_edge[i] < m])
        code = tab.event_code[self._event_row(i, interval) + near]
        present = code != 0
        if len(self._closure_rows(row)):
            present |= self._route_closed(row, near[None, :], v.time_s[row])[0]
        seen = present & ~self._missed(v.episode_id[i], near, clock)
        cost[near[seen]] = np.inf
        cost[v.slot_edge[i][v.turned_back[i]]] = np.inf
        return cost

    def events_now(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Edges holding an obstacle and closed edges (true state) in env ``i`` now."""
        v, m = self.vehicles, self.tables.pad_edge
        base = self._event_row(i, int(self._interval(v.time_s[i:i + 1])[0]))
        code = self.tables.event_code[base:base + m]
        active = (v.closure_until_s[i] > v.time_s[i]) & (v.closure_edge[i] < m)
        closed = np.union1d(np.flatnonzero(code & CLOSED_BIT), v.closure_edge[i][active])
        return np.flatnonzero(code & OBSTACLE_BITS), closed

    def true_edge_cost(self, i: int, t_s: float, *, obstacles: bool = False) -> np.ndarray:
        """True travel seconds at time ``t_s`` in env ``i``, inf on closed edges (oracle only);
        with ``obstacles``, also inf on edges holding an obstacle then."""
        v, tab, m = self.vehicles, self.tables, self.tables.pad_edge
        if not math.isfinite(t_s):
            raise ValueError(f"true_edge_cost: time must be finite, got {t_s!r}")
        interval = int(self._interval(np.array([float(t_s)]))[0])
        cost = tab.travel_time[tab.traffic_row(v.traffic_series[i], interval):][:m].astype(np.float64)
        base = self._event_row(i, interval)
        closed = (tab.event_code[base:base + m] & (CLOSED_BIT | (OBSTACLE_BITS if obstacles else 0))) != 0
        active = (v.closure_until_s[i] > t_s) & (v.closure_edge[i] < m)
        closed[v.closure_edge[i][active]] = True
        cost[closed] = np.inf
        return cost
