"""Recorded traffic per graph edge and interval (:class:`TrafficSeries`): demand, SUMO run,
aggregation onto graph edges, and the ``.npz`` cache keyed by network + demand + seed + simulated
seconds."""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cache import atomic_path, cache_dir, config_key
from ..maps.graph import RoadGraph
from .config import DEFAULT_TRAFFIC_CONFIG, LEVELS, TRAFFIC_VERSION, TrafficConfig
from .demand import write_demand
from .network import SumoNetwork, sumo_network
from .simulation import SimulationJob, record_traffic


@dataclass(frozen=True, eq=False)
class TrafficSeries:
    """Recorded traffic on every graph edge, per interval.

    Parameters
    ----------
    city
        City key.
    level
        Demand level, ``"offpeak"`` or ``"peak"``.
    interval_s
        Length of one recording interval in seconds.
    speed
        ``(T, m)`` float32 mean speed in m/s per graph edge and interval; free-flow speed
        where SUMO recorded no vehicle (an empty road runs at free flow).
    density
        ``(T, m)`` float32 vehicles per km (per direction, all lanes).
    count
        ``(T, m)`` float32 vehicles that entered the edge in the interval.
    covered
        ``(m,)`` bool: the graph edge maps to a SUMO edge (uncovered edges keep free flow).
    meta
        Run statistics of a SUMO series (vehicles loaded / inserted, teleports, timings,
        cache file); empty for :meth:`free_flow`.
    """

    city: str
    level: str
    interval_s: float
    speed: np.ndarray
    density: np.ndarray
    count: np.ndarray
    covered: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def n_intervals(self) -> int:
        return int(self.speed.shape[0])

    @property
    def horizon_s(self) -> float:
        return self.n_intervals * self.interval_s

    def congestion(self, free_flow_speed: np.ndarray) -> np.ndarray:
        """``(T, m)`` ratio of recorded to free-flow speed, in ``[0, 1]`` (1 = free flow)."""
        return np.clip(self.speed / free_flow_speed[None, :], 0.0, 1.0).astype(np.float32)

    @classmethod
    def free_flow(cls, graph: RoadGraph, *, interval_s: float = 60.0, n_intervals: int = 60) -> TrafficSeries:
        """An empty-road series (every edge at free-flow speed): for hand-built test graphs
        and as the explicit "no traffic" condition; never a stand-in for a city's SUMO data."""
        m = graph.n_edges
        speed = np.broadcast_to(graph.edge_speed.astype(np.float32), (n_intervals, m)).copy()
        zeros = np.zeros((n_intervals, m), dtype=np.float32)
        return cls(graph.city, "free_flow", interval_s, speed, zeros, zeros.copy(), np.ones(m, dtype=bool))



