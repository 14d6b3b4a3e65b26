"""Building a city's world, and the ``IraqiUNav-v0`` gymnasium entry points that build it for you.

The stage between the env and its users (agents, the study): :func:`load_world` assembles one
city's :class:`~unav_core.env.NavWorld` from the earlier stages (road graph, SUMO traffic per
level, events per scenario, the task set; every part cached on disk by content), and
:func:`load_worlds` builds several cities' worlds with their SUMO runs side by side, and
:func:`make_env` / :func:`make_vector_env` wrap a world in the gymnasium envs. Importing this module
registers ``IraqiUNav-v0``::

    import gymnasium as gym
    import unav_core.world_building  # registers IraqiUNav-v0
    env = gym.make("IraqiUNav-v0", city="erbil", radius_m=800.0, profile="smoke")
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym

from .config import get_profile
from .env import NavEnv, NavVectorEnv, NavWorld
from .maps.graph import RoadGraph, load_city_graph
from .tasks.difficulty import DifficultyConfig, event_occupancy
from .tasks.scenario_types import SCENARIOS
from .tasks.scenarios import load_task_set
from .traffic import TrafficSeries, load_traffic, load_traffic_many
from .traffic.events import EventsConfig, EventTimeline, sample_events
from .validation import check_fields

WORLD_SEED = 0
"""Seed of every city's SUMO demand, events and task set (shared by all runs of all methods):
seeds vary the learner and the episodes, not the city."""

TRAFFIC_LEVELS = tuple(sorted({s.traffic_level for s in SCENARIOS}))
"""The SUMO demand levels a world simulates: those its scenarios drive in."""

ENV_ID = "IraqiUNav-v0"
"""The gymnasium id of the navigation env."""


@dataclass(frozen=True)
class EventRates:
    """Multipliers of every scenario's event rates: the dynamics ladder's levels (issue 21).

    The world's episodes run under events sampled at each multiplier times each scenario's own rate
    scales; its task set stays the one drawn under today's events, so every level drives the same
    tasks (run-config section ``events``).

    Parameters
    ----------
    obstacle_multiplier
        Times every scenario's ``obstacle_rate_scale`` (dynamic obstacles).
    closure_multiplier
        Times every scenario's ``closure_rate_scale`` (the events model's road closures; the
        ``road_closures`` scenario's closures on the route are placed by the env and unchanged).
    """

    obstacle_multiplier: float = 1.0
    closure_multiplier: float = 1.0

    def __post_init__(self) -> None:
        check_fields(self, non_negative=("obstacle_multiplier", "closure_multiplier"))


TODAYS_RATES = EventRates()
"""No multiplier: every scenario's events at its own rates (the study's world)."""


def load_world(city: str, *, radius_m: float | None = None, profile: str = "quick", seed: int = WORLD_SEED,
               difficulty: DifficultyConfig | None = None, rates: EventRates = TODAYS_RATES) -> NavWorld:
    """Build the world of ``city``: graph, SUMO traffic per level, events per scenario, tasks.

    Uses :func:`unav_core.traffic.load_traffic` (both levels, ``profile.sumo_seconds``),
    :func:`unav_core.traffic.events.sample_events` (per scenario, with its rate multipliers, times
    ``rates``) and :func:`unav_core.tasks.scenarios.load_task_set` (``profile.n_tasks``,
    ``profile.n_eval_tasks``; drawn under today's events whatever ``rates``); all cached on disk.
    ``radius_m`` defaults to the profile's.
    """
    prof = get_profile(profile)
    graph, _ = load_city_graph(city, radius_m=radius_m if radius_m is not None else prof.radius_m)
    traffic = {lv: load_traffic(graph, lv, sim_seconds=prof.sumo_seconds, seed=seed) for lv in TRAFFIC_LEVELS}
    today = _events(graph, traffic, TODAYS_RATES, seed)
    tasks = load_task_set(graph, n_tasks=prof.n_tasks, n_eval=prof.n_eval_tasks,
                          horizon_s=traffic["offpeak"].horizon_s, seed=seed,
                          occupancy={k: event_occupancy(ev) for k, ev in today.items()}, config=difficulty)
    events = today if rates == TODAYS_RATES else _events(graph, traffic, rates, seed)
    return NavWorld(graph, tasks, traffic=traffic, events=events)


def load_worlds(cities: Sequence[str], *, radius_m: float | None = None, profile: str = "quick",
                seed: int = WORLD_SEED, workers: int = 1) -> dict[str, NavWorld]:
    """:func:`load_world` of each of ``cities`` (today's events), their SUMO runs first, ``workers`` at a time.

    The SUMO runs (one per city and level, each in its own process) are most of a cold world's
    build; :func:`~unav_core.traffic.load_traffic_many` runs them side by side and caches them, so
    the worlds then assemble from the cache. The worlds equal those :func:`load_world` builds one
    by one. Returns ``{city: world}`` in the order of ``cities``.
    """
    prof = get_profile(profile)
    radius_m = radius_m if radius_m is not None else prof.radius_m
    graphs = [load_city_graph(city, radius_m=radius_m)[0] for city in cities]
    load_traffic_many(graphs, levels=TRAFFIC_LEVELS, sim_seconds=prof.sumo_seconds, seed=seed, workers=workers)
    return {city: load_world(city, radius_m=radius_m, profile=profile, seed=seed) for city in cities}


def _events(graph: RoadGraph, traffic: dict[str, TrafficSeries], rates: EventRates,
            seed: int) -> dict[str, EventTimeline]:
    """Each scenario's event timelines at its rate scales times ``rates`` (one sampling per
    distinct condition, shared by the scenarios that have it)."""
    by_condition: dict[tuple, EventTimeline] = {}
    for sc in SCENARIOS:
        if sc.condition not in by_condition:
            cfg = replace(EventsConfig(), obstacle_rate_scale=sc.obstacle_rate_scale * rates.obstacle_multiplier,
                          closure_rate_scale=sc.closure_rate_scale * rates.closure_multiplier,
                          minor_rate_scale=sc.minor_rate_scale)
            by_condition[sc.condition] = sample_events(graph, traffic[sc.traffic_level], config=cfg, seed=seed)
    return {sc.key: by_condition[sc.condition] for sc in SCENARIOS}


def make_env(*, world: NavWorld | None = None, city: str | None = None, radius_m: float | None = None,
             profile: str = "quick", **env_kwargs: Any) -> NavEnv:
    """``gymnasium.make("IraqiUNav-v0", ...)``: a :class:`~unav_core.env.NavEnv` on ``world``, or on
    the world :func:`load_world` builds for ``city`` (``radius_m``, ``profile``)."""
    return NavEnv(world=_world(world, city, radius_m, profile), **env_kwargs)


def make_vector_env(num_envs: int = 1, *, world: NavWorld | None = None, city: str | None = None,
                    radius_m: float | None = None, profile: str = "quick", **env_kwargs: Any) -> NavVectorEnv:
    """``gymnasium.make_vec("IraqiUNav-v0", num_envs, vectorization_mode="vector_entry_point", ...)``:
    a :class:`~unav_core.env.NavVectorEnv` on ``world`` or on ``city``'s world."""
    return NavVectorEnv(num_envs, world=_world(world, city, radius_m, profile), **env_kwargs)


def _world(world: NavWorld | None, city: str | None, radius_m: float | None, profile: str) -> NavWorld:
    if (world is None) == (city is None):
        raise TypeError("give either world= (a NavWorld) or city= (a registry city whose world is built), not both")
    return world if world is not None else load_world(city, radius_m=radius_m, profile=profile)


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="unav_core.world_building:make_env",
                 vector_entry_point="unav_core.world_building:make_vector_env")
