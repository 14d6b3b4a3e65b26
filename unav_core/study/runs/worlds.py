"""The study of one profile: its profile resolved once, the cities that have data, their worlds.

A :class:`Study` is what the rest of :mod:`unav_core.study` passes around instead of a profile
name: the :class:`~unav_core.config.Profile`, the available cities (computed once), the
reasons of the cities without data, and every city's :class:`~unav_core.env.NavWorld` (SUMO
traffic, events, task set; :func:`unav_core.world_building.load_world`), built on first use and
kept in memory; all of it is cached on disk by content. :func:`get_study` keeps one study per
profile and process, so a grid worker resolves its profile once however many runs it does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

from ...config import Profile, get_profile
from ...env import NavWorld
from ...maps.dataset import load_study_graphs
from ...tasks.holdout import SpatialSplit, spatial_split
from ...tasks.scenario_types import SCENARIOS
from ...world_building import TODAYS_RATES, WORLD_SEED, EventRates, load_world, load_worlds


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
    _worlds: dict[tuple[str, EventRates], NavWorld] = field(default_factory=dict, repr=False)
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

    def world(self, city: str, rates: EventRates = TODAYS_RATES) -> NavWorld:
        """The world of ``city`` with its events at ``rates`` (built on first use; cached in memory
        and on disk).

        Raises
        ------
        ValueError
            If ``city`` has no road data in this study.
        """
        if city not in self.cities:
            reason = self.no_data.get(city, "not one of the profile's cities")
            raise ValueError(f"{city!r} has no world in the {self.name!r} study ({reason}); "
                             f"available: {', '.join(self.cities) or 'none'}")
        if (city, rates) not in self._worlds:
            self._worlds[city, rates] = load_world(city, profile=self.name, radius_m=self.profile.radius_m,
                                                   seed=WORLD_SEED, rates=rates)
        return self._worlds[city, rates]

    def spatial_split(self, city: str) -> SpatialSplit:
        """The spatial hold-out of ``city``'s world (:func:`~unav_core.tasks.holdout.spatial_split`,
        default area; computed on first use, cached in memory)."""
        if city not in self._splits:
            world = self.world(city)
            self._splits[city] = spatial_split(world.graph, world.tasks)
        return self._splits[city]

    def prepare(self) -> tuple[str, ...]:
        """Build (or load) every available city's world once, in this process, before grid workers
        start: workers then only read the caches instead of racing to build the same SUMO network.
        The cities' SUMO runs go side by side, the profile's ``workers`` at a time
        (:func:`~unav_core.world_building.load_worlds`)."""
        todo = [city for city in self.cities if (city, TODAYS_RATES) not in self._worlds]
        built = load_worlds(todo, radius_m=self.profile.radius_m, profile=self.name, seed=WORLD_SEED,
                            workers=self.profile.workers)
        self._worlds.update({(city, TODAYS_RATES): world for city, world in built.items()})
        return self.cities


@lru_cache(maxsize=8)
def get_study(profile: str) -> Study:
    """The study of the named profile, resolved once per process."""
    return Study.from_profile(get_profile(profile))
