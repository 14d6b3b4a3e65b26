"""A city's SUMO network: the graph as OSM XML, netconvert, and the SUMO <-> graph edge mapping.

:func:`write_osm_xml` writes node id = graph node index and one way per road with its polyline
(way id = the graph edge of the way's direction); ``netconvert`` imports it with the usual OSM
options, and every SUMO edge is mapped back to its graph edge (SUMO names the two directions of
way ``w`` ``w`` and ``-w``, and pieces of a split way ``w#k``). :class:`EdgePieces` aggregates
per-piece SUMO speeds onto graph edges (the recorded series and the live closed loop both use it).
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import scipy.sparse as sp

from ..cache import atomic_path, atomic_write_text, cache_dir, config_key
from ..maps.graph import RoadGraph
from ..maps.sources import _CLASS_TO_OSM_HIGHWAY, ROAD_CLASSES
from .config import DEFAULT_TRAFFIC_CONFIG, TRAFFIC_VERSION, TrafficConfig
from .tools import SumoError, run_tool, sumo_tool, sumo_version


@dataclass(frozen=True, eq=False)
class SumoNetwork:
    """A city's SUMO network and its mapping onto the graph.

    Parameters
    ----------
    city
        City key.
    key
        Content hash of the graph and the netconvert options (the cache key).
    net_file
        The ``.net.xml`` file.
    graph_to_sumo
        SUMO edge ids per graph edge, in driving order (empty: not covered).
    sumo_to_graph
        Graph edge of every SUMO edge that maps to one.
    sumo_length
        Length in metres of every SUMO edge in ``sumo_to_graph``.
    coverage_count, coverage_length
        Share of graph edges, by count and by length, that map to at least one SUMO edge.
    n_sumo_edges, n_junctions, n_tls
        Normal (non-internal) SUMO edges, junctions, traffic-light programmes.
    lane_km
        Lane-kilometres of the SUMO network (demand is scaled by it).
    build_seconds
        Wall seconds netconvert and the mapping took when the network was built.
    """

    city: str
    key: str
    net_file: Path
    graph_to_sumo: list[list[str]]
    sumo_to_graph: dict[str, int]
    sumo_length: dict[str, float]
    coverage_count: float
    coverage_length: float
    n_sumo_edges: int
    n_junctions: int
    n_tls: int
    lane_km: float
    build_seconds: float

    @property
    def covered(self) -> np.ndarray:
        """``(m,)`` bool: the graph edge has at least one SUMO edge."""
        return np.array([bool(ids) for ids in self.graph_to_sumo])

    @cached_property
    def pieces(self) -> EdgePieces:
        """The SUMO pieces of every graph edge (:class:`EdgePieces`)."""
        return EdgePieces(self.graph_to_sumo, self.sumo_length)


class EdgePieces:
    """The SUMO edges ("pieces") of every graph edge, flattened in graph-edge and driving order,
    and the aggregation of per-piece quantities onto graph edges.

    A graph edge made of pieces ``i`` of length ``L_i`` (at least 0.1 m) gets the speed
    ``ΣL_i / Σ(L_i / v_i)`` (travel times add up) and the density ``Σ k_i L_i / ΣL_i``. The recorded
    series (:func:`~unav_core.traffic.load_traffic`) and the live closed loop
    (:class:`~unav_core.sumo_eval.live.LiveNetwork`) both aggregate this way.

    Parameters
    ----------
    graph_to_sumo, sumo_length
        :attr:`SumoNetwork.graph_to_sumo` and :attr:`SumoNetwork.sumo_length`.

    Attributes
    ----------
    ids
        ``P`` SUMO edge ids.
    edge
        ``(P,)`` graph edge of each piece.
    length
        ``(P,)`` piece length in metres (at least 0.1).
    first
        ``(P,)`` bool: the piece is its graph edge's first in driving order.
    matrix
        ``(P, m)`` sparse piece -> graph edge incidence.
    covered
        ``(m,)`` bool: the graph edge has at least one piece.
    """

    def __init__(self, graph_to_sumo: list[list[str]], sumo_length: dict[str, float]) -> None:
        m = len(graph_to_sumo)
        self.ids = [s for ids in graph_to_sumo for s in ids]
        self.edge = np.array([e for e, ids in enumerate(graph_to_sumo) for _ in ids], dtype=np.int64)
        self.length = np.array([max(sumo_length[s], 0.1) for s in self.ids])
        self.first = np.array([i == 0 for ids in graph_to_sumo for i in range(len(ids))], dtype=bool)
        P = len(self.ids)
        self.matrix = sp.csr_matrix((np.ones(P), (np.arange(P), self.edge)), shape=(P, m))
        self.edge_length = self.length @ self.matrix
        self.covered = self.edge_length > 0

    def edge_speed(self, piece_speed: np.ndarray, free_flow: np.ndarray) -> np.ndarray:
        """``(..., m)`` graph-edge speeds from ``(..., P)`` positive piece speeds: ``ΣL_i / Σ(L_i / v_i)``
        on covered edges, ``free_flow`` (``(m,)``) on the others."""
        travel = (self.length / piece_speed) @ self.matrix
        out = np.broadcast_to(np.asarray(free_flow, dtype=np.float64), travel.shape).copy()
        out[..., self.covered] = self.edge_length[self.covered] / travel[..., self.covered]
        return out

    def edge_density(self, piece_density: np.ndarray) -> np.ndarray:
        """``(..., m)`` length-weighted mean of ``(..., P)`` piece densities (0 on uncovered edges)."""
        weighted = (piece_density * self.length) @ self.matrix
        out = np.zeros(weighted.shape)
        out[..., self.covered] = weighted[..., self.covered] / self.edge_length[self.covered]
        return out


def graph_digest(graph: RoadGraph) -> str:
    """sha256 of everything of ``graph`` that the SUMO network depends on."""
    h = hashlib.sha256(f"{graph.city}|{graph.crs}".encode())
    for name in ("x", "y", "edge_u", "edge_v", "edge_class", "edge_lanes", "edge_speed",
                 "reverse_edge", "geom_offsets", "geom_x", "geom_y"):
        h.update(np.ascontiguousarray(getattr(graph, name)).tobytes())
    return h.hexdigest()


def write_osm_xml(graph: RoadGraph, path: Path) -> None:
    """Write ``graph``'s roads as OSM XML for netconvert.

    Node ``i`` of the graph is OSM node ``i``; polyline vertices get ids from ``n_nodes`` on.
    Each road is one way whose id is the graph edge of its direction (the lower id of a
    two-way pair); ``highway`` comes from the road class (highway -> trunk, major -> primary,
    minor -> residential), ``lanes:forward``/``backward`` from ``edge_lanes`` and ``maxspeed``
    (km/h) from ``edge_speed``. A road without a reverse edge is ``oneway=yes``.
    """
    import pyproj  # lazy: heavy, only needed to build a network

    to_wgs = pyproj.Transformer.from_crs(graph.crs, "EPSG:4326", always_xy=True)
    lon, lat = to_wgs.transform(graph.x, graph.y)
    glon, glat = to_wgs.transform(graph.geom_x, graph.geom_y)
    rev = graph.reverse_edge
    ways = np.flatnonzero((rev < 0) | (np.arange(graph.n_edges) < rev))
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="unav_core.traffic">']
    lines += [f'<node id="{i}" lat="{lat[i]:.8f}" lon="{lon[i]:.8f}"/>' for i in range(graph.n_nodes)]
    way_lines, next_id = [], graph.n_nodes
    for e in ways:
        a, b = graph.geom_offsets[e], graph.geom_offsets[e + 1]
        refs = [int(graph.edge_u[e])]
        for k in range(a + 1, b - 1):  # interior polyline vertices: geometry-only nodes
            lines.append(f'<node id="{next_id}" lat="{glat[k]:.8f}" lon="{glon[k]:.8f}"/>')
            refs.append(next_id)
            next_id += 1
        refs.append(int(graph.edge_v[e]))
        lanes = int(graph.edge_lanes[e])
        tags = {"highway": _CLASS_TO_OSM_HIGHWAY[ROAD_CLASSES[graph.edge_class[e]]],
                "maxspeed": f"{graph.edge_speed[e] * 3.6:.0f}"}
        if rev[e] >= 0:
            tags.update({"oneway": "no", "lanes": str(2 * lanes), "lanes:forward": str(lanes),
                         "lanes:backward": str(int(graph.edge_lanes[rev[e]]))})
        else:
            tags.update({"oneway": "yes", "lanes": str(lanes)})
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        tag_xml = "".join(f"<tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags.items())
        way_lines.append(f'<way id="{e}">{nds}{tag_xml}</way>')
    lines += way_lines
    lines.append("</osm>")
    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def run_netconvert(osm_file: Path, net_file: Path, *, city: str,
                   config: TrafficConfig = DEFAULT_TRAFFIC_CONFIG) -> None:
    """Run netconvert on ``osm_file``, writing ``net_file`` atomically.

    Raises
    ------
    SumoError
        If netconvert is missing or fails (the message carries netconvert's own error).
    """
    exe = sumo_tool("netconvert", city=city)
    with atomic_path(Path(net_file)) as tmp:
        run_tool([exe, "--osm-files", osm_file, "-o", tmp, *config.netconvert_options()],
                  city=city, what=f"netconvert on {osm_file}")


def sumo_network(graph: RoadGraph, *, config: TrafficConfig = DEFAULT_TRAFFIC_CONFIG) -> SumoNetwork:
    """Return the SUMO network of ``graph`` (built with netconvert on first use, then cached).

    Raises
    ------
    SumoError
        If netconvert is missing or fails, or no SUMO edge maps back onto the graph.
    """
    key = config_key(graph_digest(graph), config.netconvert_options(), sumo_version(), TRAFFIC_VERSION)
    folder = cache_dir("sumo", f"{graph.city}-{key}")
    net_file, mapping_file = folder / "net.xml", folder / "mapping.json"
    if not mapping_file.exists():
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(dir=folder) as tmp:  # private: builders may race
            osm_file = Path(tmp) / "roads.osm"
            write_osm_xml(graph, osm_file)
            run_netconvert(osm_file, net_file, city=graph.city, config=config)
        mapping = _map_network(graph, net_file)
        mapping["build_seconds"] = time.perf_counter() - t0
        atomic_write_text(mapping_file, json.dumps(mapping))
    mapping = json.loads(mapping_file.read_text(encoding="utf-8"))
    return SumoNetwork(city=graph.city, key=key, net_file=net_file, **mapping)


def _map_network(graph: RoadGraph, net_file: Path) -> dict:
    """Read ``net_file``'s normal edges and map them onto graph edges (see :func:`write_osm_xml`)."""
    pieces: dict[int, list[tuple[str, str, str]]] = {}
    sumo_to_graph, sumo_length = {}, {}
    lane_m, n_edges, n_junctions, n_tls = 0.0, 0, 0, 0
    for _, el in ET.iterparse(net_file):
        if el.tag == "edge" and el.get("function") is None:
            sid = el.get("id")
            lanes = el.findall("lane")
            length = float(lanes[0].get("length"))
            lane_m += length * len(lanes)
            n_edges += 1
            e = _graph_edge_of(sid, graph)
            if e is not None:
                pieces.setdefault(e, []).append((sid, el.get("from"), el.get("to")))
                sumo_to_graph[sid] = e
                sumo_length[sid] = length
        elif el.tag == "junction" and el.get("type") != "internal":
            n_junctions += 1
        elif el.tag == "tlLogic":
            n_tls += 1
        if el.tag in ("edge", "junction", "tlLogic", "connection"):
            el.clear()
    if not sumo_to_graph:
        raise SumoError(f"{graph.city}: no SUMO edge of {net_file} maps back to a graph edge; "
                        "the network was not built from write_osm_xml output")
    graph_to_sumo = [_driving_order(pieces.get(e, [])) for e in range(graph.n_edges)]
    covered = np.array([bool(p) for p in graph_to_sumo])
    length = graph.edge_length
    return {"graph_to_sumo": graph_to_sumo, "sumo_to_graph": sumo_to_graph, "sumo_length": sumo_length,
            "coverage_count": float(covered.mean()),
            "coverage_length": float(length[covered].sum() / length.sum()),
            "n_sumo_edges": n_edges, "n_junctions": n_junctions, "n_tls": n_tls, "lane_km": lane_m / 1000.0}


def _graph_edge_of(sumo_id: str, graph: RoadGraph) -> int | None:
    """Graph edge of SUMO edge ``w``, ``w#k`` (way direction) or ``-w``, ``-w#k`` (reverse)."""
    reverse = sumo_id.startswith("-")
    way = sumo_id.lstrip("-").split("#", 1)[0]
    if not way.isdigit() or int(way) >= graph.n_edges:
        return None
    e = int(way)
    if reverse:
        e = int(graph.reverse_edge[e])
    return e if e >= 0 else None


def _driving_order(pieces: list[tuple[str, str, str]]) -> list[str]:
    """Order ``(id, from, to)`` pieces of one graph edge along the driving direction."""
    if len(pieces) <= 1:
        return [p[0] for p in pieces]
    by_from = {p[1]: p for p in pieces}
    heads = {p[2] for p in pieces}
    starts = [p for p in pieces if p[1] not in heads]
    if len(starts) != 1:  # not a simple chain (pieces lost to junction joining): keep id order
        return sorted(p[0] for p in pieces)
    chain, cur = [], starts[0]
    while cur is not None and len(chain) < len(pieces):
        chain.append(cur[0])
        cur = by_from.get(cur[2])
    return chain