def _aggregate(graph: RoadGraph, net: SumoNetwork, edgedata: Path, *, n_intervals: int,
               config: TrafficConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map SUMO ``edgeData`` rows onto graph edges: ``(speed, density, count)``, each ``(T, m)``.

    A graph edge made of pieces ``i`` of length ``L_i`` gets the speed ``ΣL_i / Σ(L_i / v_i)``
    (travel time adds up), the density ``Σ k_i L_i / ΣL_i`` and the count of its first piece;
    a piece without vehicles in an interval runs at the graph edge's free-flow speed.
    """
    import pandas as pd  # lazy: only needed when a series is built

    pieces = net.pieces
    index = {s: i for i, s in enumerate(pieces.ids)}
    v_free = graph.edge_speed[pieces.edge]
    T, P = n_intervals, len(pieces.ids)
    v = np.broadcast_to(v_free, (T, P)).copy()
    k = np.zeros((T, P))
    entered = np.zeros((T, P))
    if edgedata.exists():
        df = pd.read_parquet(edgedata, columns=["interval_begin", "edge_id", "edge_speed",
                                                "edge_density", "edge_entered"])
        col = df["edge_id"].map(index)
        t = np.rint((df["interval_begin"].astype(float).to_numpy() - config.warmup_s) / config.interval_s)
        ok = col.notna().to_numpy() & (t >= 0) & (t < T)
        t, col = t[ok].astype(np.int64), col[ok].to_numpy().astype(np.int64)
        rec_v, rec_k = df["edge_speed"].to_numpy()[ok], df["edge_density"].to_numpy()[ok]
        has_v = np.isfinite(rec_v)  # NaN where vehicles entered but spent no sampled time
        v[t[has_v], col[has_v]] = rec_v[has_v]
        k[t, col] = np.nan_to_num(rec_k)
        entered[t, col] = df["edge_entered"].to_numpy()[ok]
    v = np.clip(v, config.min_speed_ms, v_free[None, :])
    speed = np.clip(pieces.edge_speed(v, graph.edge_speed), config.min_speed_ms, graph.edge_speed[None, :])
    density = pieces.edge_density(k)
    count = entered[:, pieces.first] @ pieces.matrix[pieces.first]
    return speed.astype(np.float32), density.astype(np.float32), np.asarray(count, dtype=np.float32)



def load_traffic(graph: RoadGraph, level: str, *, config: TrafficConfig = DEFAULT_TRAFFIC_CONFIG,
                 sim_seconds: float, seed: int) -> TrafficSeries:
    """Return the SUMO traffic of ``graph`` at demand ``level`` (simulated once, then cached).

    Parameters
    ----------
    graph
        The city graph (the env's graph: the series has one column per graph edge).
    level
        ``"offpeak"`` or ``"peak"``.
    config
        Network, demand and recording knobs.
    sim_seconds
        Recorded simulated seconds after the warm-up (a multiple of ``config.interval_s``).
    seed
        Seed of randomTrips, duarouter and SUMO.

    Raises
    ------
    ValueError
        If ``level`` or ``sim_seconds`` is invalid.
    SumoError
        If a SUMO tool is missing or fails, or no trip is routable; no cache file is written.
    """
    config.demand(level)
    n_intervals = int(round(sim_seconds / config.interval_s))
    if sim_seconds <= 0 or abs(n_intervals * config.interval_s - sim_seconds) > 1e-6:
        raise ValueError(f"sim_seconds={sim_seconds!r} must be a positive multiple of "
                         f"interval_s={config.interval_s:g}")
    net = sumo_network(graph, config=config)
    key = config_key(net.key, level, config, sim_seconds, int(seed), TRAFFIC_VERSION)
    target = cache_dir("traffic") / f"{graph.city}-{level}-{key}.npz"
    if not target.exists():
        _simulate_to(target, graph, net, level, config=config, sim_seconds=sim_seconds, seed=int(seed),
                     n_intervals=n_intervals)
    return _read_series(target, graph.city, level)



def load_traffic_many(graphs: Iterable[RoadGraph], *, levels: Iterable[str] = LEVELS,
                      config: TrafficConfig = DEFAULT_TRAFFIC_CONFIG, sim_seconds: float, seed: int,
                      workers: int = 2) -> dict[tuple[str, str], TrafficSeries]:
    """:func:`load_traffic` for every graph and level, ``workers`` SUMO runs at a time.

    Networks are built first (one per city), then the runs go in parallel, each in its own
    process. Returns ``{(city, level): series}``.
    """
    graphs, levels = list(graphs), list(levels)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        list(pool.map(lambda g: sumo_network(g, config=config), graphs))
        jobs = {(g.city, lv): pool.submit(load_traffic, g, lv, config=config, sim_seconds=sim_seconds, seed=seed)
                for g in graphs for lv in levels}
        return {k: f.result() for k, f in jobs.items()}


def _simulate_to(target: Path, graph: RoadGraph, net: SumoNetwork, level: str, *, config: TrafficConfig,
                 sim_seconds: float, seed: int, n_intervals: int) -> None:
    """Generate demand, run SUMO and write the series to ``target`` (atomically)."""
    with tempfile.TemporaryDirectory(dir=cache_dir("sumo", "runs"), prefix=f"{graph.city}-{level}-") as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        routes, n_vehicles = write_demand(net, level, folder, config=config, sim_seconds=sim_seconds, seed=seed)
        demand_s = time.perf_counter() - t0
        edgedata = folder / "edgedata.parquet"
        stats = record_traffic(SimulationJob(
            city=graph.city, folder=folder, net_file=Path(net.net_file), routes=Path(routes), edgedata=edgedata,
            interval_s=config.interval_s, warmup_s=config.warmup_s, end_s=config.warmup_s + sim_seconds, seed=seed,
            step_length_s=config.step_length_s, time_to_teleport_s=config.time_to_teleport_s,
            mesoscopic=config.mesoscopic, internal_links=config.internal_links))
        speed, density, count = _aggregate(graph, net, edgedata, n_intervals=n_intervals, config=config)
    meta = {"routed_vehicles": n_vehicles, "demand_veh_h_lane_km": config.demand(level),
            "lane_km": net.lane_km, "demand_s": demand_s, "sim_seconds": sim_seconds,
            "warmup_s": config.warmup_s, "seed": seed, **stats}
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, speed=speed, density=density, count=count, covered=net.covered,
                 interval_s=np.float64(config.interval_s), meta=np.array(json.dumps(meta)))


def _read_series(path: Path, city: str, level: str) -> TrafficSeries:
    with np.load(path, allow_pickle=False) as z:
        arrays = {name: z[name] for name in ("speed", "density", "count", "covered")}
        interval_s, meta = float(z["interval_s"]), json.loads(str(z["meta"]))
    for arr in arrays.values():
        arr.setflags(write=False)
    return TrafficSeries(city, level, interval_s, meta={**meta, "cache_file": str(path)}, **arrays)
