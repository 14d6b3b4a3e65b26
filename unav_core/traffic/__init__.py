"""SUMO traffic per city: network (netconvert), demand, libsumo run, per-edge time series.

(Data contract first; the builder functions follow.)

Pipeline, one direction, every step cached by the content of its inputs:

1. :func:`sumo_network` writes the graph's roads to OSM XML (:func:`write_osm_xml`: node id =
   graph node index, one way per road with its polyline, way id = the graph edge of the way's
   direction), runs ``netconvert`` with the usual OSM import options and maps every SUMO edge
   back to its graph edge (SUMO names the two directions of way ``w`` ``w`` and ``-w``, and
   pieces of a split way ``w#k``).
2. Demand per level: ``randomTrips.py`` draws trips uniformly per lane-km
   (``--insertion-density``, vehicles per hour per lane-km, see :class:`TrafficConfig`) and
   ``duarouter`` routes them; unroutable trips are dropped.
3. ``libsumo`` runs warm-up plus recorded seconds in a fresh Python process per run (libsumo
   allows one instance per process; runs of several cities go in parallel, see
   :func:`load_traffic_many`) with an ``edgeData`` meandata output per
   :attr:`TrafficConfig.interval_s`, which is aggregated onto graph edges and stored as an
   ``.npz`` :class:`TrafficSeries` keyed by network + demand + seed + simulated seconds.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import scipy.sparse as sp

from ..cache import atomic_path, atomic_write_text, cache_dir, config_key
from ..maps.graph import RoadGraph
from ..maps.sources import _CLASS_TO_OSM_HIGHWAY, ROAD_CLASSES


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


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------

TRAFFIC_VERSION = 2
"""Bump when the pipeline changes: it is part of every network and series cache key."""

LEVELS = ("offpeak", "peak")
"""Demand levels, lightest first."""

TRAFFIC_SEED = 0
"""Seed of the one traffic dataset per city and level that a profile's runs share."""


