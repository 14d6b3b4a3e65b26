"""SUMO traffic per city: network (netconvert), demand, libsumo run, per-edge time series.

(Data contract first; the builder functions follow.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import RoadGraph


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
    """

    city: str
    level: str
    interval_s: float
    speed: np.ndarray
    density: np.ndarray
    count: np.ndarray
    covered: np.ndarray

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
