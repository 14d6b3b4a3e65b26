"""Compiling a city's roads into a :class:`RoadGraph` of numpy arrays, cached on disk.

Compilation (osmnx): simplify, project to the local UTM zone, keep the largest strongly
connected component, collapse parallel edges to the shortest one, then sort the directed
edges by (tail node, heading) so that the out-edges of node ``u`` are the contiguous CSR
slice ``indptr[u]:indptr[u+1]`` ordered counter-clockwise from due west.

Road speed and lanes are not in the data; they are derived from the road class
(:data:`FREE_FLOW_KMH`, :data:`LANES`), values typical of Iraqi urban limits for
expressways (80 km/h), arterials (50 km/h) and local streets (30 km/h).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import networkx as nx
import numpy as np
import scipy.sparse as sp

from ..cache import atomic_path, cache_dir, config_key
from .cities import City, get_city
from .sources import ROAD_CLASSES, DataError, RoadSource, find_source, load_raw_graph

COMPILER_VERSION = 2
"""Bump when compilation changes: it is part of every graph cache key."""

FREE_FLOW_KMH = {"highway": 80.0, "major": 50.0, "minor": 30.0}
"""Free-flow speed per road class (km/h): the data has no ``maxspeed``."""

LANES = {"highway": 3, "major": 2, "minor": 1}
"""Lanes per direction per road class: the data has no ``lanes``."""


@dataclass(frozen=True, eq=False)
class RoadGraph:
    """A compiled directed road graph; all arrays are read-only numpy arrays.

    Nodes are ``0..n-1`` and edges ``0..m-1``; coordinates are metres in ``crs``.
    """

    city: str
    crs: str
    source_digest: str
    x: np.ndarray
    y: np.ndarray
    lon: np.ndarray
    lat: np.ndarray
    degree: np.ndarray
    """Number of distinct neighbouring nodes (street count)."""
    is_intersection: np.ndarray
    """``degree >= 3``."""
    edge_u: np.ndarray
    edge_v: np.ndarray
    edge_length: np.ndarray
    """Metres along the road geometry."""
    edge_class: np.ndarray
    """Index into :data:`unav_core.maps.sources.ROAD_CLASSES` (0 fastest)."""
    edge_bridge: np.ndarray
    edge_tunnel: np.ndarray
    edge_speed: np.ndarray
    """Free-flow speed, m/s."""
    edge_lanes: np.ndarray
    edge_heading: np.ndarray
    """Direction of the chord from ``u`` to ``v``, radians in ``(-pi, pi]`` (0 = east, counter-clockwise)."""
    edge_name: np.ndarray
    reverse_edge: np.ndarray
    """Id of the opposite edge ``v -> u``, or -1."""
    indptr: np.ndarray
    """CSR row pointer: out-edges of ``u`` are ``indptr[u]:indptr[u+1]``, sorted by heading."""
    out_edges: np.ndarray
    """``(n, max_out_degree)`` edge ids per node, padded with -1."""
    geom_offsets: np.ndarray
    geom_x: np.ndarray
    geom_y: np.ndarray
    """Polyline of edge ``e``: ``geom_x/y[geom_offsets[e]:geom_offsets[e+1]]``."""

    @property
    def n_nodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edge_u.shape[0])

    @property
    def max_out_degree(self) -> int:
        return int(self.out_edges.shape[1])

    def free_flow_time(self) -> np.ndarray:
        """Seconds to traverse each edge at free-flow speed."""
        return self.edge_length / self.edge_speed

    def csr(self, weight: np.ndarray | None = None) -> sp.csr_matrix:
        """Return the ``n x n`` sparse adjacency with ``weight`` (default: length) per edge."""
        w = self.edge_length if weight is None else weight
        return sp.csr_matrix((w, self.edge_v, self.indptr), shape=(self.n_nodes, self.n_nodes))

    def to_networkx(self, weight: np.ndarray | None = None) -> nx.DiGraph:
        """Return a ``networkx.DiGraph`` with ``x``, ``y`` and edge ``length`` / ``weight``."""
        w = self.edge_length if weight is None else weight
        G = nx.DiGraph(crs=self.crs)
        G.add_nodes_from((i, {"x": float(self.x[i]), "y": float(self.y[i])}) for i in range(self.n_nodes))
        G.add_edges_from(
            (int(u), int(v), {"length": float(l), "weight": float(ww), "edge": i})
            for i, (u, v, l, ww) in enumerate(zip(self.edge_u, self.edge_v, self.edge_length, w))
        )
        return G

    def save(self, path: Path) -> None:
        """Write all arrays to an ``.npz`` file (atomically)."""
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        with atomic_path(Path(path)) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: Path) -> RoadGraph:
        """Read a graph written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            kw = {}
            for f in fields(cls):
                arr = z[f.name]
                if arr.ndim == 0:
                    kw[f.name] = arr.item()
                else:
                    arr.setflags(write=False)
                    kw[f.name] = arr
        return cls(**kw)