@dataclass(frozen=True)
class TrafficConfig:
    """Knobs of the SUMO network, demand and recording.

    Parameters
    ----------
    interval_s
        Recording interval (SUMO ``edgeData`` period) in seconds. 60 s: short enough for the
        env to see congestion build and clear, long enough for stable means on busy roads.
    offpeak_veh_h_lane_km, peak_veh_h_lane_km
        Trips inserted per hour per lane-km of the SUMO network (randomTrips
        ``--insertion-density``; lane-km weights the origins and destinations too). No source
        gives Iraqi trip rates per lane-km, so the levels are calibrated on SUMO's own
        behaviour on the 5 km Baghdad core (mesoscopic, one recorded hour after the warm-up;
        vehicle-time-weighted network speed / free flow, travel-time index, network speed in
        the first -> last recorded minutes): 4 -> 0.92, 1.01, 44 -> 43 km/h (stationary);
        6 -> 0.89, 1.03; 8 -> 0.78, 1.06, 43 -> 24 km/h; 10 -> 0.42, 1.31, 43 -> 11 km/h;
        14 -> 0.28; 20 -> 0.17 (gridlock). Off-peak (4) is stationary near free flow; peak (9)
        sits at the network's capacity edge, where queues build through the hour as in a rush
        hour without ending in gridlock. ``benchmarks/bench_traffic.py`` prints the figures
        for every city.
    warmup_s
        Simulated seconds before recording starts, so the recorded hour does not begin on
        empty roads (about one mean trip duration).
    min_trip_m
        randomTrips ``--min-distance``: straight-line distance between trip ends, so trips use
        the network rather than one street.
    routing_algorithm
        duarouter ``--routing-algorithm``. ``"CH"`` (contraction hierarchies on free-flow travel
        times): measured 21 s for 3,353 trips on the 5 km Erbil network against 97-118 s for
        ``dijkstra`` / ``astar``, whose cost grows with every trip (peak hours have ~10x more).
        Routes are fastest paths at free flow (all-or-nothing assignment).
    step_length_s
        SUMO step (SUMO default 1 s).
    time_to_teleport_s
        SUMO ``--time-to-teleport`` (SUMO default 300 s): a vehicle stuck that long jumps ahead.
    min_speed_ms
        Floor on recorded speeds (m/s) so travel times stay finite on jammed edges.
    join_junctions, junction_join_dist_m
        netconvert ``--junctions.join`` and its distance (SUMO default 10 m): clusters of close
        nodes (dual carriageways crossing) become one intersection. Graph edges inside a
        cluster have no SUMO edge; they are reported as uncovered and keep free flow.
    guess_tls, tls_guess_threshold_ms, tls_type
        netconvert ``--tls.guess`` (signals where the sum of incoming lane speeds exceeds the
        threshold; SUMO default 69.44 m/s) and the signal algorithm. Off by default: the data
        has no signal locations (no ``highway=traffic_signals`` nodes, so ``--tls.guess-signals``
        places none), and SUMO's guess put signals on 78 of 1,498 junctions of the 1.5 km Erbil
        crop, where the off-peak network speed then fell to 26% of free flow (81% without),
        i.e. waiting at red lights swamped the off-peak/peak contrast.
    mesoscopic
        Run SUMO's mesoscopic model (``--mesosim`` with ``--meso-junction-control``: queues per
        edge segment, right of way at junctions) rather than the microscopic one. On by
        default, for two measured reasons. (1) The microscopic model accumulates queues at
        unsignalised junctions of these networks even at low demand, because the data has no
        one-way flags (dual carriageways become two parallel two-way roads), no signals and no
        turn lanes: on the 5 km Baghdad core at 2 veh/h/lane-km the halting vehicles rose from
        3 to 250 in 30 min and the network speed fell from 44 to 31 km/h; at 4, from 43 to
        17 km/h (no-turnarounds, larger junction joining, guessed signals, faster teleports and
        dynamic rerouting were tried; none made it stationary). The mesoscopic model at 4 stays
        at 44 km/h for the hour. (2) Cost: one recorded hour of Baghdad takes 13 s (off-peak)
        to 30 s (peak) of simulation against ~4-20 min microscopic on this 2-core machine.
    internal_links
        Microscopic model only: simulate junction-internal lanes. Off (``--no-internal-links``):
        vehicles cross a junction in one step, still yielding by its right-of-way rules.
        Measured on the 5 km Baghdad core (600 s, 6,049 vehicles): 3.1x faster (102 s -> 33 s),
        mean trip speed 11.3 vs 11.1 m/s, time loss 35 vs 41 s per trip, teleports 0.6% vs 0.1%.
    """

    interval_s: float = 60.0
    offpeak_veh_h_lane_km: float = 4.0
    peak_veh_h_lane_km: float = 9.0
    warmup_s: float = 300.0
    min_trip_m: float = 300.0
    routing_algorithm: str = "CH"
    step_length_s: float = 1.0
    time_to_teleport_s: float = 300.0
    min_speed_ms: float = 1.0
    join_junctions: bool = True
    junction_join_dist_m: float = 10.0
    guess_tls: bool = False
    tls_guess_threshold_ms: float = 69.4444
    tls_type: str = "static"
    mesoscopic: bool = True
    internal_links: bool = False

    def demand(self, level: str) -> float:
        """Trips per hour per lane-km of ``level``.

        Raises
        ------
        ValueError
            If ``level`` is not one of :data:`LEVELS`.
        """
        if level not in LEVELS:
            raise ValueError(f"unknown traffic level {level!r}: expected one of {', '.join(LEVELS)}")
        return self.offpeak_veh_h_lane_km if level == "offpeak" else self.peak_veh_h_lane_km

    def netconvert_options(self) -> list[str]:
        """netconvert options beyond input and output (the OSM import options of osmBuild.py,
        without ``--geometry.remove`` so that every way keeps its id)."""
        opts = ["--ramps.guess", "true", "--roundabouts.guess", "true",
                "--tls.guess-signals", "true", "--tls.discard-simple", "true", "--tls.join", "true",
                "--junctions.join", str(self.join_junctions).lower(),
                "--junctions.join-dist", f"{self.junction_join_dist_m:g}"]
        if self.guess_tls:
            opts += ["--tls.guess", "true", "--tls.guess.threshold", f"{self.tls_guess_threshold_ms:g}",
                     "--tls.default-type", self.tls_type]
        return opts


