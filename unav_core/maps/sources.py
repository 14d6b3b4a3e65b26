"""Reading real road data: the shared GeoJSON files, user OSM XML files, and osmnx fetches.

The result is always a ``networkx.MultiDiGraph`` in osmnx conventions (``crs`` graph
attribute, node ``x``/``y`` in degrees, edge ``length`` in metres, ``highway`` tag), cropped
to the city's study circle and not yet simplified; :mod:`unav_core.maps.graph` compiles it.

The shared files carry only a road class (``highway`` | ``major`` | ``minor``), a structure
(``normal`` | ``bridge`` | ``tunnel``) and a name: no one-way flags, so every road is two-way.
"""

from __future__ import annotations

import gzip
import json
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from ..cache import REPO_ROOT, atomic_path, file_digest
from .cities import City, get_city

ROAD_CLASSES = ("highway", "major", "minor")
"""Road classes, from the fastest to the slowest; the index is the compiled class code."""

_CLASS_TO_OSM_HIGHWAY = {"highway": "trunk", "major": "primary", "minor": "residential"}
_OSM_HIGHWAY_TO_CLASS = {
    **dict.fromkeys(("motorway", "motorway_link", "trunk", "trunk_link"), "highway"),
    **dict.fromkeys(("primary", "primary_link", "secondary", "secondary_link",
                     "tertiary", "tertiary_link"), "major"),
}
_XML_SUFFIXES = (".osm", ".osm.xml", ".osm.bz2", ".xml")
EARTH_RADIUS_M = 6_371_009.0


class DataError(RuntimeError):
    """Road data is missing, unreadable or unusable; the message says which file and what to do."""


class NoDataError(DataError):
    """No road data exists on this machine for a city (and none could be fetched)."""


@dataclass(frozen=True)
class RoadSource:
    """Where a city's roads come from.

    Parameters
    ----------
    city
        The registered city.
    path
        The file that is read.
    kind
        ``"geojson"`` (shared files), ``"osm_xml"`` (user-supplied) or ``"graphml"`` (osmnx fetch).
    digest
        sha256 of the file bytes: part of every cache key derived from it.
    """

    city: City
    path: Path
    kind: str
    digest: str


def osm_dir() -> Path:
    """Return the folder of road files: ``$UNAV_OSM_DIR``, else ``../shared/osm`` beside the repo."""
    return Path(os.environ.get("UNAV_OSM_DIR", REPO_ROOT.parent / "shared" / "osm"))


def fetched_dir() -> Path:
    """Return the folder where osmnx downloads are kept (``$UNAV_FETCH_DIR`` or ``data/fetched``)."""
    return Path(os.environ.get("UNAV_FETCH_DIR", REPO_ROOT / "data" / "fetched"))


def find_source(city: str | City) -> RoadSource:
    """Locate the road file for ``city``.

    Looks, in order, for a user OSM XML file ``<key>.osm`` (or ``.osm.xml``, ``.osm.bz2``) in
    :func:`osm_dir`, the shared GeoJSON file, and an earlier osmnx download.

    Raises
    ------
    NoDataError
        If none exists; the message says where it looked and how to add data.
    DataError
        If the data folder itself is missing.
    """
    city = city if isinstance(city, City) else get_city(city)
    folder = osm_dir()
    for suffix in _XML_SUFFIXES:
        path = folder / f"{city.key}{suffix}"
        if path.is_file():
            return RoadSource(city, path, "osm_xml", file_digest(path))
    pbf = folder / f"{city.key}.osm.pbf"
    if pbf.is_file():
        raise DataError(
            f"{pbf}: PBF is not read directly; convert it to OSM XML with "
            f"`osmium cat {pbf.name} -o {city.key}.osm` in the same folder"
        )
    if city.shared_file is not None:
        if not folder.is_dir():
            raise DataError(
                f"road data folder {folder} does not exist: put the shared data beside the "
                "repository (../shared/osm) or point UNAV_OSM_DIR at the folder"
            )
        path = folder / city.shared_file
        if not path.is_file():
            raise DataError(f"{path}: road file for {city.name} is missing from {folder}")
        return RoadSource(city, path, "geojson", file_digest(path))
    fetched = fetched_dir() / f"{city.key}.graphml"
    if fetched.is_file():
        return RoadSource(city, fetched, "graphml", file_digest(fetched))
    raise NoDataError(
        f"no road data for {city.name} on this machine: no file in {folder} and no osmnx "
        f"download in {fetched_dir()}; run `unav data fetch {city.key}` where OpenStreetMap "
        f"is reachable, or put {city.key}.osm there"
    )


def fetch_city(city: str | City, *, timeout_s: float = 20.0) -> Path:
    """Download the drivable network of ``city``'s study circle with osmnx and keep it.

    Raises
    ------
    NoDataError
        If the download fails (no network, no roads); the message carries osmnx's own error.
    """
    import osmnx as ox

    city = city if isinstance(city, City) else get_city(city)
    ox.settings.requests_timeout = timeout_s
    ox.settings.use_cache = False
    ox.settings.overpass_rate_limit = False  # its status probe waits ~60 s when offline
    try:
        G = ox.graph_from_point((city.lat, city.lon), dist=city.radius_m,
                                network_type="drive", simplify=False, retain_all=True)
    except Exception as exc:  # osmnx raises requests / Overpass / empty-graph errors (chained for the detail)
        raise NoDataError(f"no road data for {city.name}: the osmnx download from the Overpass API failed "
                          f"({_one_line(exc)}); put {city.key}.osm in {osm_dir()} (or point UNAV_OSM_DIR at "
                          f"a folder with it), or run `unav data fetch {city.key}` where OpenStreetMap is "
                          "reachable") from exc
    target = fetched_dir() / f"{city.key}.graphml"
    with atomic_path(target) as tmp:
        ox.save_graphml(G, tmp)
    return target


