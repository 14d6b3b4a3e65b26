"""Dynamic events sampled from recorded traffic: transient obstacles and road closures.

(Data contract first; the sampler follows.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBSTACLE_TYPES = ("none", "stopped_vehicle", "motorcycle", "pedestrian", "road_works")
"""Obstacle type codes stored in :attr:`EventTimeline.obstacle` (0 = no obstacle)."""


@dataclass(frozen=True, eq=False)
class EventTimeline:
    """Events on every graph edge per interval, for ``R`` independent seeded realisations.

    Parameters
    ----------
    interval_s
        Length of one interval in seconds (the traffic series' interval).
    obstacle
        ``(R, T, m)`` int8 obstacle type code present on the edge (0 none).
    closed
        ``(R, T, m)`` bool: the edge is closed (unusable) in that interval.
    collision_prob
        ``(len(OBSTACLE_TYPES),)`` probability that entering an edge holding an obstacle of
        that type ends in a collision (index 0 is 0).
    """

    interval_s: float
    obstacle: np.ndarray
    closed: np.ndarray
    collision_prob: np.ndarray

    @property
    def n_realisations(self) -> int:
        return int(self.obstacle.shape[0])

    @property
    def n_intervals(self) -> int:
        return int(self.obstacle.shape[1])