class SumoError(RuntimeError):
    """A SUMO tool is missing or failed; the message names the city and quotes the tool."""


# --------------------------------------------------------------------------------------------
# SUMO installation
# --------------------------------------------------------------------------------------------


def sumo_home() -> Path:
    """The SUMO installation: ``$SUMO_HOME`` if set, else the ``eclipse-sumo`` wheel's folder."""
    env = os.environ.get("SUMO_HOME")
    if env:
        return Path(env)
    import sumo

    return Path(sumo.SUMO_HOME)


def sumo_tool(name: str, *, city: str = "") -> Path:
    """Path of SUMO binary ``name`` (``netconvert``, ``duarouter``, ...) or tool script (``*.py``).

    Raises
    ------
    SumoError
        If it does not exist under :func:`sumo_home`.
    """
    home = sumo_home()
    path = home / ("tools" if name.endswith(".py") else "bin") / name
    if not path.is_file():
        raise SumoError(
            f"{city + ': ' if city else ''}SUMO {name} not found at {path}: SUMO_HOME={home} is not a "
            "SUMO installation; unset SUMO_HOME to use the eclipse-sumo wheel of the venv, or "
            "point it at a folder with bin/netconvert, bin/duarouter and tools/randomTrips.py"
        )
    return path


def sumo_version() -> str:
    """Version of the installed ``eclipse-sumo`` wheel (part of cache keys)."""
    from importlib.metadata import version

    return version("eclipse-sumo")


def _tool_env() -> dict[str, str]:
    """Environment for SUMO tools: SUMO_HOME, and pyproj's data folder (else 'Cannot find proj.db')."""
    import pyproj.datadir

    proj = pyproj.datadir.get_data_dir()  # PROJ_LIB too: the sumo binary's PROJ reads that name
    return {**os.environ, "SUMO_HOME": str(sumo_home()), "PROJ_DATA": proj, "PROJ_LIB": proj}


def _run_tool(args: list, *, city: str, what: str, cwd: Path | None = None) -> None:
    """Run a SUMO tool; on failure raise :class:`SumoError` with its own stderr."""
    try:
        proc = subprocess.run([str(a) for a in args], env=_tool_env(), cwd=cwd, capture_output=True, text=True)
    except OSError as exc:
        raise SumoError(f"{city}: {what} could not start ({exc})") from exc
    if proc.returncode != 0:
        raise SumoError(f"{city}: {what} failed (exit {proc.returncode}):\n"
                        f"{_tail(proc.stderr or proc.stdout)}")


def _tail(text: str, n: int = 3000) -> str:
    text = text.strip()
    return text if len(text) <= n else "..." + text[-n:]


# --------------------------------------------------------------------------------------------
# Network
# --------------------------------------------------------------------------------------------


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
    import pyproj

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


def run_netconvert(osm_file: Path, net_file: Path, *, city: str, config: TrafficConfig = TrafficConfig()) -> None:
    """Run netconvert on ``osm_file``, writing ``net_file`` atomically.

    Raises
    ------
    SumoError
        If netconvert is missing or fails (the message carries netconvert's own error).
    """
    exe = sumo_tool("netconvert", city=city)
    with atomic_path(Path(net_file)) as tmp:
        _run_tool([exe, "--osm-files", osm_file, "-o", tmp, *config.netconvert_options()],
                  city=city, what=f"netconvert on {osm_file}")


def sumo_network(graph: RoadGraph, *, config: TrafficConfig = TrafficConfig()) -> SumoNetwork:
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


# --------------------------------------------------------------------------------------------
# Demand
# --------------------------------------------------------------------------------------------


