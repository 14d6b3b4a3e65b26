"""The six navigation scenario types of the paper: what each one is and the conditions it runs under.

A :class:`Scenario` fixes the conditions an episode runs under (traffic level, obstacle and
closure rate multipliers of the events model, closures placed on the route by the env) and
states the measurable definition its tasks meet. Task sets store a task's scenario as its
index in :data:`SCENARIO_KEYS` (:func:`scenario_code`). How tasks meeting each definition are
drawn lives in :mod:`unav_core.tasks.scenarios`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Scenario:
    """One scenario type.

    Parameters
    ----------
    key
        Identifier used in task sets and tables.
    name
        Name as in the paper.
    definition
        The measurable definition every task of this scenario meets.
    traffic_level
        SUMO demand level the episodes run under (``"offpeak"`` or ``"peak"``).
    obstacle_rate_scale, closure_rate_scale, minor_rate_scale
        Multipliers of the events model's obstacle rates (all roads), closure rates, and
        obstacle rates on minor roads (:class:`~unav_core.traffic.events.EventsConfig`).
    route_closures
        The env closes roads on the vehicle's current shortest route during the episode.
    """

    key: str
    name: str
    definition: str
    traffic_level: str = "offpeak"
    obstacle_rate_scale: float = 1.0
    closure_rate_scale: float = 1.0
    minor_rate_scale: float = 1.0
    route_closures: bool = False

    @property
    def condition(self) -> tuple[str, float, float, float]:
        """``(traffic_level, obstacle, closure, minor-road rate scales)``: what the events need."""
        return (self.traffic_level, self.obstacle_rate_scale, self.closure_rate_scale, self.minor_rate_scale)


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("dense_intersections", "Dense intersections",
             "start and goal both in the top quartile of intersection density "
             "(intersections within 300 m)"),
    Scenario("narrow_roads", "Narrow roads",
             "at least 80% of the shortest route's length on minor roads; obstacle rates on minor "
             "roads x1.5", minor_rate_scale=1.5),
    Scenario("road_closures", "Temporary road closures",
             "roads on the vehicle's current shortest route close during the episode "
             "(placed by the env); route at least 6 roads long", route_closures=True),
    Scenario("congestion", "Dynamic traffic congestion",
             "peak-hour SUMO traffic; the start time is drawn from the peak series", traffic_level="peak"),
    Scenario("sparse_connectivity", "Sparse connectivity regions",
             "goal in the bottom quartile of local mean node degree (within 300 m) and the route "
             "crosses at least one bridge edge (cut edge of the street graph)"),
    Scenario("mixed_urban_village", "Mixed urban-village",
             "core to periphery: one end within 40% of the study radius from the centre, the "
             "other beyond 70%"),
)
"""The six scenarios, in the paper's order."""

SCENARIO_KEYS: tuple[str, ...] = tuple(s.key for s in SCENARIOS)


def get_scenario(key: str) -> Scenario:
    """Return the scenario named ``key``.

    Raises
    ------
    ValueError
        If ``key`` is not one of :data:`SCENARIO_KEYS`.
    """
    if key not in SCENARIO_KEYS:
        raise ValueError(f"unknown scenario {key!r}: expected one of {', '.join(SCENARIO_KEYS)}")
    return SCENARIOS[SCENARIO_KEYS.index(key)]


def scenario_code(key: str) -> int:
    """Index of ``key`` in :data:`SCENARIO_KEYS` (the code stored in task sets)."""
    return SCENARIO_KEYS.index(get_scenario(key).key)
