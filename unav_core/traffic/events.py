"""Dynamic events sampled from recorded traffic: transient obstacles and road closures.

(Data contract first; the sampler follows.)

Model (one documented config, :class:`EventsConfig`). Obstacles of type ``j`` arrive on
directed edge ``e`` in interval ``t`` as a Poisson process of rate

    λ_j(e, t) = s · b_j[class(e)] · L_e · (1 + g_j · k(e, t))      [arrivals per hour]

with ``b`` the base rate per km and hour of the road class, ``L_e`` the length in km,
``k(e, t)`` the recorded SUMO density (vehicles/km) and ``g_j`` its gain; ``s`` is the
scenario multiplier (``obstacle_rate_scale``, times ``minor_rate_scale`` on minor roads).
Each obstacle stays for an exponential duration of mean ``mean_duration_s[j]`` and is
present in every interval it touches (from its onset, uniform within its arrival interval);
where two overlap, the later one is shown. The timeline starts stationary: obstacles already
present at ``t = 0`` are Poisson with mean ``λ · mean duration`` (exponential durations are
memoryless, so their remaining durations have the same law). Closures arrive per road
(both directions close together) at ``closure_rate_scale · c[class] · L_e`` per hour and last
an exponential ``closure_mean_duration_s``. Realisation ``r`` draws from child ``r`` of
``SeedSequence(seed)``: a fixed seed gives the same events, and the first realisations do
not change when more are asked for.

The paper gives no rates (it names the obstacle types: vehicles, motorcycles, pedestrians,
road works). Every number below is our assumption, chosen so that a street holds some obstacle
about 1% of the time at free flow (measured on the 5 km Erbil core: 1.1% of minor-street and
1.3% of all edge-minutes); each field says what it stands for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maps.graph import RoadGraph
from ..maps.sources import ROAD_CLASSES
from ..validation import check_fields
from . import TrafficSeries

OBSTACLE_TYPES = ("none", "stopped_vehicle", "motorcycle", "pedestrian", "road_works")
"""Obstacle type codes stored in :attr:`EventTimeline.obstacle` (0 = no obstacle)."""


@dataclass(frozen=True, eq=False)
class EventTimeline:
    """Events on every graph edge per interval, for ``R`` independent seeded realisations.

    Parameters
    ----------
    interval_s
        Length of one interval in seconds (the traffic series' interval).
    obstacle
        ``(R, T, m)`` int8 obstacle type code present on the edge (0 none).
    closed
        ``(R, T, m)`` bool: the edge is closed (unusable) in that interval.
    collision_prob
        ``(len(OBSTACLE_TYPES),)`` probability that entering an edge holding an obstacle of
        that type ends in a collision (index 0 is 0).
    """

    interval_s: float
    obstacle: np.ndarray
    closed: np.ndarray
    collision_prob: np.ndarray

    @property
    def n_realisations(self) -> int:
        return int(self.obstacle.shape[0])

    @property
    def n_intervals(self) -> int:
        return int(self.obstacle.shape[1])


@dataclass(frozen=True)
class EventsConfig:
    """Rates, durations and collision probabilities of the events model (all assumptions).

    Per-class tuples are ordered as :data:`~unav_core.maps.sources.ROAD_CLASSES` (highway, major,
    minor); per-type tuples as ``OBSTACLE_TYPES[1:]`` (stopped vehicle, motorcycle, pedestrian,
    road works).

    Parameters
    ----------
    stopped_vehicle_per_km_h
        Broken-down, double-parked or loading vehicles blocking a lane: 0.5 / 0.8 / 0.4 per
        km·h; arterials carry the most kerbside activity, expressways have shoulders.
    motorcycle_per_km_h
        Motorcycles / tuk-tuks weaving or stopped in the lane: 0.2 / 0.8 / 1.0 per km·h, mostly
        local streets and arterials.
    pedestrian_per_km_h
        Pedestrians on the carriageway (crossing away from crossings, no sidewalk): 0.05 / 0.8
        / 1.2 per km·h; rare on expressways.
    road_works_per_km_h
        Road works occupying a lane: 0.01 / 0.02 / 0.02 per km·h (long-lived, so rare).
    density_gain_per_veh_km
        ``g_j``: relative rate increase per vehicle/km of recorded density. Stopped vehicles
        0.05 (exposure grows with traffic: x2 at 20 veh/km), motorcycles 0.03, pedestrians
        and road works 0 (not caused by traffic).
    mean_duration_s
        Mean obstacle duration: stopped vehicle 600 s, motorcycle 60 s, pedestrian 60 s, road
        works 3,600 s.
    closure_per_km_h
        Temporary road closures (checkpoints, events, accidents) per km·h of road:
        0.002 / 0.005 / 0.01.
    closure_mean_duration_s
        Mean closure duration (1,200 s).
    collision_prob
        Probability that entering an edge holding an obstacle of each type (``OBSTACLE_TYPES``
        order, index 0 = none) ends in a collision: stopped vehicle 0.3, motorcycle 0.2,
        pedestrian 0.25, road works 0.1 (works are signed, hence the lowest).
    obstacle_rate_scale, closure_rate_scale
        Scenario multipliers of all obstacle rates and of the closure rate (1 = the base model).
    minor_rate_scale
        Extra multiplier of obstacle rates on minor roads (narrow-roads scenario).
    """

    stopped_vehicle_per_km_h: tuple[float, float, float] = (0.5, 0.8, 0.4)
    motorcycle_per_km_h: tuple[float, float, float] = (0.2, 0.8, 1.0)
    pedestrian_per_km_h: tuple[float, float, float] = (0.05, 0.8, 1.2)
    road_works_per_km_h: tuple[float, float, float] = (0.01, 0.02, 0.02)
    density_gain_per_veh_km: tuple[float, float, float, float] = (0.05, 0.03, 0.0, 0.0)
    mean_duration_s: tuple[float, float, float, float] = (600.0, 60.0, 60.0, 3600.0)
    closure_per_km_h: tuple[float, float, float] = (0.002, 0.005, 0.01)
    closure_mean_duration_s: float = 1200.0
    collision_prob: tuple[float, float, float, float, float] = (0.0, 0.3, 0.2, 0.25, 0.1)
    obstacle_rate_scale: float = 1.0
    closure_rate_scale: float = 1.0
    minor_rate_scale: float = 1.0

    def base_rates(self) -> np.ndarray:
        """``(n_classes, n_types)`` obstacle arrivals per km·h (``b`` of the model), unscaled."""
        return np.array([self.stopped_vehicle_per_km_h, self.motorcycle_per_km_h,
                         self.pedestrian_per_km_h, self.road_works_per_km_h], dtype=np.float64).T

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field if a rate, gain, scale or duration is invalid."""
        n_cls, n_types = len(ROAD_CLASSES), len(OBSTACLE_TYPES) - 1
        shapes = {"stopped_vehicle_per_km_h": n_cls, "motorcycle_per_km_h": n_cls,
                  "pedestrian_per_km_h": n_cls, "road_works_per_km_h": n_cls,
                  "density_gain_per_veh_km": n_types, "mean_duration_s": n_types,
                  "closure_per_km_h": n_cls, "collision_prob": n_types + 1}
        for name, n in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"EventsConfig.{name}={getattr(self, name)!r}: expected {n} "
                                 "finite non-negative numbers")
        if np.any(np.asarray(self.mean_duration_s) <= 0):
            raise ValueError(f"EventsConfig.mean_duration_s={self.mean_duration_s!r}: durations must be positive")
        if np.any(np.asarray(self.collision_prob) > 1) or self.collision_prob[0] != 0:
            raise ValueError(f"EventsConfig.collision_prob={self.collision_prob!r}: probabilities in "
                             "[0, 1] with 0 for 'none'")
        check_fields(self, positive=("closure_mean_duration_s",),
                     non_negative=("obstacle_rate_scale", "closure_rate_scale", "minor_rate_scale"))