def write_demand(net: SumoNetwork, level: str, folder: Path, *, config: TrafficConfig = TrafficConfig(),
                 sim_seconds: float, seed: int) -> tuple[Path, int]:
    """Generate and route the trips of ``level`` into ``folder``; return the route file and its
    number of vehicles.

    Trips depart uniformly at random over ``warmup_s + sim_seconds`` at
    ``config.demand(level)`` per hour per lane-km (randomTrips ``--insertion-density``),
    origins and destinations weighted by edge length x lanes; duarouter routes them (one
    routing pass, trips it cannot route are dropped) instead of randomTrips' own validation,
    which would route every trip twice.

    Raises
    ------
    SumoError
        If randomTrips or duarouter fails, or no trip can be routed.
    """
    folder = Path(folder)
    trips, routes = folder / f"{level}.trips.xml", folder / f"{level}.rou.xml"
    end = config.warmup_s + sim_seconds
    no_trips = (f"{net.city}: no routable trips for level {level!r} ({config.demand(level):g} veh/h/lane-km "
                f"on {net.lane_km:.1f} lane-km, trips at least {config.min_trip_m:g} m apart): the network "
                "is too small or disconnected for this demand")
    try:
        _run_tool([sys.executable, sumo_tool("randomTrips.py", city=net.city), "-n", net.net_file, "-o", trips,
                   "--insertion-density", f"{config.demand(level):g}", "-b", "0", "-e", f"{end:g}",
                   "--seed", str(seed), "--length", "--lanes", "--random-depart", "--no-validate",
                   "--min-distance", f"{config.min_trip_m:g}",
                   "--trip-attributes", 'departLane="best" departSpeed="max"'],
                  city=net.city, what="randomTrips.py", cwd=folder)
    except SumoError as exc:
        if "couldn't be generated" in str(exc):
            raise SumoError(f"{no_trips}\n{exc}") from None
        raise
    _run_tool([sumo_tool("duarouter", city=net.city), "-n", net.net_file, "-r", trips, "-o", routes,
               "--ignore-errors", "--no-step-log", "--no-warnings", "--remove-loops",
               "--seed", str(seed), "--routing-algorithm", config.routing_algorithm,
               "--weight-period", f"{end + 1:g}"],
              city=net.city, what="duarouter", cwd=folder)
    n = _count_vehicles(routes)
    if n == 0:
        raise SumoError(f"{no_trips}\nduarouter routed none of the trips in {trips.name}")
    return routes, n


def _count_vehicles(routes: Path) -> int:
    if not routes.exists():
        return 0
    return sum(1 for _, el in ET.iterparse(routes) if el.tag == "vehicle")


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------


def _simulate(spec: dict) -> dict:
    """Run one SUMO simulation with libsumo (in a child process, see :func:`_run_isolated`).

    ``spec`` holds the file names and the timing; ``edgeData`` goes to ``spec["edgedata"]``.
    """
    import libsumo

    additional = Path(spec["folder"]) / "edgedata.add.xml"
    additional.write_text(
        f'<additional><edgeData id="unav" period="{spec["interval_s"]:g}" begin="{spec["warmup_s"]:g}" '
        f'end="{spec["end_s"]:g}" file={quoteattr(str(spec["edgedata"]))} excludeEmpty="true" '
        'writeAttributes="speed density entered sampledSeconds"/></additional>\n', encoding="utf-8")
    errlog = Path(spec["folder"]) / "sumo.log"
    stats_file = Path(spec["folder"]) / "stats.xml"
    args = ["sumo", "-n", spec["net_file"], "-r", spec["routes"], "-a", str(additional),
            "--begin", "0", "--end", f"{spec['end_s']:g}", "--seed", str(spec["seed"]),
            "--step-length", f"{spec['step_length_s']:g}", "--time-to-teleport", f"{spec['time_to_teleport_s']:g}",
            "--no-step-log", "true", "--no-warnings", "true", "--error-log", str(errlog),
            "--statistic-output", str(stats_file), "--duration-log.statistics", "true"]
    if spec["mesoscopic"]:
        args += ["--mesosim", "true", "--meso-junction-control", "true"]
    elif not spec["internal_links"]:
        args += ["--no-internal-links", "true"]
    t0 = time.perf_counter()
    try:
        libsumo.start(args)
        steps, vehicle_steps, t = 0, 0, 0.0
        while t < spec["end_s"] - 1e-9:
            libsumo.simulationStep()
            steps += 1
            vehicle_steps += libsumo.vehicle.getIDCount()
            t = libsumo.simulation.getTime()
        libsumo.close()
    except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError with SUMO's message
        log = errlog.read_text(encoding="utf-8", errors="replace") if errlog.exists() else ""
        raise SumoError(f"{spec['city']}: sumo failed ({type(exc).__name__}: {exc})\n{_tail(log)}") from None
    wall = time.perf_counter() - t0
    stats = _read_statistics(stats_file)
    return {**stats, "sim_wall_s": wall, "steps": steps, "vehicle_steps": vehicle_steps,
            "steps_per_s": steps / wall, "mean_running": vehicle_steps / max(steps, 1)}


