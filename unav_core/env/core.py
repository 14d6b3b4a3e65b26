"""State and vectorised dynamics of N vehicles, shared by the single and the batched env.

Every per-step quantity is one numpy operation over all envs. Time-varying tables (travel
time, congestion, events) are flattened so that a lookup is a single ``take`` with a
computed flat index; edge id ``m`` is a padding edge (empty slot, or the wait action) whose
table entries are zero.
"""

from __future__ import annotations

import math

import numpy as np

from ..tasks.curriculum import TaskSampler, UniformSampler
from ..tasks.scenario_types import SCENARIOS
from .config import EnvConfig, RewardConfig
from .observation import ObservationBuilder
from .world import NavWorld

_OBSTACLE_BITS = 7
_CLOSED_BIT = 8
"""Event code per (edge, interval): obstacle type in the low 3 bits, closure in bit 3."""



def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _tables(world: NavWorld, config: EnvConfig) -> dict:
    """The observation builder and the per-(interval, edge) lookup tables of the core, with
    padding edge ``m`` (all read-only, shared by every core on the same world and settings)."""
    g = world.graph
    T = world.n_intervals
    builder = ObservationBuilder(g, config)
    zc = np.zeros((T, 1))
    travel = np.concatenate([np.concatenate(
        [g.edge_length[None, :] / np.maximum(ts.speed, config.min_speed_mps), zc], axis=1) for ts in world.traffic])
    cong = np.concatenate([np.concatenate([ts.congestion(g.edge_speed), zc], axis=1) for ts in world.traffic])
    code = np.concatenate([
        np.pad(np.asarray(ev.obstacle, np.int8) | (np.asarray(ev.closed, np.int8) * _CLOSED_BIT),
               ((0, 0), (0, 0), (0, 1))) for ev in world.events])
    cprob = np.zeros((len(world.events), _OBSTACLE_BITS + 1))
    for i, ev in enumerate(world.events):
        cprob[i, :len(ev.collision_prob)] = ev.collision_prob
    tables = {
        "edge_len": np.append(g.edge_length, 0.0),
        "head": np.ascontiguousarray(builder.geo[:, :2].T),
        "tail_x": builder.x[g.edge_u], "tail_y": builder.y[g.edge_u],
        "travel": travel.astype(np.float32).ravel(), "cong": cong.astype(np.float32).ravel(),
        "code": code.ravel(), "cprob": cprob,
        "task_limit": np.maximum(config.min_step_limit,
                                 np.ceil(config.step_limit_factor * world.tasks.hops)).astype(np.int64),
    }
    for arr in tables.values():
        arr.setflags(write=False)
    return {"builder": builder, **tables}


