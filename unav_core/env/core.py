"""State and vectorised dynamics of N vehicles, shared by the single and the batched env.

Every per-step quantity is one numpy operation over all envs. Time-varying tables (travel
time, congestion, events) are flattened so that a lookup is a single ``take`` with a
computed flat index; edge id ``m`` is a padding edge (empty slot, or the wait action) whose
table entries are zero.
"""

from __future__ import annotations

import math

import numpy as np

from ..curriculum import TaskSampler, UniformSampler
from ..data import ROAD_CLASSES
from ..scenarios import SCENARIOS
from .config import EGO_FEATURES, GOAL_FEATURES, ROAD_FEATURES, EnvConfig, RewardConfig
from .world import NavWorld

_OBSTACLE_BITS = 7
_CLOSED_BIT = 8
"""Event code per (edge, interval): obstacle type in the low 3 bits, closure in bit 3."""

# Columns of the per-edge geometry table (the static road features sit in ``road_static``).
_G_COS, _G_SIN, _G_VX, _G_VY = 0, 1, 2, 3
_F = {name: i for i, name in enumerate(ROAD_FEATURES)}


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


class NavCore:
    """N vehicles on one :class:`NavWorld` (see :mod:`unav_core.env` for the MDP)."""

    def __init__(self, world: NavWorld, num_envs: int, sampler: TaskSampler | None,
                 config: EnvConfig, reward: RewardConfig) -> None:
        g, K = world.graph, int(config.max_actions_roads)
        if g.max_out_degree > K:
            raise ValueError(f"{g.city}: a node has {g.max_out_degree} out-roads but EnvConfig.max_actions_roads "
                             f"is {K}; raise K")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
        self.world, self.graph, self.tasks = world, g, world.tasks
        self.cfg, self.rew = config, reward
        self.N, self.K = int(num_envs), K
        self.sampler = sampler if sampler is not None else UniformSampler(world.tasks.indices(split="train"))
        self.progress = 1.0
        n, m = g.n_nodes, g.n_edges
        self.m, self.M1 = m, m + 1
        out = np.full((n, K), m, dtype=np.int64)
        out[:, :g.max_out_degree] = np.where(g.out_edges >= 0, g.out_edges, m)
        self.out = out
        self.ox, self.oy = float(g.x.mean()), float(g.y.mean())
        self.x, self.y = g.x - self.ox, g.y - self.oy
        # Road features that do not change, laid out as the observation (dynamic columns 0).
        rs = np.zeros((m + 1, len(ROAD_FEATURES)), dtype=np.float32)
        rs[:m, _F["length"]] = np.minimum(g.edge_length / config.length_scale_m, config.obs_clip)
        rs[np.arange(m), _F[ROAD_CLASSES[0]] + g.edge_class.astype(np.int64)] = 1.0
        rs[:m, _F["next_degree"]] = g.degree[g.edge_v] / K
        rs[:m, _F["valid"]] = 1.0
        self.road_static = rs
        geo = np.zeros((m + 1, 4), dtype=np.float32)
        geo[:m, _G_COS], geo[:m, _G_SIN] = np.cos(g.edge_heading), np.sin(g.edge_heading)
        geo[:m, _G_VX], geo[:m, _G_VY] = self.x[g.edge_v], self.y[g.edge_v]
        self.geo = geo
        self.edge_v = np.append(g.edge_v, -2)  # never equals a node or prev = -1
        self.edge_len = np.append(g.edge_length, 0.0)
        self.tail_x, self.tail_y = self.x[g.edge_u], self.y[g.edge_u]
        T, R = world.n_intervals, world.n_realisations
        self.T, self.R = T, R
        zc = np.zeros((T, 1))
        self.travel = np.concatenate([np.concatenate(
            [g.edge_length[None, :] / np.maximum(ts.speed, config.min_speed_mps), zc], axis=1)
            for ts in world.traffic]).astype(np.float32).ravel()
        self.cong = np.concatenate([np.concatenate([ts.congestion(g.edge_speed), zc], axis=1)
                                    for ts in world.traffic]).astype(np.float32).ravel()
        pad = ((0, 0), (0, 0), (0, 1))
        self.code = np.concatenate([
            np.pad(np.asarray(ev.obstacle, np.int8) | (np.asarray(ev.closed, np.int8) * _CLOSED_BIT), pad)
            for ev in world.events]).ravel()
        self.cprob = np.zeros((len(world.events), _OBSTACLE_BITS + 1))
        for i, ev in enumerate(world.events):
            self.cprob[i, :len(ev.collision_prob)] = ev.collision_prob
        self.task_limit = np.maximum(config.min_step_limit,
                                     np.ceil(config.step_limit_factor * self.tasks.hops)).astype(np.int64)
        self.horizon_s = T * world.interval_s
        self.scen_route = np.array([s.route_closures for s in SCENARIOS])
        self.C = len(config.route_closure_at)
        self.rng = np.random.default_rng()
        self.salt = np.uint64(0)
        self.next_uid = 0
        N = self.N
        self.node, self.prev, self.goal, self.gidx, self.task = (np.zeros(N, np.int64) for _ in range(5))
        self.steps, self.limit, self.r, self.tl, self.el = (np.zeros(N, np.int64) for _ in range(5))
        self.uid, self.level, self.scen = (np.zeros(N, np.int64) for _ in range(3))
        self.t, self.t0, self.ret, self.path, self.speed = (np.zeros(N) for _ in range(5))
        self.hc, self.hs = np.zeros(N, np.float32), np.zeros(N, np.float32)
        self.has_h, self.last_wait = np.zeros(N, bool), np.zeros(N, bool)
        self.cl_edge = np.full((N, self.C), m, dtype=np.int64)
        self.cl_until = np.zeros((N, self.C))
        self.cl_last = np.zeros(N)  # latest end time of the env's placed closures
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
        self.t[envs] = self.t0[envs] = np.mod(t.traffic_time_s[task_idx], self.horizon_s)
        self.r[envs] = self.rng.integers(0, self.R, size=k)
        sc = t.scenario[task_idx].astype(np.int64)
        self.scen[envs] = sc
        self.tl[envs] = self.world.scenario_traffic[sc]
        self.el[envs] = self.world.scenario_events[sc]
        self.level[envs] = t.level[task_idx]
        self.limit[envs] = self.task_limit[task_idx]
        for arr in (self.steps, self.ret, self.path, self.speed, self.hc, self.hs, self.has_h, self.last_wait):
            arr[envs] = 0
        self.uid[envs] = self.next_uid + np.arange(k)
        self.next_uid += k
        self.cl_edge[envs] = self.m
        self.cl_until[envs] = 0.0
        self.cl_last[envs] = 0.0
        at = np.ceil(np.asarray(self.cfg.route_closure_at)[None, :] * t.hops[task_idx, None]).astype(np.int64)
        self.cl_step[envs] = np.where(self.scen_route[sc][:, None], np.maximum(at, 1), -1)
        self.forced[envs] = False

    def _bin(self, t: np.ndarray) -> np.ndarray:
        return np.minimum((t // self.world.interval_s).astype(np.int64), self.T - 1)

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
        cfg, K = self.cfg, self.K
        ridx = self.all_rows if rows is None else rows
        rows = slice(None) if rows is None else rows
        node, goal, t = self.node[rows], self.goal[rows], self.t[rows]
        n = len(ridx)
        E = self.out[node]
        tb = self._bin(t)
        roads = self.road_static.take(E, axis=0)
        geo = self.geo.take(E, axis=0)
        gx, gy = self.x[goal], self.y[goal]
        dx, dy = gx - self.x[node], gy - self.y[node]
        dist = np.sqrt(dx * dx + dy * dy)
        inv = 1.0 / np.maximum(dist, 1e-9)
        cb = np.where(dist > 0, dx * inv, 1.0).astype(np.float32)[:, None]
        sb = (dy * inv).astype(np.float32)[:, None]
        code = self.code.take(((self.el[rows] * self.R + self.r[rows]) * self.T + tb)[:, None] * self.M1 + E)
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
        closed |= self.forced[rows]
        valid = roads[:, :, _F["valid"]]
        c, s = geo[:, :, _G_COS], geo[:, :, _G_SIN]
        roads[:, :, _F["rel_cos"]] = c * cb + s * sb
        roads[:, :, _F["rel_sin"]] = s * cb - c * sb
        roads[:, :, _F["congestion"]] = self.cong.take(((self.tl[rows] * self.T + tb) * self.M1)[:, None] + E)
        roads[:, :, _F["obstacle_seen"]] = obs_seen
        roads[:, :, _F["closure_seen"]] = closed
        roads[:, :, _F["u_turn"]] = self.edge_v[E] == self.prev[rows, None]
        ex, ey = geo[:, :, _G_VX] - gx[:, None].astype(np.float32), geo[:, :, _G_VY] - gy[:, None].astype(np.float32)
        gd = np.sqrt(ex * ex + ey * ey) * np.float32(1.0 / cfg.dist_scale_m)
        roads[:, :, _F["end_goal_dist"]] = np.minimum(gd, cfg.obs_clip) * valid
        mask = np.empty((n, K + 1), dtype=bool)
        mask[:, :K] = (valid > 0) & ~closed
        mask[:, K] = True
        self.E[rows] = E
        self.mask[rows] = mask
        ego = np.empty((n, len(EGO_FEATURES)), dtype=np.float32)
        ego[:, 0] = np.minimum(self.speed[rows] * (1.0 / cfg.speed_scale_mps), cfg.obs_clip)
        ego[:, 1], ego[:, 2] = self.hc[rows], self.hs[rows]
        ego[:, 3] = self.steps[rows] / self.limit[rows]
        ego[:, 4] = self.last_wait[rows]
        sc, clip = 1.0 / cfg.dist_scale_m, cfg.obs_clip
        gl = np.empty((n, len(GOAL_FEATURES)), dtype=np.float32)
        gl[:, 0] = np.clip(dx * sc, -clip, clip)
        gl[:, 1] = np.clip(dy * sc, -clip, clip)
        gl[:, 2] = np.minimum(dist * sc, clip)
        return {"roads": roads, "ego": ego, "goal": gl, "action_mask": mask.astype(np.float32)}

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
            bad = ~self.mask[rows, a]
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"env {i}: action {int(a[i])} is not allowed at node {int(self.node[i])} "
                             f"(allowed: {np.flatnonzero(self.mask[i]).tolist()}); use info['action_mask']")
        move = a < K
        e = np.where(move, self.E[rows, np.minimum(a, K - 1)], self.m)
        tb = self._bin(self.t)
        code = self.code.take(((self.el * self.R + self.r) * self.T + tb) * self.M1 + e)
        closed = (code & _CLOSED_BIT) != 0
        cr = self._closure_rows(rows)
        if len(cr):
            closed[cr] |= self._route_closed(cr, e[cr, None], self.t[cr])[:, 0]
        turned = move & closed
        go = move & ~closed
        p_col = self.cprob[self.el, code & _OBSTACLE_BITS]
        collide = go & (self.rng.random(N) < p_col)
        arrive = go & ~collide
        travel = self.travel.take((self.tl * self.T + tb) * self.M1 + e)
        dt = np.where(go, travel, np.where(turned, cfg.closure_turnback_s, self.world.interval_s))
        old = self.node
        new = np.where(arrive, self.edge_v[e], old)
        uturn = arrive & (new == self.prev)
        # R_smooth: heading change against the previous road, U-turns, stop-go switches.
        hc, hs = self.geo[e, _G_COS], self.geo[e, _G_SIN]
        dtheta = np.arccos(np.clip(hc * self.hc + hs * self.hs, -1.0, 1.0))
        turn = np.where(arrive & self.has_h & ~uturn, dtheta * (1.0 / np.pi), 0.0)
        stop_go = (self.steps > 0) & (self.last_wait == move)
        success = arrive & (new == self.goal)
        terminated = success | collide
        # Eq. 5: shaping on d_geo, the graph shortest-path distance to the goal (precomputed).
        dg = self.tasks.dist_to_goal
        d_old, d_new = dg[self.gidx, old], dg[self.gidx, new]
        w = rw.shaping_weight(self.progress, self.level, self.tasks.n_levels) * rw.shaping_tau
        if rw.shaping_mode == "potential":
            shaping = w * (d_old - rw.gamma * np.where(terminated, 0.0, d_new))
        else:
            shaping = -w * d_new
        # Eq. 6: R_total = R (goal, step, collision) + R_shaping + R_smooth.
        reward = (rw.goal_bonus * success - rw.collision_penalty * collide - rw.step_cost + shaping
                  - rw.turn_weight * turn - rw.uturn_weight * uturn - rw.stop_go_weight * stop_go)
        self.prev = np.where(arrive, old, self.prev)
        self.node = new
        self.t = self.t + dt
        self.steps = self.steps + 1
        length = self.edge_len[e]
        self.path = self.path + np.where(arrive, length, 0.0)
        self.speed = np.where(arrive, length / np.maximum(dt, 1e-9), 0.0)
        self.hc = np.where(arrive, hc, self.hc)
        self.hs = np.where(arrive, hs, self.hs)
        self.has_h = self.has_h | arrive
        self.last_wait = ~move
        if arrive.any():
            self.forced[arrive] = False
        if turned.any():
            self.forced[rows[turned], a[turned]] = True
        self.ret = self.ret + reward
        truncated = ~terminated & (self.steps >= self.limit)
        if self.C:
            self._place_route_closures(~(terminated | truncated))
        return reward.astype(np.float32), terminated, truncated, {"success": success, "collision": collide}

    def _place_route_closures(self, live: np.ndarray) -> None:
        """``road_closures`` scenario: close the road ``route_closure_ahead`` hops ahead on the
        vehicle's current shortest route (the goal's shortest-path tree) for ``route_closure_s``."""
        hit = (self.cl_step == self.steps[:, None]) & live[:, None]
        if not hit.any():
            return
        envs, slots = np.nonzero(hit)
        cur, gi = self.node[envs], self.gidx[envs]
        e = np.full(len(envs), -1, dtype=np.int64)
        for _ in range(self.cfg.route_closure_ahead + 1):
            nxt = self.tasks.next_edge[gi, cur].astype(np.int64)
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

    def true_edge_cost(self, i: int, t_s: float) -> np.ndarray:
        """True travel seconds at time ``t_s`` in env ``i``, inf on closed edges (oracle only)."""
        m = self.m
        if not math.isfinite(t_s):
            raise ValueError(f"true_edge_cost: time must be finite, got {t_s!r}")
        tb = int(self._bin(np.array([float(t_s)]))[0])
        cost = self.travel[(self.tl[i] * self.T + tb) * self.M1:][:m].astype(np.float64)
        base = ((self.el[i] * self.R + self.r[i]) * self.T + tb) * self.M1
        closed = (self.code[base:base + m] & _CLOSED_BIT) != 0
        active = (self.cl_until[i] > t_s) & (self.cl_edge[i] < m)
        closed[self.cl_edge[i][active]] = True
        cost[closed] = np.inf
        return cost
