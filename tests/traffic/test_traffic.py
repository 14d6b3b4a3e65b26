"""SUMO traffic on a real small crop of Erbil: network, mapping, demand, libsumo series, cache, errors."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hand_graphs import hand_graph

from unav_core.maps.graph import RoadGraph, load_city_graph
from unav_core.traffic import (
    SumoError,
    SumoNetwork,
    TrafficConfig,
    load_traffic,
    load_traffic_many,
    run_netconvert,
    speed_ratio,
    sumo_network,
    write_osm_xml,
)

SIM_S = 300.0
# The crop's trips are ~0.75 km against ~5 km on the 5 km cores, so the same density needs a
# higher insertion rate: on this crop (mesoscopic, 300 s after a 120 s warm-up) 4 vs 120
# veh/h/lane-km gave network speed ratios of 0.91 vs 0.43 (60 gave 0.88: the capacity edge);
# the defaults are calibrated on the cores.
CROP = TrafficConfig(offpeak_veh_h_lane_km=4.0, peak_veh_h_lane_km=120.0, warmup_s=120.0)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A fresh cache for this module: every run exercises netconvert and SUMO."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UNAV_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def crop(cache) -> RoadGraph:
    graph, _ = load_city_graph("erbil", radius_m=700.0)
    return graph


@pytest.fixture(scope="module")
def net(crop) -> SumoNetwork:
    return sumo_network(crop, config=CROP)


@pytest.fixture(scope="module")
def offpeak(crop):
    return load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=0)


@pytest.fixture(scope="module")
def peak(crop):
    return load_traffic(crop, "peak", config=CROP, sim_seconds=SIM_S, seed=0)


def test_network_builds_and_maps_back(crop, net):
    assert net.net_file.is_file() and net.n_sumo_edges > 0.8 * crop.n_edges
    # every graph edge -> SUMO edges -> the same graph edge
    for e, ids in enumerate(net.graph_to_sumo):
        assert all(net.sumo_to_graph[s] == e for s in ids)
    covered = net.covered
    assert net.coverage_count == pytest.approx(covered.mean())
    # measured on this crop: 91% of edges and 98% of the length; the gap is edges inside
    # junction clusters joined by netconvert (--junctions.join, 10 m), which are short
    assert net.coverage_count >= 0.88 and net.coverage_length >= 0.97
    assert np.median(crop.edge_length[~covered]) < 30.0
    # the mapping is geometric, not just by name: SUMO lengths follow the graph lengths, short
    # by the junction areas at both ends (measured: median 15 m, 95% within 34 m)
    single = [e for e, ids in enumerate(net.graph_to_sumo) if len(ids) == 1]
    sumo_len = np.array([net.sumo_length[net.graph_to_sumo[e][0]] for e in single])
    graph_len = crop.edge_length[single]
    assert np.mean(np.abs(graph_len - sumo_len) < 40.0) > 0.9
    assert np.corrcoef(sumo_len, graph_len)[0, 1] > 0.95


def test_series_shapes_and_ranges(crop, net, offpeak, peak):
    T, m = int(SIM_S / CROP.interval_s), crop.n_edges
    for arr in (offpeak.speed, offpeak.density, offpeak.count):
        assert arr.shape == (T, m) and arr.dtype == np.float32 and np.isfinite(arr).all()
    assert np.array_equal(offpeak.covered, net.covered)
    assert (offpeak.speed >= CROP.min_speed_ms).all()
    assert (offpeak.speed <= crop.edge_speed[None, :].astype(np.float32) + 1e-4).all()
    assert (offpeak.density >= 0).all() and (offpeak.count >= 0).all()
    assert np.array_equal(offpeak.count, np.round(offpeak.count))
    used = offpeak.density.sum(axis=0) > 0
    assert used.sum() > 0.2 * m  # vehicles ran on a good share of the roads
    assert not used[~offpeak.covered].any()  # uncovered edges stay empty (free flow)
    slowed = peak.speed[:, used] < 0.9 * crop.edge_speed[used]
    assert slowed.mean() > 0.05  # recorded speeds, not free flow everywhere
    assert offpeak.meta["inserted"] > 0 and offpeak.meta["routed_vehicles"] >= offpeak.meta["inserted"]


def test_peak_is_slower_and_denser_than_offpeak(crop, offpeak, peak):
    assert peak.meta["inserted"] > 4 * offpeak.meta["inserted"]
    assert speed_ratio(peak, crop) < speed_ratio(offpeak, crop) - 0.1
    assert peak.density.mean() > 3 * offpeak.density.mean()


def test_cache_hit_same_seed_identical_other_seed_different(crop, offpeak):
    path = offpeak.meta["cache_file"]
    again = load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=0)
    assert again.meta["cache_file"] == path
    for name in ("speed", "density", "count", "covered"):
        assert np.array_equal(getattr(again, name), getattr(offpeak, name))
    # rerun from scratch: SUMO with the same seed reproduces the dataset exactly
    import pathlib

    pathlib.Path(path).unlink()
    rerun = load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=0)
    for name in ("speed", "density", "count"):
        assert np.array_equal(getattr(rerun, name), getattr(offpeak, name))
    other = load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=1)
    assert other.meta["cache_file"] != path
    assert not np.array_equal(other.density, offpeak.density)


def test_osm_xml_keeps_graph_ids_and_tags(crop, tmp_path):
    path = tmp_path / "roads.osm"
    write_osm_xml(crop, path)
    root = ET.parse(path).getroot()
    ways = root.findall("way")
    rev = crop.reverse_edge
    assert len(ways) == int(((rev < 0) | (np.arange(crop.n_edges) < rev)).sum())
    way = ways[0]
    e = int(way.get("id"))
    refs = [int(nd.get("ref")) for nd in way.findall("nd")]
    tags = {t.get("k"): t.get("v") for t in way.findall("tag")}
    assert (refs[0], refs[-1]) == (crop.edge_u[e], crop.edge_v[e])
    assert tags["highway"] == {0: "trunk", 1: "primary", 2: "residential"}[int(crop.edge_class[e])]
    assert tags["lanes:forward"] == str(crop.edge_lanes[e])
    assert float(tags["maxspeed"]) == pytest.approx(crop.edge_speed[e] * 3.6, abs=0.5)


def test_netconvert_failure_names_city_and_quotes_netconvert(tmp_path):
    bad = tmp_path / "bad.osm"
    bad.write_text('<osm version="0.6"><node id="1" lat="36.1" lon="44.0"/><way id="2"><nd ref="1"/>')
    target = tmp_path / "net.xml"
    with pytest.raises(SumoError, match=r"erbil: netconvert .* failed") as info:
        run_netconvert(bad, target, city="erbil")
    assert "rror" in str(info.value).split("failed", 1)[1]  # netconvert's own error text
    assert not target.exists() and list(tmp_path.iterdir()) == [bad]


def test_missing_binary_is_a_clear_error_and_writes_nothing(crop, monkeypatch, tmp_path):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("SUMO_HOME", str(tmp_path / "no-sumo"))
    with pytest.raises(SumoError, match=r"erbil: SUMO netconvert not found at .*no-sumo"):
        load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=0)
    assert not list((tmp_path / "cache").rglob("*.npz"))


def test_corrupt_network_file_quotes_the_tool(crop, monkeypatch, tmp_path):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    net = sumo_network(crop, config=CROP)
    net.net_file.write_text("<net><edge id='0'")  # truncated
    with pytest.raises(SumoError, match="erbil: randomTrips.py failed") as info:
        load_traffic(crop, "offpeak", config=CROP, sim_seconds=SIM_S, seed=0)
    assert "Error" in str(info.value) or "rror" in str(info.value)
    assert not list((tmp_path / "cache").rglob("*.npz"))


def test_no_routable_trips(monkeypatch, tmp_path):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    tiny = hand_graph({0: (410_000.0, 4_006_000.0), 1: (410_080.0, 4_006_000.0)}, [(0, 1)], city="erbil")
    with pytest.raises(SumoError, match="erbil: no routable trips"):
        load_traffic(tiny, "peak", config=CROP, sim_seconds=SIM_S, seed=0)
    assert not list((tmp_path / "cache").rglob("*.npz"))


def test_bad_level_and_horizon(crop):
    with pytest.raises(ValueError, match="unknown traffic level 'rush'"):
        load_traffic(crop, "rush", config=CROP, sim_seconds=SIM_S, seed=0)
    with pytest.raises(ValueError, match="multiple of interval_s=60"):
        load_traffic(crop, "peak", config=CROP, sim_seconds=90.0, seed=0)
    with pytest.raises(ValueError, match="unknown traffic level"):
        CROP.demand("evening")


def test_many_returns_the_cached_series(crop, offpeak, peak):
    series = load_traffic_many([crop], config=CROP, sim_seconds=SIM_S, seed=0, workers=2)
    assert set(series) == {("erbil", "offpeak"), ("erbil", "peak")}
    assert np.array_equal(series[("erbil", "peak")].speed, peak.speed)
    assert series[("erbil", "offpeak")].meta["cache_file"] == offpeak.meta["cache_file"]


def test_microscopic_model_runs_on_the_crop(crop, offpeak):
    micro = load_traffic(crop, "peak", config=dataclasses.replace(CROP, mesoscopic=False), sim_seconds=SIM_S, seed=0)
    assert micro.meta["cache_file"] != offpeak.meta["cache_file"] and micro.meta["inserted"] > 0
    assert np.isfinite(micro.speed).all() and (micro.speed <= crop.edge_speed[None, :] + 1e-4).all()
    assert speed_ratio(micro, crop) < speed_ratio(offpeak, crop)


def test_edge_pieces_add_travel_times_and_weight_densities_by_length():
    """Graph edge 0 = two SUMO pieces (100 m at 10 m/s, 50 m at 5 m/s), edge 1 one piece, edge 2 none."""
    from unav_core.traffic import EdgePieces

    pieces = EdgePieces([["a", "b"], ["c"], []], {"a": 100.0, "b": 50.0, "c": 0.0})
    assert pieces.ids == ["a", "b", "c"] and pieces.edge.tolist() == [0, 0, 1]
    assert pieces.first.tolist() == [True, False, True] and pieces.covered.tolist() == [True, True, False]
    free_flow = np.array([20.0, 20.0, 15.0])
    speed = pieces.edge_speed(np.array([[10.0, 5.0, 4.0], [20.0, 20.0, 8.0]]), free_flow)
    np.testing.assert_allclose(speed, [[150.0 / 20.0, 4.0, 15.0], [20.0, 8.0, 15.0]])  # 150 m in 10 s + 10 s
    density = pieces.edge_density(np.array([30.0, 60.0, 7.0]))
    np.testing.assert_allclose(density, [(30.0 * 100 + 60.0 * 50) / 150.0, 7.0, 0.0])