class NavCore:
    """N vehicles on one :class:`NavWorld` (see :mod:`unav_core.env` for the MDP)."""

    def __init__(self, world: NavWorld, num_envs: int, sampler: TaskSampler | None,
                 config: EnvConfig, reward: RewardConfig) -> None:
        g, K = world.graph, int(config.max_actions_roads)
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
        self.world, self.graph, self.tasks = world, g, world.tasks
        self.cfg, self.rew = config, reward
        self.N, self.K = int(num_envs), K
        self.sampler = sampler if sampler is not None else UniformSampler(world.tasks.indices(split="train"))
        self.progress = 1.0
        m = g.n_edges
        self.m, self.M1 = m, m + 1
        self.T, self.R = world.n_intervals, world.n_realisations
        # Read-only lookup tables, shared by every core on the same world and settings.
        key = (K, config.length_scale_m, config.obs_clip, config.min_speed_mps, config.step_limit_factor,
               config.min_step_limit)
        if key not in world.table_cache:
            world.table_cache[key] = _tables(world, config)
        for name, arr in world.table_cache[key].items():
            setattr(self, name, arr)
        b = self.builder
        self.edge_v, self.x, self.y = b.edge_v, b.x, b.y
        self.head_cos, self.head_sin = self.head  # contiguous per-edge heading cos/sin (padding 0)
        self.horizon_s = self.T * world.interval_s
        self.scen_route = np.array([s.route_closures for s in SCENARIOS])
        self.C = len(config.route_closure_at)
        self.rng = np.random.default_rng()
        self.salt = np.uint64(0)
        self.next_uid = 0
        N = self.N
        self.node, self.prev, self.goal, self.gidx, self.task = (np.zeros(N, np.int64) for _ in range(5))
        self.steps, self.limit, self.r, self.tl, self.el = (np.zeros(N, np.int64) for _ in range(5))
        self.waits = np.zeros(N, np.int64)
        self.uid, self.level, self.scen = (np.zeros(N, np.int64) for _ in range(3))
        self.t, self.t0, self.ret, self.path, self.speed = (np.zeros(N) for _ in range(5))
        self.hc, self.hs = np.zeros(N, np.float32), np.zeros(N, np.float32)
        self.has_h, self.last_wait = np.zeros(N, bool), np.zeros(N, bool)
        self.cl_edge = np.full((N, self.C), m, dtype=np.int64)
        self.cl_until = np.zeros((N, self.C))
        self.cl_last = np.zeros(N)  # latest end time of the env's placed closures
        self.cl_next = np.full(N, -1, dtype=np.int64)  # next step at which a closure is placed
        self.dcur = np.zeros(N)  # d_geo of the current node
        self.base_ev, self.base_tr = np.zeros(N, np.int64), np.zeros(N, np.int64)
        self.any_forced = False
        self.inv_interval = 1.0 / world.interval_s
        self.dist_flat = world.tasks.dist_to_goal.reshape(-1)
        self.next_flat = world.tasks.next_edge.reshape(-1)
        self.cl_step = np.full((N, self.C), -1, dtype=np.int64)
        self.forced = np.zeros((N, K), dtype=bool)
        self.E = np.full((N, K), m, dtype=np.int64)
        self.mask = np.zeros((N, K + 1), dtype=bool)
        self.all_rows = np.arange(N)

    # ----------------------------------------------------------------- episodes
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)
        self.salt = np.uint64(self.rng.integers(0, 2**63))
        self.next_uid = 0

    def start(self, envs: np.ndarray, task_idx: np.ndarray | None = None) -> None:
        """Begin new episodes in ``envs`` (tasks from the sampler unless given)."""
        k = len(envs)
        if k == 0:
            return
        t = self.tasks
        if task_idx is None:
            task_idx = self.sampler.sample(self.rng, k)
        task_idx = np.asarray(task_idx)
        if task_idx.shape != (k,) or not np.issubdtype(task_idx.dtype, np.integer) \
                or np.any((task_idx < 0) | (task_idx >= len(t))):
            raise ValueError(f"task indices must be {k} integers in 0..{len(t) - 1}, got {task_idx!r}")
        self.task[envs] = task_idx
        self.node[envs] = t.start[task_idx]
        self.goal[envs] = t.goal[task_idx]
        self.gidx[envs] = t.goal_index[task_idx]
        self.prev[envs] = -1
        if self.cfg.start_time == "random":
            self.t[envs] = self.t0[envs] = self.rng.uniform(0.0, self.horizon_s, size=k)
        else:
            self.t[envs] = self.t0[envs] = np.mod(t.traffic_time_s[task_idx], self.horizon_s)
        self.r[envs] = self.rng.integers(0, self.R, size=k)
        sc = t.scenario[task_idx].astype(np.int64)
        self.scen[envs] = sc
        self.tl[envs] = self.world.scenario_traffic[sc]
        self.el[envs] = self.world.scenario_events[sc]
        self.level[envs] = t.level[task_idx]
        self.limit[envs] = self.task_limit[task_idx]
        for arr in (self.steps, self.waits, self.ret, self.path, self.speed, self.hc, self.hs, self.has_h,
                    self.last_wait):
            arr[envs] = 0
        self.uid[envs] = self.next_uid + np.arange(k)
        self.next_uid += k
        self.cl_edge[envs] = self.m
        self.cl_until[envs] = 0.0
        self.cl_last[envs] = 0.0
        at = np.ceil(np.asarray(self.cfg.route_closure_at)[None, :] * t.hops[task_idx, None]).astype(np.int64)
        self.cl_step[envs] = np.where(self.scen_route[sc][:, None], np.maximum(at, 1), -1)
        self.cl_next[envs] = np.where(self.scen_route[sc], self.cl_step[envs].min(axis=1, initial=2**62), -1)
        self.dcur[envs] = t.dist_to_goal[t.goal_index[task_idx], t.start[task_idx]]
        if self.any_forced:
            self.forced[envs] = False

    def _bin(self, t: np.ndarray) -> np.ndarray:
        return np.minimum((t * self.inv_interval).astype(np.int64), self.T - 1)

    def _missed(self, uid: np.ndarray, e: np.ndarray, tb: np.ndarray) -> np.ndarray:
        """Sensor misses, a deterministic hash of (episode, edge, interval) — same in obs and planner view."""
        if self.cfg.sensor_miss_rate == 0:
            return np.zeros(np.broadcast_shapes(np.shape(uid), np.shape(e), np.shape(tb)), dtype=bool)
        z = (np.asarray(uid).astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
             + np.asarray(e).astype(np.uint64) * np.uint64(0xD6E8FEB86659FD93)
             + np.asarray(tb).astype(np.uint64) * np.uint64(0xA0761D6478BD642F) + self.salt)
        return (_mix64(z) >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53) < self.cfg.sensor_miss_rate

    def _route_closed(self, rows: np.ndarray, e: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Env-placed closures (``road_closures`` scenario) on edges ``e`` (k, j) of ``rows`` at times ``t``."""
        active = self.cl_until[rows] > t[:, None]
        return ((e[:, :, None] == self.cl_edge[rows][:, None, :]) & active[:, None, :]).any(axis=2)

    def _closure_rows(self, rows) -> np.ndarray:
        """Positions within ``rows`` whose env has an active env-placed closure."""
        return np.flatnonzero(self.cl_last[rows] > self.t[rows])

    # ------------------------------------------------------------- observation
    def observe(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Observation of ``rows`` (all envs by default); also refreshes their action masks."""
        ridx = self.all_rows if rows is None else rows
        rows = slice(None) if rows is None else rows
        node, t = self.node[rows], self.t[rows]
        E = self.builder.slots(node)
        tb = self._bin(t)
        base_ev = ((self.el[rows] * self.R + self.r[rows]) * self.T + tb) * self.M1
        base_tr = (self.tl[rows] * self.T + tb) * self.M1
        self.base_ev[rows], self.base_tr[rows] = base_ev, base_tr
        code = self.code.take(base_ev[:, None] + E)
        obs_seen = (code & _OBSTACLE_BITS) != 0
        closed = (code & _CLOSED_BIT) != 0
        cr = self._closure_rows(rows)
        if len(cr):
            closed[cr] |= self._route_closed(ridx[cr], E[cr], t[cr])
        present = obs_seen | closed
        if present.any():
            i, j = np.nonzero(present)
            hit = self._missed(self.uid[ridx[i]], E[i, j], tb[i])
            obs_seen[i[hit], j[hit]] = False
            closed[i[hit], j[hit]] = False
        if self.any_forced:
            closed |= self.forced[rows]
        obs, mask = self.builder.build(
            node, self.goal[rows], self.prev[rows], congestion=self.cong.take(base_tr[:, None] + E),
            obstacle_seen=obs_seen, closure_seen=closed, speed=self.speed[rows], heading_cos=self.hc[rows],
            heading_sin=self.hs[rows], time_frac=self.steps[rows] / self.limit[rows], last_wait=self.last_wait[rows])
        self.E[rows] = E
        self.mask[rows] = mask
        return obs

    # -------------------------------------------------------------------- step
    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every vehicle by one action; returns reward, terminated, truncated, stats."""
        cfg, rw, K, N = self.cfg, self.rew, self.K, self.N
        a = np.asarray(actions)
        if a.shape != (N,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be an integer array of shape ({N},), got shape {a.shape} dtype {a.dtype}")
        rows = self.all_rows
        bad = (a < 0) | (a > K)
        if not bad.any():
            bad = ~self.mask.reshape(-1).take(rows * (K + 1) + a)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"env {i}: action {int(a[i])} is not allowed at node {int(self.node[i])} "
                             f"(allowed: {np.flatnonzero(self.mask[i]).tolist()}); use info['action_mask']")
        move = a < K
        e = np.where(move, self.E.reshape(-1).take(rows * K + np.minimum(a, K - 1)), self.m)
        code = self.code.take(self.base_ev + e)  # entry time = time of the last observation
        closed = (code & _CLOSED_BIT) != 0
        cr = self._closure_rows(rows)
        if len(cr):
            closed[cr] |= self._route_closed(cr, e[cr, None], self.t[cr])[:, 0]
        turned = move & closed
        go = move & ~closed
        p_col = self.cprob.reshape(-1).take(self.el * (_OBSTACLE_BITS + 1) + (code & _OBSTACLE_BITS))
        collide = go & (self.rng.random(N) < p_col)
        arrive = go & ~collide
        travel = self.travel.take(self.base_tr + e)
        dt = np.where(go, travel, np.where(turned, cfg.closure_turnback_s, self.world.interval_s))
        old = self.node
        new = np.where(arrive, self.edge_v.take(e), old)
        uturn = arrive & (new == self.prev)
        # R_smooth: heading change against the previous road, U-turns, stop-go switches.
        hc, hs = self.head_cos.take(e), self.head_sin.take(e)  # heading of the road taken
        cos_turn = np.where(arrive & self.has_h & ~uturn, hc * self.hc + hs * self.hs, 1.0)
        stop_go = (self.steps > 0) & (self.last_wait == move)
        success = arrive & (new == self.goal)
        terminated = success | collide
        # Eq. 5: shaping on d_geo, the graph shortest-path distance to the goal (precomputed).
        d_old = self.dcur
        d_new = self.dist_flat.take(self.gidx * self.graph.n_nodes + new).astype(np.float64)
        w = rw.shaping_weight(self.progress, self.level, self.tasks.n_levels)
        reward = rw.reward(success=success, collision=collide, d_old=d_old, d_new=d_new, terminated=terminated,
                           weight=w, cos_turn=cos_turn, uturn=uturn, stop_go=stop_go, wait=~move)
        self.dcur = d_new
        self.prev = np.where(arrive, old, self.prev)
        self.node = new
        self.t = self.t + dt
        self.steps = self.steps + 1
        self.waits = self.waits + ~move
        length = self.edge_len.take(e)
        self.path = self.path + np.where(arrive, length, 0.0)
        self.speed = np.where(arrive, length / np.maximum(dt, 1e-9), 0.0)
        self.hc = np.where(arrive, hc, self.hc)
        self.hs = np.where(arrive, hs, self.hs)
        self.has_h = self.has_h | arrive
        self.last_wait = ~move
        if self.any_forced:
            self.forced &= ~arrive[:, None]
        if turned.any():
            self.forced[rows[turned], a[turned]] = True
            self.any_forced = True
        self.ret = self.ret + reward
        truncated = ~terminated & (self.steps >= self.limit)
        if self.C:
            self._place_route_closures(~(terminated | truncated))
        return reward.astype(np.float32), terminated, truncated, {"success": success, "collision": collide}

    def _place_route_closures(self, live: np.ndarray) -> None:
        """``road_closures`` scenario: close the road ``route_closure_ahead`` hops ahead on the
        vehicle's current shortest route (the goal's shortest-path tree) for ``route_closure_s``."""
        due = np.flatnonzero((self.cl_next == self.steps) & live)
        if not len(due):
            return
        hit = self.cl_step[due] == self.steps[due, None]
        envs, slots = due[np.nonzero(hit)[0]], np.nonzero(hit)[1]
        later = np.where(self.cl_step[due] > self.steps[due, None], self.cl_step[due], np.iinfo(np.int64).max)
        self.cl_next[due] = later.min(axis=1)
        cur, gi, n = self.node[envs], self.gidx[envs], self.graph.n_nodes
        e = np.full(len(envs), -1, dtype=np.int64)
        for _ in range(self.cfg.route_closure_ahead + 1):
            nxt = self.next_flat.take(gi * n + cur).astype(np.int64)
            ok = nxt >= 0
            e = np.where(ok, nxt, e)
            cur = np.where(ok, self.edge_v[np.maximum(nxt, 0)], cur)
        place = e >= 0
        self.cl_edge[envs[place], slots[place]] = e[place]
        self.cl_until[envs[place], slots[place]] = self.t[envs[place]] + self.cfg.route_closure_s
        self.cl_last[envs[place]] = self.t[envs[place]] + self.cfg.route_closure_s

    def episode_stats(self, done: np.ndarray, stats: dict[str, np.ndarray], truncated: np.ndarray) -> dict:
        """``info["episode"]``: (N,) arrays, valid where ``done``."""
        return {
            "done": done, "success": stats["success"] & done, "collision": stats["collision"] & done,
            "truncated": truncated & done, "return": self.ret.copy(), "steps": self.steps.copy(),
            "waits": self.waits.copy(),
            "path_length_m": self.path.copy(), "shortest_length_m": self.tasks.shortest_m[self.task],
            "travel_time_s": self.t - self.t0, "task_index": self.task.copy(),
            "level": self.level.copy(), "scenario": self.scen.copy(), "episode_id": self.uid.copy(),
        }

    # ------------------------------------------------------------ planner view
    def sensed_edge_cost(self, i: int) -> np.ndarray:
        """Travel seconds now on every edge, inf where env ``i``'s sensor sees an obstacle or closure."""
        m, row = self.m, np.array([i])
        tb = int(self._bin(self.t[row])[0])
        cost = self.travel[(self.tl[i] * self.T + tb) * self.M1:][:m].astype(np.float64)
        x0, y0 = self.x[self.node[i]], self.y[self.node[i]]
        near = np.flatnonzero(np.hypot(self.tail_x - x0, self.tail_y - y0) <= self.cfg.sensor_range_m)
        near = np.union1d(near, self.E[i][self.E[i] < m])
        code = self.code[((self.el[i] * self.R + self.r[i]) * self.T + tb) * self.M1 + near]
        present = code != 0
        if len(self._closure_rows(row)):
            present |= self._route_closed(row, near[None, :], self.t[row])[0]
        seen = present & ~self._missed(self.uid[i], near, tb)
        cost[near[seen]] = np.inf
        cost[self.E[i][self.forced[i]]] = np.inf
        return cost

    def events_now(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Edges holding an obstacle and closed edges (true state) in env ``i`` now."""
        m = self.m
        tb = int(self._bin(self.t[i:i + 1])[0])
        base = ((self.el[i] * self.R + self.r[i]) * self.T + tb) * self.M1
        code = self.code[base:base + m]
        active = (self.cl_until[i] > self.t[i]) & (self.cl_edge[i] < m)
        closed = np.union1d(np.flatnonzero(code & _CLOSED_BIT), self.cl_edge[i][active])
        return np.flatnonzero(code & _OBSTACLE_BITS), closed

    def true_edge_cost(self, i: int, t_s: float, *, obstacles: bool = False) -> np.ndarray:
        """True travel seconds at time ``t_s`` in env ``i``, inf on closed edges (oracle only);
        with ``obstacles``, also inf on edges holding an obstacle then."""
        m = self.m
        if not math.isfinite(t_s):
            raise ValueError(f"true_edge_cost: time must be finite, got {t_s!r}")
        tb = int(self._bin(np.array([float(t_s)]))[0])
        cost = self.travel[(self.tl[i] * self.T + tb) * self.M1:][:m].astype(np.float64)
        base = ((self.el[i] * self.R + self.r[i]) * self.T + tb) * self.M1
        closed = (self.code[base:base + m] & (_CLOSED_BIT | (_OBSTACLE_BITS if obstacles else 0))) != 0
        active = (self.cl_until[i] > t_s) & (self.cl_edge[i] < m)
        closed[self.cl_edge[i][active]] = True
        cost[closed] = np.inf
        return cost
