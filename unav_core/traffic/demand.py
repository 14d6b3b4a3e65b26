"""Background demand of one level: ``randomTrips.py`` trips per lane-km, routed by ``duarouter``."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from .config import DEFAULT_TRAFFIC_CONFIG, TrafficConfig
from .network import SumoNetwork
from .tools import SumoError, run_tool, sumo_tool


def write_demand(net: SumoNetwork, level: str, folder: Path, *, config: TrafficConfig = DEFAULT_TRAFFIC_CONFIG,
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
        run_tool([sys.executable, sumo_tool("randomTrips.py", city=net.city), "-n", net.net_file, "-o", trips,
                   "--insertion-density", f"{config.demand(level):g}", "-b", "0", "-e", f"{end:g}",
                   "--seed", str(seed), "--length", "--lanes", "--random-depart", "--no-validate",
                   "--min-distance", f"{config.min_trip_m:g}",
                   "--trip-attributes", 'departLane="best" departSpeed="max"'],
                  city=net.city, what="randomTrips.py", cwd=folder)
    except SumoError as exc:
        if "couldn't be generated" in str(exc):
            raise SumoError(f"{no_trips}\n{exc}") from None
        raise
    run_tool([sumo_tool("duarouter", city=net.city), "-n", net.net_file, "-r", trips, "-o", routes,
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
