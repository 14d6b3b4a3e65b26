"""What one closed-loop SUMO run shares with its egos, and what it tells them every step.

:class:`World` holds what every ego of a run shares (the libsumo module, the graph, the live
network, the events, the observation builder, the configs); :class:`Task` is one episode to
drive; :class:`StepEvents` is what SUMO reported in one simulation step, read once for all egos;
:class:`Outcome` is how an episode ended; a :data:`PolicyFactory` builds each episode's policy.
The ego itself is :class:`unav_core.sumo_eval.ego.Ego`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..env import EnvConfig, RewardConfig
from ..env.observation import ObservationBuilder
from ..maps.graph import RoadGraph
from ..tasks.tasksets import GoalPool
from .config import ClosedLoopConfig
from .live import EventRealiser, LiveNetwork

PolicyFactory = Callable[[RoadGraph], Any]
"""Builds a fresh policy for one episode from the graph (called in the SUMO child process)."""

EGO_TYPE = "unav_ego"
"""SUMO vehicle type of the egos (a copy of SUMO's default type)."""


@dataclass
class World:
    """What every ego of one SUMO run shares."""

    ts: Any
    graph: RoadGraph
    live: LiveNetwork
    events: EventRealiser
    builder: ObservationBuilder
    goals: GoalPool
    env: EnvConfig
    reward: RewardConfig
    config: ClosedLoopConfig
    interval_s: float
    t_offset_s: float
    n_levels: int
    seed: int


@dataclass
class Task:
    """One closed-loop episode to run (a row of the task set, times on the SUMO clock)."""

    index: int
    start: int
    goal: int
    goal_row: int
    hops: int
    limit: int
    level: int
    scenario: int
    shortest_m: float
    start_s: float
    closure_steps: tuple[int, ...] = ()
    realisation: int = 0
    policy: str = ""


@dataclass
class StepEvents:
    """What SUMO reported in one simulation step (read once for all egos)."""

    pending: set[str]  # added, waiting for SUMO to insert them (read only while an ego waits)
    departed: set[str]
    arrived: set[str]
    teleported: set[str]
    collided: dict[str, str]  # vehicle id -> "<type of the other vehicle> (<SUMO collision type>)"
    newly_closed: set[int]
    egos: int = 1  # ego episodes under way


@dataclass
class Outcome:
    success: bool = False
    collision: bool = False
    truncated: bool = False
    failed: bool = False
    reason: str = ""
