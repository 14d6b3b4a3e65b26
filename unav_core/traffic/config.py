"""Knobs of the SUMO traffic pipeline (network, demand, recording) and its constants."""

from __future__ import annotations

from dataclasses import dataclass

TRAFFIC_VERSION = 2
"""Bump when the pipeline changes: it is part of every network and series cache key."""

LEVELS = ("offpeak", "peak")
"""Demand levels, lightest first."""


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
        to 30 s (peak) of simulation against ~4-20 min microscopic on a 2-core Intel Xeon.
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


DEFAULT_TRAFFIC_CONFIG = TrafficConfig()
"""The default knobs (a frozen instance, shared as the default argument of the pipeline's functions)."""
