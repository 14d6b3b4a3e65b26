"""The study of one profile: its profile resolved once, the cities that have data, their worlds.

:func:`load_world` builds one city's world (SUMO traffic per level, events per scenario, the
task set); :func:`make_env` / :func:`make_vector_env` are the ``IraqiUNav-v0`` entry points. A
:class:`Study` is what the rest of :mod:`unav_core.study` passes around instead of a profile
name: the :class:`~unav_core.config.Profile`, the available cities (computed once), the
reasons of the cities without data, and every city's :class:`~unav_core.env.NavWorld` (SUMO
traffic, events, task set), built on first use and kept in memory; all of it is cached on
disk by content. :func:`get_study` keeps one study per profile and process, so a grid worker
resolves its profile once however many runs it does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

from ..config import Profile, get_profile
from ..env import NavEnv, NavVectorEnv, NavWorld
from ..maps.dataset import load_study_graphs
from ..maps.graph import load_city_graph
from ..tasks.difficulty import DifficultyConfig, event_occupancy
from ..tasks.holdout import SpatialSplit, spatial_split
from ..tasks.scenario_types import SCENARIOS
from ..tasks.scenarios import load_task_set
from ..traffic import load_traffic
from ..traffic.events import EventsConfig, EventTimeline, sample_events

WORLD_SEED = 0
"""Seed of every city's SUMO demand, events and task set (shared by all runs of all methods):
seeds vary the learner and the episodes, not the city."""


def load_world(city: str, *, radius_m: float | None = None, profile: str = "quick", seed: int = WORLD_SEED,
               difficulty: DifficultyConfig | None = None) -> NavWorld:
    """Build the world of ``city``: graph, SUMO traffic per level, events per scenario, tasks.

    Uses :func:`unav_core.traffic.load_traffic` (both levels, ``profile.sumo_seconds``),
    :func:`unav_core.traffic.events.sample_events` (per scenario, with its rate multipliers) and
    :func:`unav_core.tasks.scenarios.load_task_set` (``profile.n_tasks``, ``profile.n_eval_tasks``);
    all cached on disk. ``radius_m`` defaults to the profile's.
    """
    prof = get_profile(profile)
    graph, _ = load_city_graph(city, radius_m=radius_m if radius_m is not None else prof.radius_m)
    traffic = {lv: load_traffic(graph, lv, sim_seconds=prof.sumo_seconds, seed=seed)
               for lv in sorted({s.traffic_level for s in SCENARIOS})}
    by_condition: dict[tuple, EventTimeline] = {}
    for sc in SCENARIOS:
        if sc.condition not in by_condition:
            cfg = replace(EventsConfig(), obstacle_rate_scale=sc.obstacle_rate_scale,
                          closure_rate_scale=sc.closure_rate_scale, minor_rate_scale=sc.minor_rate_scale)
            by_condition[sc.condition] = sample_events(graph, traffic[sc.traffic_level], config=cfg, seed=seed)
    events = {sc.key: by_condition[sc.condition] for sc in SCENARIOS}
    tasks = load_task_set(graph, n_tasks=prof.n_tasks, n_eval=prof.n_eval_tasks,
                          horizon_s=traffic["offpeak"].horizon_s, seed=seed,
                          occupancy={k: event_occupancy(ev) for k, ev in events.items()}, config=difficulty)
    return NavWorld(graph, tasks, traffic=traffic, events=events)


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


@dataclass
class Study:
    """A profile's study: its cities with data and their worlds.

    Parameters
    ----------
    profile
        The resolved profile.
    cities
        Keys of the profile's cities that have road data here, in registry order.
    no_data
        City key → why it has no data (the "no data" rows of every per-city table).
    """

    profile: Profile
    cities: tuple[str, ...]
    no_data: dict[str, str]
    _worlds: dict[str, NavWorld] = field(default_factory=dict, repr=False)
    _splits: dict[str, SpatialSplit] = field(default_factory=dict, repr=False)

    @classmethod
    def from_profile(cls, profile: Profile) -> Study:
        """Resolve which of ``profile``'s cities have data (compiles or loads their graphs)."""
        data = load_study_graphs(profile.cities, radius_m=profile.radius_m)
        return cls(profile, tuple(c.city.key for c in data if c.available),
                   {c.city.key: c.reason for c in data if not c.available})

    @property
    def name(self) -> str:
        """The profile's name (what run specs carry)."""
        return self.profile.name

    @property
    def scenario_keys(self) -> tuple[str, ...]:
        """Keys of the six evaluation scenarios."""
        return tuple(s.key for s in SCENARIOS)

    def world(self, city: str) -> NavWorld:
        """The world of ``city`` (built on first use; cached in memory and on disk).

        Raises
        ------
        ValueError
            If ``city`` has no road data in this study.
        """
        if city not in self.cities:
            reason = self.no_data.get(city, "not one of the profile's cities")
            raise ValueError(f"{city!r} has no world in the {self.name!r} study ({reason}); "
                             f"available: {', '.join(self.cities) or 'none'}")
        if city not in self._worlds:
            self._worlds[city] = load_world(city, profile=self.name, radius_m=self.profile.radius_m,
                                            seed=WORLD_SEED)
        return self._worlds[city]

    def spatial_split(self, city: str) -> SpatialSplit:
        """The spatial hold-out of ``city``'s world (:func:`~unav_core.tasks.holdout.spatial_split`,
        default area; computed on first use, cached in memory)."""
        if city not in self._splits:
            world = self.world(city)
            self._splits[city] = spatial_split(world.graph, world.tasks)
        return self._splits[city]

    def prepare(self) -> tuple[str, ...]:
        """Build (or load) every available city's world once, in this process, before grid workers
        start: workers then only read the caches instead of racing to build the same SUMO network."""
        for city in self.cities:
            self.world(city)
        return self.cities


@lru_cache(maxsize=8)
def get_study(profile: str) -> Study:
    """The study of the named profile, resolved once per process."""
    return Study.from_profile(get_profile(profile))