def obstacle_rates(graph: RoadGraph, traffic: TrafficSeries, *, config: EventsConfig = EventsConfig()) -> np.ndarray:
    """``(T, m, n_types)`` obstacle arrival rates per hour, ``λ_j(e, t)`` of the model."""
    config.validate()
    scale = np.full(graph.n_edges, config.obstacle_rate_scale)
    scale[graph.edge_class == ROAD_CLASSES.index("minor")] *= config.minor_rate_scale
    base = config.base_rates()[graph.edge_class] * (scale * graph.edge_length / 1000.0)[:, None]  # (m, J)
    gain = np.asarray(config.density_gain_per_veh_km)
    return base[None, :, :] * (1.0 + gain[None, None, :] * traffic.density[:, :, None])


def closure_rates(graph: RoadGraph, *, config: EventsConfig = EventsConfig()) -> np.ndarray:
    """``(m,)`` closure arrivals per hour on the road of each edge (zero on the second direction
    of a two-way road: its closures are those of the first)."""
    config.validate()
    rev = graph.reverse_edge
    first = (rev < 0) | (np.arange(graph.n_edges) < rev)
    rate = config.closure_rate_scale * np.asarray(config.closure_per_km_h)[graph.edge_class] * graph.edge_length / 1000
    return np.where(first, rate, 0.0)