def _read_statistics(path: Path) -> dict:
    root = ET.parse(path).getroot()
    veh, tele, trip = root.find("vehicles"), root.find("teleports"), root.find("vehicleTripStatistics")
    return {"loaded": int(veh.get("loaded")), "inserted": int(veh.get("inserted")),
            "running_at_end": int(veh.get("running")), "waiting_at_end": int(veh.get("waiting")),
            "teleports": int(tele.get("total")), "teleports_jam": int(tele.get("jam")),
            "trip_speed_ms": float(trip.get("speed")), "trip_duration_s": float(trip.get("duration")),
            "trip_length_m": float(trip.get("routeLength")), "trip_time_loss_s": float(trip.get("timeLoss"))}


def _run_isolated(spec: dict) -> dict:
    """Run :func:`_simulate` in a fresh Python process (libsumo allows one instance per process).

    A new interpreter (``python -m unav_core.traffic spec.json``) rather than a multiprocessing
    child: it needs no ``__main__`` guard in the caller's script, and SUMO's own stderr (fatal
    errors print there) is captured for the error message.
    """
    folder = Path(spec["folder"])
    spec_file, result_file = folder / "spec.json", folder / "result.json"
    spec_file.write_text(json.dumps({**spec, "result": str(result_file)}), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "unav_core.traffic", str(spec_file)], env=_tool_env(),
                          capture_output=True, text=True)
    if proc.returncode != 0 or not result_file.exists():
        log = folder / "sumo.log"
        text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
        raise SumoError(f"{spec['city']}: sumo run failed (exit {proc.returncode}):\n"
                        f"{_tail(proc.stderr)}\n{_tail(text)}".rstrip())
    return json.loads(result_file.read_text(encoding="utf-8"))


