"""The study networks of all six cities and their statistics (paper Table 2).

:func:`load_study_graphs` is the single entry point every notebook uses to get the graphs:
it returns a :class:`CityData` per registered city, holding either the compiled graph or the
reason there is none, so no city is ever dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from ..cache import REPO_ROOT
from .cities import CITIES, City, get_city
from .graph import CompileReport, RoadGraph, load_city_graph
from .sources import ROAD_CLASSES, NoDataError, fetch_city, find_source


@dataclass(frozen=True)
class CityData:
    """A city's compiled study graph, or why there is none.

    Parameters
    ----------
    city
        The registered city.
    graph
        The compiled graph, or ``None``.
    reason
        Why there is no graph (empty when there is one).
    report
        How the graph was obtained (cache hit, seconds), or ``None``.
    """

    city: City
    graph: RoadGraph | None
    reason: str = ""
    report: CompileReport | None = None

    @property
    def available(self) -> bool:
        return self.graph is not None


def load_city_data(city: str | City, *, radius_m: float | None = None, fetch: bool = False) -> CityData:
    """Return :class:`CityData` for one city, trying an osmnx fetch first when ``fetch``.

    Only a missing data set becomes a "no data" record; unreadable or corrupt files raise.
    """
    city = city if isinstance(city, City) else get_city(city)
    if radius_m is not None:
        city = replace(city, radius_m=float(radius_m))
    try:
        find_source(city)
    except NoDataError as missing:
        if not fetch:
            return CityData(city, None, str(missing))
        try:
            fetch_city(city)
        except NoDataError as failed:
            return CityData(city, None, str(failed))
    graph, report = load_city_graph(city)
    return CityData(city, graph, "", report)


def load_study_graphs(cities: tuple[str, ...] | list[str] | None = None, *, radius_m: float | None = None,
                      fetch: bool = False) -> list[CityData]:
    """Return :class:`CityData` for ``cities`` (default: all six, in registry order)."""
    keys = [c.key for c in CITIES] if cities is None else [get_city(c).key for c in cities]
    return [load_city_data(k, radius_m=radius_m, fetch=fetch) for k in keys]


def network_stats(graph: RoadGraph) -> dict[str, float]:
    """Size and composition of a compiled network.

    ``edges`` counts road segments between nodes once (a two-way road is one edge, as in an
    undirected graph); ``directed_edges`` counts each driving direction. Class shares are by length.
    """
    one_way = graph.reverse_edge < 0
    undirected = int(one_way.sum() + (~one_way).sum() // 2)
    length = graph.edge_length
    per_dir = np.where(one_way, 1.0, 0.5)
    road_km = float((length * per_dir).sum() / 1000.0)
    stats = {
        "nodes": graph.n_nodes,
        "edges": undirected,
        "directed_edges": graph.n_edges,
        "road_length_km": round(road_km, 1),
        "intersections": int(graph.is_intersection.sum()),
        "dead_ends": int((graph.degree == 1).sum()),
        "mean_degree": round(float(graph.degree.mean()), 2),
        "bridges_tunnels": int(((graph.edge_bridge | graph.edge_tunnel) * per_dir).sum()),
    }
    for code, name in enumerate(ROAD_CLASSES):
        share = (length * per_dir)[graph.edge_class == code].sum() / (length * per_dir).sum()
        stats[f"share_{name}_pct"] = round(100.0 * float(share), 1)
    return stats


def dataset_table(data: list[CityData]) -> pd.DataFrame:
    """Table 2 as generated, beside the paper's node and edge counts.

    One row per city; "no data" rows keep the reason and no numbers of their own.
    """
    rows = []
    for item in data:
        row = {"city": item.city.key, "name": item.city.name, "name_ar": item.city.name_ar,
               "study_radius_m": item.city.radius_m}
        if item.graph is None:
            row.update(status="no data", reason=item.reason)
        else:
            row.update(status="ok", reason="", **network_stats(item.graph))
        rows.append(row)
    table = pd.DataFrame(rows)
    paper = pd.read_csv(REPO_ROOT / "paper_tables" / "expected" / "table2_dataset.csv")
    paper = paper[["city", "nodes", "edges"]].rename(columns={"nodes": "paper_nodes", "edges": "paper_edges"})
    table = table.merge(paper, on="city", how="left")
    if "nodes" in table:
        table["nodes_vs_paper"] = (table["nodes"] / table["paper_nodes"]).round(2)
        table["edges_vs_paper"] = (table["edges"] / table["paper_edges"]).round(2)
    return table
