"""Events model: hand-computed rates, seeded determinism, Poisson statistics, closures."""

from __future__ import annotations

from dataclasses import replace

import networkx as nx
import numpy as np
import pytest

from unav_core.maps.graph import RoadGraph, graph_from_networkx, load_city_graph
from unav_core.traffic import TrafficSeries
from unav_core.traffic.events import OBSTACLE_TYPES, EventsConfig, closure_rates, obstacle_rates, sample_events

TINY = 1e-9  # a duration this short touches exactly one interval


@pytest.fixture(scope="module")
def line() -> RoadGraph:
    """Two roads in a row: 0-1 a 500 m minor street, 1-2 a 1 km major road (both two-way)."""
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for n, x in enumerate((0.0, 500.0, 1500.0)):
        G.add_node(n, x=x, y=0.0)
    for u, v, length, cls in ((0, 1, 500.0, "minor"), (1, 2, 1000.0, "major")):
        G.add_edge(u, v, length=length, road_class=cls)
        G.add_edge(v, u, length=length, road_class=cls)
    return graph_from_networkx(G, city="tiny")


@pytest.fixture(scope="module")
def crop() -> RoadGraph:
    graph, _ = load_city_graph("erbil", radius_m=700.0)
    return graph


def _series(graph: RoadGraph, density: np.ndarray) -> TrafficSeries:
    """A series with the given ``(T, m)`` density (speeds at free flow)."""
    free = TrafficSeries.free_flow(graph, n_intervals=density.shape[0])
    return replace(free, density=density.astype(np.float32))


def test_rates_hand_computed(line):
    minor = int(np.flatnonzero(line.edge_class == 2)[0])
    major = int(np.flatnonzero(line.edge_class == 1)[0])
    density = np.zeros((2, line.n_edges))
    density[1] = 10.0
    rates = obstacle_rates(line, _series(line, density))
    # stopped vehicle on the minor street: 0.4 /km/h x 0.5 km x (1 + 0.05 x 10) at 10 veh/km
    assert rates[0, minor, 0] == pytest.approx(0.2)
    assert rates[1, minor, 0] == pytest.approx(0.3)
    # pedestrians on the major road: 0.8 /km/h x 1 km, no density gain
    assert rates[1, major, 2] == pytest.approx(0.8)
    scaled = obstacle_rates(line, _series(line, density),
                            config=EventsConfig(obstacle_rate_scale=2.0, minor_rate_scale=1.5))
    assert scaled[1, minor, 0] == pytest.approx(0.3 * 3.0)
    assert scaled[1, major, 2] == pytest.approx(0.8 * 2.0)
    # closures per road: 0.01 /km/h x 0.5 km on one direction of the minor street, 0 on the other
    close = closure_rates(line, config=EventsConfig(closure_rate_scale=3.0))
    rev = line.reverse_edge
    assert sorted([close[minor], close[rev[minor]]]) == pytest.approx([0.0, 3 * 0.005])


def test_same_seed_same_events_and_prefix_stable(crop):
    traffic = TrafficSeries.free_flow(crop, n_intervals=30)
    a = sample_events(crop, traffic, seed=7, realisations=4)
    b = sample_events(crop, traffic, seed=7, realisations=4)
    c = sample_events(crop, traffic, seed=8, realisations=4)
    d = sample_events(crop, traffic, seed=7, realisations=2)
    assert a.obstacle.shape == (4, 30, crop.n_edges) and a.obstacle.dtype == np.int8
    assert a.closed.shape == a.obstacle.shape and a.closed.dtype == bool
    assert np.array_equal(a.obstacle, b.obstacle) and np.array_equal(a.closed, b.closed)
    assert not np.array_equal(a.obstacle, c.obstacle)
    assert np.array_equal(a.obstacle[:2], d.obstacle) and np.array_equal(a.closed[:2], d.closed)
    assert not np.array_equal(a.obstacle[0], a.obstacle[1])  # realisations differ
    assert set(np.unique(a.obstacle)) <= set(range(len(OBSTACLE_TYPES)))
    assert a.collision_prob.shape == (len(OBSTACLE_TYPES),) and a.collision_prob[0] == 0


def _z(observed: float, p: np.ndarray) -> float:
    """z-score of a count of independent Bernoulli(p) cells."""
    return (observed - p.sum()) / np.sqrt((p * (1 - p)).sum())