@dataclass(frozen=True)
class CompileReport:
    """What :func:`load_city_graph` did: source, cache file, and seconds spent."""

    source: RoadSource
    cache_file: Path
    cache_hit: bool
    seconds: float


def load_city_graph(city: str | City, *, radius_m: float | None = None) -> tuple[RoadGraph, CompileReport]:
    """Return the compiled study graph of ``city`` (from cache when possible).

    Parameters
    ----------
    city
        City key or :class:`~unav_core.maps.cities.City`.
    radius_m
        Override the registry's study radius (smaller crops for quick profiles and tests).

    Raises
    ------
    NoDataError
        If the city has no road data on this machine.
    DataError
        If the data is unreadable or leaves no roads.
    """
    city = city if isinstance(city, City) else get_city(city)
    if radius_m is not None:
        if not radius_m > 0:
            raise ValueError(f"radius_m must be positive, got {radius_m!r}")
        city = replace(city, radius_m=float(radius_m))
    t0 = time.perf_counter()
    source = find_source(city)
    key = config_key(source.digest, city.lat, city.lon, city.radius_m, COMPILER_VERSION,
                     FREE_FLOW_KMH, LANES)
    target = cache_dir("graphs") / f"{city.key}-{key}.npz"
    hit = target.exists()
    if hit:
        graph = RoadGraph.load(target)
    else:
        graph = compile_graph(load_raw_graph(source), city=city.key, source_digest=source.digest)
        graph.save(target)
    return graph, CompileReport(source, target, hit, time.perf_counter() - t0)


def compile_graph(G: nx.MultiDiGraph, *, city: str, source_digest: str = "") -> RoadGraph:
    """Simplify, project and compile a raw WGS84 graph into a :class:`RoadGraph`."""
    import osmnx as ox

    G = ox.simplify_graph(G, edge_attrs_differ=["road_class"])
    for _, d in G.nodes(data=True):
        d["lon"], d["lat"] = d["x"], d["y"]
    G = ox.project_graph(G)
    G = ox.truncate.largest_component(G, strongly=True)
    if G.number_of_nodes() < 2:
        raise DataError(f"{city}: the study area has fewer than two connected road nodes")
    return graph_from_networkx(G, city=city, source_digest=source_digest)


def graph_from_networkx(G: nx.MultiDiGraph, *, city: str, source_digest: str = "") -> RoadGraph:
    """Compile a projected graph (node ``x``/``y`` in metres, edge ``length``) as it is.

    Self-loops are dropped and parallel edges collapse to the shortest. Edges need
    ``road_class`` (one of :data:`~unav_core.maps.sources.ROAD_CLASSES`); ``bridge``, ``tunnel``,
    ``name`` and ``geometry`` are optional. Tests use this to build small hand-made graphs.
    """
    crs = str(G.graph.get("crs", "EPSG:32638"))
    nodes = list(G.nodes)
    index = {n: i for i, n in enumerate(nodes)}
    best: dict[tuple[int, int], dict] = {}
    for u, v, d in G.edges(data=True):
        if u == v:
            continue
        key = (index[u], index[v])
        if key not in best or d["length"] < best[key]["length"]:
            best[key] = d
    return _arrays(G, nodes, best, city=city, crs=crs, source_digest=source_digest)


