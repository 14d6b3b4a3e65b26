"""Summaries of a recorded series: network speed, speed ratio, travel-time index, one table row."""

from __future__ import annotations

import numpy as np

from ..maps.graph import RoadGraph
from .network import SumoNetwork
from .series import TrafficSeries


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