def sample_events(graph: RoadGraph, traffic: TrafficSeries, *, config: EventsConfig = EventsConfig(),
                  seed: int, realisations: int = 8) -> EventTimeline:
    """Sample ``realisations`` independent event timelines over ``traffic``'s intervals.

    Raises
    ------
    ValueError
        If ``traffic`` does not belong to ``graph``, ``realisations < 1`` or the config is invalid.
    """
    if traffic.speed.shape[1] != graph.n_edges:
        raise ValueError(f"traffic of {traffic.city!r} has {traffic.speed.shape[1]} edges but the graph of "
                         f"{graph.city!r} has {graph.n_edges}: pass the series recorded on this graph")
    if realisations < 1:
        raise ValueError(f"realisations={realisations!r} must be at least 1")
    T, m, dt_h = traffic.n_intervals, graph.n_edges, traffic.interval_s / 3600.0
    rates = obstacle_rates(graph, traffic, config=config)  # (T, m, J) per hour
    mean_h = np.asarray(config.mean_duration_s) / 3600.0
    # cells: arrivals per interval, and the stationary start (obstacles already present at t = 0:
    # Poisson with mean rate x mean duration; exponential durations are memoryless)
    cum_arrive = np.cumsum(rates.ravel() * dt_h)
    cum_start = np.cumsum((rates[0] * mean_h[None, :]).ravel())
    closure = closure_rates(graph, config=config)
    cum_close = np.cumsum(closure * dt_h * T)
    cum_close_start = np.cumsum(closure * config.closure_mean_duration_s / 3600.0)
    rev = graph.reverse_edge
    obstacle = np.zeros((realisations, T, m), dtype=np.int8)
    closed = np.zeros((realisations, T, m), dtype=bool)
    for r, child in enumerate(np.random.SeedSequence(int(seed)).spawn(realisations)):
        rng = np.random.default_rng(child)
        t0, e, j = np.unravel_index(_poisson_cells(rng, cum_arrive), rates.shape)
        e0, j0 = np.unravel_index(_poisson_cells(rng, cum_start), rates.shape[1:])
        t0, e, j = np.concatenate([t0, np.zeros_like(e0)]), np.concatenate([e, e0]), np.concatenate([j, j0])
        u = np.concatenate([rng.uniform(size=t0.size - e0.size), np.zeros(e0.size)])  # onset within t0
        d = _intervals(rng.exponential(np.asarray(config.mean_duration_s)[j]), traffic.interval_s, u)
        obstacle[r] = _paint(T, m, t0, e, d, code=j + 1)
        e = _poisson_cells(rng, cum_close)
        t0 = rng.integers(0, T, size=e.size)  # a constant rate: onsets uniform over the horizon
        e0 = _poisson_cells(rng, cum_close_start)
        u = np.concatenate([rng.uniform(size=e.size), np.zeros(e0.size)])
        t0, e = np.concatenate([t0, np.zeros_like(e0)]), np.concatenate([e, e0])
        d = _intervals(rng.exponential(config.closure_mean_duration_s, size=e.size), traffic.interval_s, u)
        two_way = rev[e] >= 0  # a closure shuts both directions of the road
        t0, d = np.concatenate([t0, t0[two_way]]), np.concatenate([d, d[two_way]])
        e = np.concatenate([e, rev[e][two_way]])
        closed[r] = _paint(T, m, t0, e, d, code=np.ones(e.size, dtype=np.int64)) > 0
    return EventTimeline(traffic.interval_s, obstacle, closed, np.asarray(config.collision_prob, dtype=np.float64))


def _poisson_cells(rng: np.random.Generator, cumulative: np.ndarray) -> np.ndarray:
    """Indices of the arrivals of independent Poisson cells with means ``diff(cumulative)``:
    a Poisson total, each arrival placed in a cell with probability proportional to its mean."""
    total = float(cumulative[-1]) if cumulative.size else 0.0
    n = rng.poisson(total) if total > 0 else 0
    return np.searchsorted(cumulative, rng.uniform(0.0, total, size=n), side="right").clip(max=cumulative.size - 1)


def _intervals(seconds: np.ndarray, interval_s: float, onset: np.ndarray) -> np.ndarray:
    """Intervals touched by an event starting at fraction ``onset`` of its first interval and
    lasting ``seconds``: ``floor(onset + seconds / interval_s) + 1``."""
    return (np.floor(onset + seconds / interval_s) + 1).astype(np.int64)


def _paint(T: int, m: int, t0: np.ndarray, e: np.ndarray, d: np.ndarray, *, code: np.ndarray) -> np.ndarray:
    """``(T, m)`` int8 codes of events starting at ``t0`` on ``e`` for ``d`` intervals; where
    events overlap the latest onset wins (ties: the higher code)."""
    out = np.full(T * m, -1, dtype=np.int64)
    if t0.size:
        rep = np.repeat(np.arange(t0.size), d)
        step = np.arange(rep.size) - np.repeat(np.cumsum(d) - d, d)
        t = t0[rep] + step
        keep = t < T
        key = t0[rep] * 8 + code[rep]  # onset first, code breaks ties (codes < 8)
        np.maximum.at(out, t[keep] * m + e[rep][keep], key[keep])
    return np.where(out >= 0, out % 8, 0).astype(np.int8).reshape(T, m)


def event_shares(timeline: EventTimeline) -> dict[str, float]:
    """Share of (realisation, interval, edge) samples holding each obstacle type, and closed."""
    counts = np.bincount(timeline.obstacle.ravel().astype(np.int64), minlength=len(OBSTACLE_TYPES))
    shares = {f"{name}_share": float(c / timeline.obstacle.size) for name, c in zip(OBSTACLE_TYPES[1:], counts[1:])}
    return {**shares, "any_obstacle_share": float(counts[1:].sum() / timeline.obstacle.size),
            "closed_share": float(timeline.closed.mean())}
