"""SUMO traffic per city: network (netconvert), demand, libsumo run, per-edge time series.

Pipeline, one direction, every step cached by the content of its inputs:

1. :mod:`~unav_core.traffic.network`: :func:`sumo_network` writes the graph's roads to OSM XML,
   runs ``netconvert`` and maps every SUMO edge back to its graph edge.
2. :mod:`~unav_core.traffic.demand`: :func:`write_demand` draws trips per lane-km with
   ``randomTrips.py`` (``--insertion-density``, see :class:`TrafficConfig`) and routes them with
   ``duarouter``; unroutable trips are dropped.
3. :mod:`~unav_core.traffic.simulation`: ``libsumo`` runs warm-up plus recorded seconds (a
   :class:`~unav_core.traffic.simulation.SimulationJob`) in a fresh Python process per run
   (:func:`~unav_core.traffic.isolation.run_isolated`: libsumo allows one instance per process)
   with an ``edgeData`` output per :attr:`TrafficConfig.interval_s`.
4. :mod:`~unav_core.traffic.series`: :func:`load_traffic` aggregates the recording onto graph
   edges and caches it as an ``.npz`` :class:`TrafficSeries` (several cities in parallel:
   :func:`load_traffic_many`); :mod:`~unav_core.traffic.metrics` summarises a series.

:mod:`~unav_core.traffic.tools` finds the SUMO installation; :mod:`~unav_core.traffic.events`
samples obstacles and closures on top of a series.
"""

from .config import LEVELS, TRAFFIC_VERSION, TrafficConfig
from .demand import write_demand
from .metrics import network_speed, speed_ratio, traffic_summary, travel_time_index
from .network import EdgePieces, SumoNetwork, graph_digest, run_netconvert, sumo_network, write_osm_xml
from .series import TrafficSeries, load_traffic, load_traffic_many
from .tools import SumoError, libsumo_env, sumo_home, sumo_tool, sumo_version, tool_env

__all__ = ["LEVELS", "TRAFFIC_VERSION", "EdgePieces", "SumoError", "SumoNetwork", "TrafficConfig",
           "TrafficSeries", "graph_digest", "libsumo_env", "load_traffic", "load_traffic_many", "network_speed",
           "run_netconvert", "speed_ratio", "sumo_home", "sumo_network", "sumo_tool", "sumo_version",
           "tool_env", "traffic_summary", "travel_time_index", "write_demand", "write_osm_xml"]