def _aggregate(graph: RoadGraph, net: SumoNetwork, edgedata: Path, *, n_intervals: int,
               config: TrafficConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map SUMO ``edgeData`` rows onto graph edges: ``(speed, density, count)``, each ``(T, m)``.

    A graph edge made of pieces ``i`` of length ``L_i`` gets the speed ``ΣL_i / Σ(L_i / v_i)``
    (travel time adds up), the density ``Σ k_i L_i / ΣL_i`` and the count of its first piece;
    a piece without vehicles in an interval runs at the graph edge's free-flow speed.
    """
    import pandas as pd

    m = graph.n_edges
    ids = [sid for e in range(m) for sid in net.graph_to_sumo[e]]
    piece_edge = np.array([net.sumo_to_graph[s] for s in ids], dtype=np.int64)
    piece_len = np.array([max(net.sumo_length[s], 0.1) for s in ids])
    first = np.array([net.graph_to_sumo[net.sumo_to_graph[s]][0] == s for s in ids])
    index = {s: i for i, s in enumerate(ids)}
    v_free = graph.edge_speed[piece_edge]
    T, P = n_intervals, len(ids)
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
    M = sp.csr_matrix((np.ones(P), (np.arange(P), piece_edge)), shape=(P, m))
    length = piece_len @ M
    covered = length > 0
    speed = np.broadcast_to(graph.edge_speed, (T, m)).copy()
    density = np.zeros((T, m))
    speed[:, covered] = length[covered] / ((piece_len[None, :] / v) @ M)[:, covered]
    density[:, covered] = ((k * piece_len[None, :]) @ M)[:, covered] / length[covered]
    count = entered[:, first] @ M[first]
    speed = np.clip(speed, config.min_speed_ms, graph.edge_speed[None, :])
    return speed.astype(np.float32), density.astype(np.float32), np.asarray(count, dtype=np.float32)


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------


def load_traffic(graph: RoadGraph, level: str, *, config: TrafficConfig = TrafficConfig(),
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


def profile_traffic(graph: RoadGraph, level: str, profile, *,
                    config: TrafficConfig = TrafficConfig()) -> TrafficSeries:
    """The traffic every notebook and experiment of a :class:`~unav_core.config.Profile` shares:
    ``profile.sumo_seconds`` recorded seconds, seed :data:`TRAFFIC_SEED`."""
    return load_traffic(graph, level, config=config, sim_seconds=profile.sumo_seconds, seed=TRAFFIC_SEED)


def load_traffic_many(graphs: Iterable[RoadGraph], *, levels: Iterable[str] = LEVELS,
                      config: TrafficConfig = TrafficConfig(), sim_seconds: float, seed: int,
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
        stats = _run_isolated({
            "city": graph.city, "folder": str(folder), "net_file": str(net.net_file), "routes": str(routes),
            "edgedata": str(edgedata), "interval_s": config.interval_s, "warmup_s": config.warmup_s,
            "end_s": config.warmup_s + sim_seconds, "seed": seed, "step_length_s": config.step_length_s,
            "time_to_teleport_s": config.time_to_teleport_s, "mesoscopic": config.mesoscopic,
            "internal_links": config.internal_links})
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


# --------------------------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------------------------


def network_speed(series: TrafficSeries, graph: RoadGraph) -> np.ndarray:
    """``(T,)`` vehicle-time-weighted mean speed (m/s) per interval: ``Σ k L v / Σ k L``."""
    w = series.density * graph.edge_length[None, :]
    tot = w.sum(axis=1)
    return np.where(tot > 0, (w * series.speed).sum(axis=1) / np.maximum(tot, 1e-12), np.nan)


def speed_ratio(series: TrafficSeries, graph: RoadGraph) -> float:
    """Vehicle-time-weighted recorded / free-flow speed over the whole series (1 = free flow)."""
    w = series.density * graph.edge_length[None, :]
    return float((w * series.speed).sum() / (w * graph.edge_speed[None, :]).sum())


def travel_time_index(series: TrafficSeries) -> float:
    """Mean trip duration over its free-flow duration, from SUMO's trip statistics
    (``duration / (duration - timeLoss)``; 1 = no delay)."""
    m = series.meta
    return float(m["trip_duration_s"] / max(m["trip_duration_s"] - m["trip_time_loss_s"], 1e-9))


def traffic_summary(graph: RoadGraph, net: SumoNetwork, series: TrafficSeries) -> dict:
    """One table row: network size and coverage, demand, run statistics, speed ratio of ``series``."""
    m = series.meta
    return {
        "city": graph.city, "level": series.level, "graph_edges": graph.n_edges,
        "sumo_edges": net.n_sumo_edges, "sumo_junctions": net.n_junctions, "tls": net.n_tls,
        "lane_km": net.lane_km, "coverage_count": net.coverage_count, "coverage_length": net.coverage_length,
        "veh_h_lane_km": m["demand_veh_h_lane_km"], "vehicles_routed": m["routed_vehicles"],
        "vehicles_inserted": m["inserted"], "mean_running": m["mean_running"], "teleports": m["teleports"],
        "sim_seconds": m["sim_seconds"], "speed_ratio": speed_ratio(series, graph),
        "travel_time_index": travel_time_index(series), "trip_speed_kmh": m["trip_speed_ms"] * 3.6,
        "sim_wall_s": m["sim_wall_s"], "network_build_s": net.build_seconds,
    }


if __name__ == "__main__":  # the child process of _run_isolated: python -m unav_core.traffic spec.json
    _spec = json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))
    try:
        _result = _simulate(_spec)
    except SumoError as _exc:
        print(_exc, file=sys.stderr)
        sys.exit(1)
    atomic_write_text(Path(_spec["result"]), json.dumps(_result))
