"""What an ego vehicle senses in the running SUMO network: the env's observation from live values.

:class:`EgoSensing` is the sensing half of :class:`~unav_core.sumo_eval.ego.Ego`: congestion from
live edge speeds, obstacles and closures as the events model and the scenario place them, each
missed by the sensor with the env's ``sensor_miss_rate`` per (road, interval), and the local map's
live values (``EnvConfig.local_map``), built by the env's own
:class:`~unav_core.env.observation.ObservationBuilder`.
"""

from __future__ import annotations

import numpy as np


class EgoSensing:
    """Observation of one ego (mixed into :class:`~unav_core.sumo_eval.ego.Ego`, whose state it reads:
    its world ``w``, ``task``, ``node``, ``prev``, motion and sensor-miss memo)."""

    def _missed(self, k: int) -> np.ndarray:
        """``(m,)`` sensor misses of interval ``k`` (fixed within the interval, seeded per task: every
        policy driving the task in a shared run misses the same roads, common random numbers)."""
        if k != self._miss_k:
            rate = self.w.env.sensor_miss_rate
            rng = np.random.default_rng((self.w.seed, self.task.index, k))
            self._miss_k, self._miss = k, rng.random(self.w.graph.n_edges) < rate
        return self._miss

    def _closed(self, e: int, t: float) -> bool:
        """Road ``e`` is closed now: its lanes are closed in SUMO, or the scenario closed it for this ego."""
        return e in self.w.events.closed or self.route_closed.get(e, -1.0) > t

    def _events_seen(self, edges: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        ev = self.w.events
        missed = self._missed(ev.interval(t))[edges]
        obstacle = np.fromiter((e in ev.present for e in edges.tolist()), bool, len(edges))
        closed = np.fromiter((self._closed(e, t) for e in edges.tolist()), bool, len(edges))
        return obstacle & ~missed, closed & ~missed

    def observe(self, t: float) -> dict[str, np.ndarray]:
        """The env's observation of the ego now (batch of one), from the live simulation."""
        w = self.w
        b = w.builder
        node = np.array([self.node])
        E = b.slots(node)
        m = w.graph.n_edges
        real = E[0] < m
        cong = np.ones((1, b.K), dtype=np.float32)
        obstacle = np.zeros((1, b.K), dtype=bool)
        closed = np.zeros((1, b.K), dtype=bool)
        if real.any():
            e = E[0][real]
            cong[0, real] = np.clip(w.live.speeds(e) / w.graph.edge_speed[e], 0.0, 1.0)
            obstacle[0, real], closed[0, real] = self._events_seen(e, t)
        closed[0] |= self.forced
        obs, mask = b.build(node, np.array([self.task.goal]), np.array([self.prev]),
                            congestion=cong, obstacle_seen=obstacle, closure_seen=closed,
                            speed=np.array([self.speed]), heading_cos=np.array([self.hc]),
                            heading_sin=np.array([self.hs]), time_frac=np.array([self.steps / self.task.limit]),
                            last_wait=np.array([self.last_wait]),
                            local_map=self._local_map(E, t) if b.ego_graph is not None else None)
        self.slot_edges, self.mask = E[0], mask[0]
        return obs

    def _local_map(self, E: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """The local map's live values on the roads ahead (``EnvConfig.local_map``), sensed as the
        graph env senses them: live congestion; obstacles and closures on roads starting within
        ``sensor_range_m``, with the sensor's misses."""
        g, ahead = self.w.graph, self.w.builder.ahead(E)
        flat = ahead.reshape(-1)
        real = flat < g.n_edges
        e = flat[real]
        cong = np.ones(flat.shape, dtype=np.float32)
        obstacle, closed = np.zeros(flat.shape, dtype=bool), np.zeros(flat.shape, dtype=bool)
        if len(e):
            cong[real] = np.clip(self.w.live.speeds(e) / g.edge_speed[e], 0.0, 1.0)
            u = g.edge_u[e]
            near = np.hypot(g.x[u] - g.x[self.node], g.y[u] - g.y[self.node]) <= self.w.env.sensor_range_m
            seen_obstacle, seen_closed = self._events_seen(e, t)
            obstacle[real], closed[real] = seen_obstacle & near, seen_closed & near
        return {"edges": ahead, "congestion": cong.reshape(ahead.shape), "obstacle_seen": obstacle.reshape(ahead.shape),
                "closure_seen": closed.reshape(ahead.shape)}