def test_poisson_counts_match_rates(crop):
    """With one-interval obstacles a cell is occupied iff at least one arrival fell into it:
    P = 1 - exp(-Σ_j λ_j Δt); the occupied-cell count must match within 4 sigma, per type too."""
    config = EventsConfig(mean_duration_s=(TINY,) * 4, obstacle_rate_scale=20.0)
    traffic = TrafficSeries.free_flow(crop, n_intervals=20)
    ev = sample_events(crop, traffic, config=config, seed=3, realisations=6)
    lam = obstacle_rates(crop, traffic, config=config) * traffic.interval_s / 3600.0  # (T, m, J)
    p_any = np.broadcast_to(1 - np.exp(-lam.sum(axis=2)), ev.obstacle.shape)
    assert p_any.sum() > 2000  # a real sample
    assert abs(_z((ev.obstacle > 0).sum(), p_any)) < 4
    for j in range(lam.shape[2]):  # each type's share ~ its rate share (overlaps are rare here)
        p_j = np.broadcast_to(1 - np.exp(-lam[:, :, j]), ev.obstacle.shape)
        assert abs(_z((ev.obstacle == j + 1).sum(), p_j)) < 4.5


def test_density_raises_rates(crop):
    config = EventsConfig(mean_duration_s=(TINY,) * 4, motorcycle_per_km_h=(0, 0, 0), pedestrian_per_km_h=(0, 0, 0),
                          road_works_per_km_h=(0, 0, 0), obstacle_rate_scale=20.0)
    density = np.zeros((20, crop.n_edges))
    density[10:] = 40.0  # second half: 40 veh/km, rate x (1 + 0.05 x 40) = x3
    ev = sample_events(crop, _series(crop, density), config=config, seed=5, realisations=6)
    quiet, busy = (ev.obstacle[:, :10] > 0).sum(), (ev.obstacle[:, 10:] > 0).sum()
    assert quiet > 300
    assert 2.5 < busy / quiet < 3.5


def test_durations_and_stationary_start(crop):
    """Road works only (mean 300 s, 60 s intervals): an arrival touches D/Δt + 1 = 6 intervals on
    average, so each cell is occupied with p ≈ λ (D + Δt) / 3600, at t = 0 as later."""
    config = EventsConfig(stopped_vehicle_per_km_h=(0, 0, 0), motorcycle_per_km_h=(0, 0, 0),
                          pedestrian_per_km_h=(0, 0, 0), road_works_per_km_h=(1.0, 1.0, 1.0),
                          mean_duration_s=(1, 1, 1, 300.0))
    traffic = TrafficSeries.free_flow(crop, n_intervals=120)
    ev = sample_events(crop, traffic, config=config, seed=11, realisations=4)
    lam = obstacle_rates(crop, traffic, config=config)[0, :, 3]  # per hour
    p = np.broadcast_to(lam * (300.0 + 60.0) / 3600.0, (4, 20) + lam.shape)
    for window in (slice(0, 20), slice(100, 120)):
        assert abs(_z((ev.obstacle[:, window] == 4).sum(), p)) < 4
    occ = ev.obstacle == 4
    n_runs = occ[:, 0].sum() + (occ[:, 1:] & ~occ[:, :-1]).sum()
    assert 5.0 < occ.sum() / n_runs < 6.5  # ≈ 6, a little less: runs end at the horizon


def test_closures_close_both_directions_at_configured_rate(crop):
    config = EventsConfig(closure_per_km_h=(1.0, 1.0, 1.0), closure_mean_duration_s=TINY)
    traffic = TrafficSeries.free_flow(crop, n_intervals=20)
    ev = sample_events(crop, traffic, config=config, seed=2, realisations=6)
    rev = crop.reverse_edge
    two_way = rev >= 0
    assert np.array_equal(ev.closed[:, :, two_way], ev.closed[:, :, rev[two_way]])
    lam = closure_rates(crop, config=config) * traffic.interval_s / 3600.0
    first = (rev < 0) | (np.arange(crop.n_edges) < rev)
    p = np.broadcast_to(1 - np.exp(-lam[first]), ev.closed[:, :, first].shape)
    assert abs(_z(ev.closed[:, :, first].sum(), p)) < 4


def test_bad_inputs(crop, line):
    with pytest.raises(ValueError, match="pass the series recorded on this graph"):
        sample_events(crop, TrafficSeries.free_flow(line), seed=0)
    with pytest.raises(ValueError, match=r"EventsConfig.pedestrian_per_km_h=\(1, -1, 0\)"):
        sample_events(crop, TrafficSeries.free_flow(crop), config=EventsConfig(pedestrian_per_km_h=(1, -1, 0)),
                      seed=0)
    with pytest.raises(ValueError, match="realisations=0"):
        sample_events(crop, TrafficSeries.free_flow(crop), seed=0, realisations=0)
    with pytest.raises(ValueError, match=r"EventsConfig.closure_mean_duration_s must be a finite number > 0, got 0"):
        EventsConfig(closure_mean_duration_s=0).validate()
    with pytest.raises(ValueError, match=r"EventsConfig.mean_duration_s=\(600, 0, 60, 3600\): durations must be"):
        EventsConfig(mean_duration_s=(600, 0, 60, 3600)).validate()
