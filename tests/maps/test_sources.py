"""Loading road data: shared GeoJSON, user OSM XML, and every bad input the issue lists."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from unav_core.cache import cache_dir
from unav_core.maps.dataset import load_city_data
from unav_core.maps.graph import load_city_graph
from unav_core.maps.sources import DataError, NoDataError, find_source, osm_dir

ERBIL = (36.1912, 44.0094)
SHARED_OSM = osm_dir()  # resolved before any test overrides UNAV_OSM_DIR


@pytest.fixture
def data_dir(tmp_path, monkeypatch) -> Path:
    """An empty road-data folder and an empty cache, both private to the test."""
    folder = tmp_path / "osm"
    folder.mkdir()
    monkeypatch.setenv("UNAV_OSM_DIR", str(folder))
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("UNAV_FETCH_DIR", str(tmp_path / "fetched"))
    return folder


def _write_geojson(path: Path, features: list[dict]) -> None:
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        json.dump({"type": "FeatureCollection", "features": features}, fh)


def _road(coords, road_class="minor", structure="normal") -> dict:
    return {"type": "Feature", "properties": {"roadClass": road_class, "structure": structure},
            "geometry": {"type": "LineString", "coordinates": coords}}


def test_unknown_city_names_the_value():
    with pytest.raises(ValueError, match="unknown city 'atlantis'.*baghdad"):
        find_source("atlantis")


def test_missing_data_folder(data_dir, monkeypatch):
    monkeypatch.setenv("UNAV_OSM_DIR", str(data_dir / "nowhere"))
    with pytest.raises(DataError, match="does not exist.*UNAV_OSM_DIR"):
        find_source("erbil")


def test_missing_file(data_dir):
    with pytest.raises(DataError, match="erbil.roads.geojson.gz: road file for Erbil is missing"):
        find_source("erbil")


def test_truncated_gzip_is_reported_and_leaves_no_cache(data_dir):
    src = SHARED_OSM / "erbil.roads.geojson.gz"
    (data_dir / "erbil.roads.geojson.gz").write_bytes(src.read_bytes()[:50_000])
    with pytest.raises(DataError, match="truncated or corrupt"):
        load_city_graph("erbil")
    assert not list(cache_dir("graphs").iterdir())


def test_not_gzip(data_dir):
    (data_dir / "erbil.roads.geojson.gz").write_text("this is not gzip")
    with pytest.raises(DataError, match="not a readable gzip"):
        load_city_graph("erbil")


def test_not_geojson(data_dir):
    with gzip.open(data_dir / "erbil.roads.geojson.gz", "wt") as fh:
        json.dump({"hello": "world"}, fh)
    with pytest.raises(DataError, match="not a GeoJSON FeatureCollection"):
        load_city_graph("erbil")


def test_study_area_without_roads(data_dir):
    far = [[10.0, 50.0], [10.001, 50.001]]
    _write_geojson(data_dir / "erbil.roads.geojson.gz", [_road(far)])
    with pytest.raises(DataError, match="no roads within 5000 m of Erbil"):
        load_city_graph("erbil")


def test_pbf_asks_for_conversion(data_dir):
    (data_dir / "erbil.osm.pbf").write_bytes(b"\x00")
    with pytest.raises(DataError, match="osmium cat"):
        find_source("erbil")


def test_city_without_data_is_a_no_data_record(data_dir):
    with pytest.raises(NoDataError, match="no road data for Basra"):
        find_source("basra")
    item = load_city_data("basra")
    assert item.graph is None and "Basra" in item.reason


def test_geojson_graph_joins_shared_vertices(data_dir):
    lat, lon = ERBIL
    d = 0.001  # about 100 m
    cross = [
        _road([[lon - 2 * d, lat], [lon - d, lat], [lon, lat], [lon + d, lat], [lon + 2 * d, lat]], "major"),
        _road([[lon, lat - 2 * d], [lon, lat - d], [lon, lat], [lon, lat + d], [lon, lat + 2 * d]],
              "minor", "bridge"),
        _road([[lon + d, lat], [lon + d, lat + d], [lon, lat + d]], "minor"),
        _road([[lon - d, lat], [lon - d, lat - d], [lon, lat - d]], "minor"),
    ]
    _write_geojson(data_dir / "erbil.roads.geojson.gz", cross)
    g, _ = load_city_graph("erbil")
    # junctions (centre + four arm joints) and four dead ends remain; the two corners are merged away
    assert g.n_nodes == 9
    assert (g.reverse_edge >= 0).all()
    assert g.edge_bridge.any() and set(g.edge_class.tolist()) == {1, 2}
    assert g.degree.max() == 4 and g.is_intersection.sum() == 5 and (g.degree == 1).sum() == 4


OSM_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" lat="{la0}" lon="{lo0}"/>
  <node id="2" lat="{la0}" lon="{lo1}"/>
  <node id="3" lat="{la1}" lon="{lo1}"/>
  <node id="4" lat="{la1}" lon="{lo0}"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/></way>
  <way id="11"><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="12"><nd ref="3"/><nd ref="4"/><tag k="highway" v="motorway"/><tag k="oneway" v="yes"/></way>
  <way id="13"><nd ref="4"/><nd ref="1"/><tag k="highway" v="residential"/><tag k="bridge" v="yes"/></way>
</osm>
"""


def test_user_osm_xml_takes_precedence(data_dir):
    lat, lon = ERBIL
    (data_dir / "erbil.osm").write_text(OSM_XML.format(la0=lat, la1=lat + 0.002, lo0=lon, lo1=lon + 0.002))
    assert find_source("erbil").kind == "osm_xml"
    g, report = load_city_graph("erbil")
    assert report.source.kind == "osm_xml"
    assert g.n_nodes == 4
    # three two-way roads and one one-way motorway: 3 * 2 + 1 directed edges
    assert g.n_edges == 7
    assert sorted(set(g.edge_class.tolist())) == [0, 1, 2]
    assert g.edge_bridge.sum() == 2


def test_corrupt_osm_xml(data_dir):
    (data_dir / "erbil.osm").write_text("<osm><node id=")
    with pytest.raises(DataError, match="erbil.osm: could not be read as OSM data"):
        load_city_graph("erbil")


def test_shared_file_copy_loads_like_the_original(data_dir):
    src = SHARED_OSM / "mosul.roads.geojson.gz"
    shutil.copy(src, data_dir / "mosul.roads.geojson.gz")
    g, report = load_city_graph("mosul", radius_m=700.0)
    assert not report.cache_hit and g.n_nodes > 50


def test_a_failed_download_is_one_line_that_says_what_to_do(monkeypatch, tmp_path):
    from unav_core.maps.sources import fetch_city

    monkeypatch.setenv("UNAV_OSM_DIR", str(tmp_path / "osm"))
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    try:
        fetch_city("basra", timeout_s=5.0)  # the real download: these machines reach no Overpass server
    except NoDataError as err:
        message = str(err)
    else:
        pytest.skip("OpenStreetMap is reachable from this machine: no failed download to read")
    assert "\n" not in message and "Max retries" not in message and "HTTPSConnectionPool" not in message
    assert "basra.osm" in message and str(tmp_path / "osm") in message and "unav data fetch basra" in message