def _one_line(exc: Exception) -> str:
    """A download error in a few words: no connection, or the error's type and its first line."""
    import requests

    if isinstance(exc, requests.ConnectionError):
        return "no connection to the server"
    if isinstance(exc, requests.Timeout):
        return "the request timed out"
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {first[:120]}" if first else type(exc).__name__


def load_raw_graph(source: RoadSource) -> nx.MultiDiGraph:
    """Read ``source`` and return the unsimplified study-area graph (WGS84, two-way roads).

    Raises
    ------
    DataError
        If the file is unreadable or holds no roads inside the study circle.
    """
    if source.kind == "geojson":
        G = _graph_from_geojson(source.path, source.city)
    else:
        G = _graph_from_osmnx_file(source)
    if G.number_of_edges() == 0:
        raise DataError(
            f"{source.path}: no roads within {source.city.radius_m:.0f} m of {source.city.name}'s "
            f"centre ({source.city.lat}, {source.city.lon}); check the centre in cities.py or the file"
        )
    return G


def read_features(path: Path) -> list[dict]:
    """Return the LineString features of a gzipped GeoJSON road file.

    Raises
    ------
    DataError
        If the file is missing, not gzip, truncated, not JSON, or not a FeatureCollection.
    """
    path = Path(path)
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError as exc:
        raise DataError(f"{path}: file not found") from exc
    except (OSError, EOFError, zlib.error) as exc:
        raise DataError(f"{path}: not a readable gzip file ({exc}); the file is truncated "
                        "or corrupt: copy it again from the source") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not valid GeoJSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise DataError(f"{path}: not a GeoJSON FeatureCollection (type="
                        f"{doc.get('type') if isinstance(doc, dict) else type(doc).__name__!r})")
    feats = [f for f in doc.get("features", []) if (f.get("geometry") or {}).get("type") == "LineString"]
    if not feats:
        raise DataError(f"{path}: the FeatureCollection holds no LineString roads")
    return feats


def haversine_m(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Great-circle distance in metres (vectorised)."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dphi, dlmb = p2 - p1, np.radians(np.asarray(lon2) - np.asarray(lon1))
    a = np.sin(dphi / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dlmb / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(a))


def _graph_from_geojson(path: Path, city: City) -> nx.MultiDiGraph:
    """Build a two-way graph from shared vertex coordinates, keeping segments in the circle."""
    G = nx.MultiDiGraph(crs="epsg:4326", city=city.key)
    node_ids: dict[tuple[float, float], int] = {}
    for feat in read_features(path):
        props = feat.get("properties") or {}
        road_class = props.get("roadClass", "minor")
        if road_class not in ROAD_CLASSES:
            road_class = "minor"
        structure = props.get("structure", "normal")
        coords = np.asarray(feat["geometry"]["coordinates"], dtype=float)
        if coords.ndim != 2 or len(coords) < 2:
            continue
        inside = haversine_m(city.lat, city.lon, coords[:, 1], coords[:, 0]) <= city.radius_m
        seg_len = haversine_m(coords[:-1, 1], coords[:-1, 0], coords[1:, 1], coords[1:, 0])
        attrs = {"highway": _CLASS_TO_OSM_HIGHWAY[road_class], "road_class": road_class,
                 "bridge": structure == "bridge", "tunnel": structure == "tunnel",
                 "name": props.get("name") or "", "oneway": False}
        for i in range(len(coords) - 1):
            if not (inside[i] and inside[i + 1]) or seg_len[i] <= 0:
                continue
            u = _node(G, node_ids, coords[i])
            v = _node(G, node_ids, coords[i + 1])
            G.add_edge(u, v, length=float(seg_len[i]), reversed=False, **attrs)
            G.add_edge(v, u, length=float(seg_len[i]), reversed=True, **attrs)
    return G


def _node(G: nx.MultiDiGraph, ids: dict, lonlat: np.ndarray) -> int:
    key = (round(float(lonlat[0]), 7), round(float(lonlat[1]), 7))
    nid = ids.get(key)
    if nid is None:
        nid = ids[key] = len(ids)
        G.add_node(nid, x=key[0], y=key[1])
    return nid


def _graph_from_osmnx_file(source: RoadSource) -> nx.MultiDiGraph:
    """Read OSM XML or a fetched GraphML file and crop it to the study circle."""
    import osmnx as ox

    try:
        if source.kind == "osm_xml":
            G = ox.graph_from_xml(source.path, simplify=False, retain_all=True)
        else:
            G = ox.load_graphml(source.path)
    except Exception as exc:
        raise DataError(f"{source.path}: could not be read as OSM data ({type(exc).__name__}: {exc})") from exc
    city = source.city
    keep = [n for n, d in G.nodes(data=True)
            if haversine_m(city.lat, city.lon, d["y"], d["x"]) <= city.radius_m]
    G = G.subgraph(keep).copy()
    for _, _, d in G.edges(data=True):
        tag = d.get("highway", "residential")
        tag = tag[0] if isinstance(tag, list) else tag
        d["road_class"] = _OSM_HIGHWAY_TO_CLASS.get(tag, "minor")
        d["bridge"] = str(d.get("bridge", "no")).lower() not in ("no", "false", "none", "")
        d["tunnel"] = str(d.get("tunnel", "no")).lower() not in ("no", "false", "none", "")
        name = d.get("name", "")
        d["name"] = name[0] if isinstance(name, list) else (name or "")
    return G