def _first(value, pick=None):
    if isinstance(value, list):
        return pick(value) if pick else value[0]
    return value


def _arrays(G, nodes, best, *, city, crs, source_digest) -> RoadGraph:
    x = np.array([G.nodes[n]["x"] for n in nodes])
    y = np.array([G.nodes[n]["y"] for n in nodes])
    lon = np.array([G.nodes[n].get("lon", np.nan) for n in nodes])
    lat = np.array([G.nodes[n].get("lat", np.nan) for n in nodes])
    pairs = np.array(list(best.keys()), dtype=np.int64)
    u, v = pairs[:, 0], pairs[:, 1]
    heading = np.arctan2(y[v] - y[u], x[v] - x[u])
    order = np.lexsort((heading, u))
    u, v, heading = u[order], v[order], heading[order]
    data = [best[(int(a), int(b))] for a, b in zip(u, v)]
    cls_idx = {c: i for i, c in enumerate(ROAD_CLASSES)}
    road_class = np.array([min(cls_idx[c] for c in np.atleast_1d(d["road_class"])) for d in data], dtype=np.int8)
    bridge = np.array([any(np.atleast_1d(d.get("bridge", False))) for d in data])
    tunnel = np.array([any(np.atleast_1d(d.get("tunnel", False))) for d in data])
    name = np.array([_first(d.get("name", ""), lambda xs: next((s for s in xs if s), "")) or "" for d in data])
    speed = np.array([FREE_FLOW_KMH[ROAD_CLASSES[c]] / 3.6 for c in road_class])
    lanes = np.array([LANES[ROAD_CLASSES[c]] for c in road_class], dtype=np.int8)
    length = np.array([float(d["length"]) for d in data])
    n, m = len(nodes), len(u)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, u + 1, 1)
    indptr = np.cumsum(indptr)
    out_deg = np.diff(indptr)
    out_edges = np.full((n, int(out_deg.max())), -1, dtype=np.int64)
    slot = np.arange(m) - indptr[u]
    out_edges[u, slot] = np.arange(m)
    pair_to_edge = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(u, v))}
    reverse = np.array([pair_to_edge.get((int(b), int(a)), -1) for a, b in zip(u, v)], dtype=np.int64)
    und = sp.coo_matrix((np.ones(m), (u, v)), shape=(n, n)).tocsr()
    und = ((und + und.T) > 0).astype(np.int8)
    degree = np.asarray(und.sum(axis=1)).ravel().astype(np.int64)
    gx, gy, offsets = [], [], [0]
    for a, b, d in zip(u, v, data):
        geom = d.get("geometry")
        if geom is not None:
            cx, cy = geom.xy
            cx, cy = np.asarray(cx), np.asarray(cy)
            if np.hypot(cx[0] - x[a], cy[0] - y[a]) > np.hypot(cx[-1] - x[a], cy[-1] - y[a]):
                cx, cy = cx[::-1], cy[::-1]
        else:
            cx, cy = np.array([x[a], x[b]]), np.array([y[a], y[b]])
        gx.append(cx)
        gy.append(cy)
        offsets.append(offsets[-1] + len(cx))
    return RoadGraph(
        city=city, crs=crs, source_digest=source_digest, x=x, y=y, lon=lon, lat=lat,
        degree=degree, is_intersection=degree >= 3, edge_u=u, edge_v=v, edge_length=length,
        edge_class=road_class, edge_bridge=bridge, edge_tunnel=tunnel, edge_speed=speed,
        edge_lanes=lanes, edge_heading=heading, edge_name=name, reverse_edge=reverse,
        indptr=indptr, out_edges=out_edges, geom_offsets=np.asarray(offsets, dtype=np.int64),
        geom_x=np.concatenate(gx), geom_y=np.concatenate(gy),
    )
