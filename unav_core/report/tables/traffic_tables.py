"""The tables of notebook 02: SUMO coverage and speeds, speed over time, events, the six scenarios measured.

Each builder takes the study graphs and their recorded traffic series and returns one table
over all six cities (cities without road data are "no data" rows with the reason).
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from ...env import NavWorld
from ...maps.city_rows import complete_cities
from ...maps.graph import RoadGraph
from ...tasks.scenario_types import SCENARIO_KEYS
from ...tasks.scenarios import scenario_characteristics
from ...traffic import LEVELS, TrafficConfig, TrafficSeries, network_speed, sumo_network, traffic_summary
from ...traffic.events import EventsConfig, event_shares, sample_events

Series = Mapping[tuple[str, str], TrafficSeries]
"""``(city, level) → recorded traffic``."""


def traffic_summary_table(graphs: Mapping[str, RoadGraph], series: Series, reasons: Mapping[str, str], *,
                          config: TrafficConfig) -> pd.DataFrame:
    """Per city and demand level: SUMO coverage of the graph, demand, recorded speed ratio, travel-time index."""
    rows = [traffic_summary(g, sumo_network(g, config=config), series[(key, level)])
            for key, g in graphs.items() for level in LEVELS]
    return complete_cities(pd.DataFrame(rows, columns=None if rows else ["city", "level"]), reasons,
                           per={"level": list(LEVELS)})


def speed_over_time_table(graphs: Mapping[str, RoadGraph], series: Series) -> pd.DataFrame:
    """Mean network speed (km/h) per city, level and recorded minute."""
    rows = [{"city": key, "level": level, "minute": (t + 1) * s.interval_s / 60.0, "speed_kmh": float(v) * 3.6}
            for key, g in graphs.items() for level in LEVELS
            for s in [series[(key, level)]] for t, v in enumerate(network_speed(s, g))]
    return pd.DataFrame(rows, columns=["city", "level", "minute", "speed_kmh"])


def events_table(graphs: Mapping[str, RoadGraph], series: Series, reasons: Mapping[str, str], *, seed: int,
                 config: EventsConfig | None = None) -> pd.DataFrame:
    """Shares of (realisation, minute, edge) samples holding each obstacle type or a closure, per city and level."""
    rows = [{"city": key, "level": level,
             **event_shares(sample_events(g, series[(key, level)], config=config or EventsConfig(), seed=seed))}
            for key, g in graphs.items() for level in LEVELS]
    return complete_cities(pd.DataFrame(rows, columns=None if rows else ["city", "level"]), reasons,
                           per={"level": list(LEVELS)})


def scenarios_table(worlds: Mapping[str, NavWorld], series: Series, reasons: Mapping[str, str]) -> pd.DataFrame:
    """Each scenario's tasks re-measured on their shortest routes (per city), with the recorded speed ratio."""
    frames = [scenario_characteristics(w.graph, w.tasks, traffic={lv: series[(key, lv)] for lv in LEVELS})
              .assign(city=key) for key, w in worlds.items()]
    scen = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["city", "scenario"])
    scen = scen[["city", *[c for c in scen.columns if c != "city"]]]
    return complete_cities(scen, reasons, per={"scenario": list(SCENARIO_KEYS)})
