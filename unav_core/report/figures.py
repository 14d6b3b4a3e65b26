"""Figures: drawing road networks and saving figures atomically with the ODbL attribution.

Notebooks call these; each figure that shows OSM-derived data carries the ODbL attribution.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from ..cache import atomic_path  # noqa: E402
from ..maps.drawing import CLASS_STYLE, edge_segments, plot_network  # noqa: E402
from ..maps.graph import RoadGraph  # noqa: E402
from .provenance import provenance, record_outputs  # noqa: E402
from .tables import ODBL_ATTRIBUTION  # noqa: E402


def plot_no_data(ax: plt.Axes, name: str, reason: str, *, label: str = "no data") -> None:
    """Fill ``ax`` with a ``label`` panel ("no data": a city; "not trained": a ladder), the reason wrapped."""
    import textwrap

    ax.text(0.5, 0.5, f"{label}\n\n" + textwrap.fill(reason, 38), ha="center", va="center",
            fontsize=8, transform=ax.transAxes, color="#555555")
    ax.set_title(name)
    ax.set_xticks([])
    ax.set_yticks([])


def save_figure(fig: plt.Figure, path: Path, *, credit: bool = True, dpi: int = 130,
                profile: str | None = None) -> Path:
    """Save ``fig`` to ``path`` atomically (PNG), with the ODbL credit line when ``credit``.

    The figure's provenance (code version, ``profile``, date) is recorded in the
    ``PROVENANCE.json`` beside it (:mod:`unav_core.report.provenance`).
    """
    path = Path(path)
    if credit:  # hung below the figure's content (the tight bounding box takes it in), never over a label
        fig.text(0.99, 0.0, ODBL_ATTRIBUTION, ha="right", va="top", fontsize=7, color="#444444")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=dpi, bbox_inches="tight")
    record_outputs([path], provenance(profile))
    return path


def city_networks_figure(data: list, *, ncols: int = 3) -> plt.Figure:
    """One panel per city (:class:`~unav_core.maps.dataset.CityData`): its study network or a no-data panel."""
    nrows = -(-len(data) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 4.2 * nrows), squeeze=False)
    for ax, item in zip(axes.flat, data):
        if item.graph is None:
            plot_no_data(ax, item.city.name, item.reason)
        else:
            g = item.graph
            plot_network(ax, g, title=f"{item.city.name} ({g.n_nodes:,} nodes)")
    for ax in list(axes.flat)[len(data):]:
        ax.set_visible(False)
    handles = [plt.Line2D([], [], color=c, lw=w + 0.8) for c, w in CLASS_STYLE.values()]
    fig.legend(handles, ["expressway", "arterial", "local street"], loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def difficulty_figure(entries: list) -> plt.Figure:
    """Distribution of D and of each raw Eq. 7 term, one row per city with data.

    ``entries`` holds ``(name, TaskSet or None, reason)``; D panels mark the level thresholds;
    cities without data are named in one line below the panels.
    """
    from ..tasks.difficulty import TERM_UNITS, TERMS

    cols = ["D", *TERMS]
    shown = [(name, tasks) for name, tasks, _ in entries if tasks is not None]
    missing = [name for name, tasks, _ in entries if tasks is None]
    if not shown:
        fig, ax = plt.subplots(figsize=(6, 2))
        plot_no_data(ax, "task difficulty", "no city has road data here: " + ", ".join(missing))
        return fig
    fig, axes = plt.subplots(len(shown), len(cols), figsize=(3.0 * len(cols), 2.3 * len(shown)), squeeze=False)
    for row, (name, tasks) in zip(axes, shown):
        for ax, col in zip(row, cols):
            x = tasks.D if col == "D" else getattr(tasks, f"raw_{col}")
            ax.hist(x, bins=40, color="#34495e")
            if col == "D":
                for t in tasks.thresholds[1:-1]:
                    ax.axvline(t, color="#e67e22", lw=1)
            ax.set_title(f"{name}: {col}" if col == "D" else f"{col} ({TERM_UNITS[col]})", fontsize=9)
            ax.tick_params(labelsize=7)
    fig.tight_layout()
    if missing:  # a row of empty panels per city without data would be mostly blank canvas
        fig.text(0.01, 0.0, f"no road data here (see `unav data list`): {', '.join(missing)}", ha="left",
                 va="top", fontsize=8, color="#555555")
    return fig


def level_examples_figure(graph: RoadGraph, tasks, *, per_level: int = 3, seed: int = 0) -> plt.Figure:
    """One map per curriculum level with the shortest routes of ``per_level`` (<= 5) random
    tasks (dot: start, star: goal)."""
    from ..maps.routes import route_edges

    rng = np.random.default_rng(seed)
    K = tasks.n_levels
    fig, axes = plt.subplots(1, K, figsize=(3.4 * K, 3.6), squeeze=False)
    colors = ["#1f4e9c", "#8e44ad", "#17a589", "#2c3e50", "#d4ac0d"]
    for k, ax in enumerate(axes[0]):
        plot_network(ax, graph, title=f"level {k + 1}")
        members = np.flatnonzero(tasks.level == k)
        pick = rng.choice(members, size=min(per_level, len(members)), replace=False)
        routes = route_edges(graph, tasks.pool, tasks.start[pick], tasks.goal_index[pick])
        for i, route in enumerate(routes):
            ax.add_collection(LineCollection(edge_segments(graph, route[route >= 0]), colors=[colors[i]],
                                             linewidths=2.2, zorder=3))
            s, g = tasks.start[pick[i]], tasks.goal[pick[i]]
            ax.scatter([graph.x[s]], [graph.y[s]], s=18, color=colors[i], edgecolors="black", zorder=4)
            ax.scatter([graph.x[g]], [graph.y[g]], s=60, marker="*", color=colors[i], edgecolors="black", zorder=4)
    fig.tight_layout()
    return fig


def scenario_bars_figure(table) -> plt.Figure:
    """Figure 2: success rate per scenario type (groups) and method (bars), with 95 % CI whiskers.

    ``table`` is :func:`unav_core.report.tables.study_tables.scenario_table`'s frame.
    """
    scen = list(dict.fromkeys(table["scenario"]))
    methods = list(dict.fromkeys(table["method"]))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    for j, m in enumerate(methods):
        rows = table[table["method"] == m].set_index("scenario").reindex(scen)
        err = np.vstack([rows["success_rate_pct"] - rows["success_rate_pct_lo"],
                         rows["success_rate_pct_hi"] - rows["success_rate_pct"]])
        ax.bar(np.arange(len(scen)) + (j - (len(methods) - 1) / 2) * width, rows["success_rate_pct"], width,
               yerr=np.nan_to_num(err), capsize=2, label=rows["label"].dropna().iloc[0])
    ax.set_xticks(np.arange(len(scen)), scen, rotation=15)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.005, 1.0), frameon=False)  # outside the bars
    ax.set_title("Success rate per urban scenario (held-out tasks, available cities pooled)")
    fig.tight_layout()
    return fig


def _padded_extent(x: np.ndarray, y: np.ndarray, *, pad: float, min_aspect: float,
                   max_aspect: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y limits around the points, ``pad`` metres wider, the short side widened so that
    height / width lies in ``[min_aspect, max_aspect]`` (a thin strip of map reads badly)."""
    (x0, x1), (y0, y1) = (x.min() - pad, x.max() + pad), (y.min() - pad, y.max() + pad)
    w, h = x1 - x0, y1 - y0
    grow_h, grow_w = max(min_aspect * w - h, 0.0), max(h / max_aspect - w, 0.0)
    return (x0 - grow_w / 2, x1 + grow_w / 2), (y0 - grow_h / 2, y1 + grow_h / 2)


ROUTE_OFFSET_M = 18.0
"""Sideways distance between the routes of Figure 4 (metres on the map)."""
ROUTE_DASHES = ("-", "--", ":", "-.")
"""Dash pattern of Figure 4's first, second, ... route."""


def offset_polyline(x: np.ndarray, y: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """The polyline ``(x, y)`` moved ``distance`` metres to its left (negative: right).

    Each vertex moves along the bisector of its two segments' normals, by ``distance`` divided by
    the cosine of half the turn (a mitre, capped at 3× for hairpins), so every segment stays
    parallel to its road and polylines offset by different distances never overlap where they
    share one.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 2 or distance == 0:
        return x, y
    dx, dy = np.diff(x), np.diff(y)
    norm = np.hypot(dx, dy)
    norm[norm == 0] = 1.0
    nx_, ny_ = -dy / norm, dx / norm  # left unit normal of each segment
    vx = np.r_[nx_[0], (nx_[:-1] + nx_[1:]) / 2, nx_[-1]]
    vy = np.r_[ny_[0], (ny_[:-1] + ny_[1:]) / 2, ny_[-1]]
    length = np.hypot(vx, vy)
    length[length == 0] = 1.0
    vx, vy = vx / length, vy / length
    seg_x, seg_y = np.r_[nx_, nx_[-1]], np.r_[ny_, ny_[-1]]  # the normal of the segment leaving each vertex
    mitre = 1.0 / np.maximum(vx * seg_x + vy * seg_y, 1.0 / 3.0)
    return x + distance * mitre * vx, y + distance * mitre * vy


def path_comparison_figure(graph: RoadGraph, routes: dict[str, np.ndarray], *, start: int, goal: int,
                           obstacle_edges: np.ndarray, closed_edges: np.ndarray, title: str,
                           width_in: float = 7.5) -> plt.Figure:
    """Figure 4: routes (node sequences) of several methods on the same task, with events drawn.

    Routes that share roads would hide one another, so each is drawn beside the road by its own
    offset (:data:`ROUTE_OFFSET_M` apart, perpendicular to the road), with its own dash pattern and
    a width that shrinks from the first route to the last: every route stays visible along its
    whole length. The figure is sized to the map's extent (no blank canvas) and the legend sits
    below the map, outside it.
    """
    nodes = np.concatenate([np.asarray(r) for r in routes.values()] + [[start, goal]])
    (x0, x1), (y0, y1) = _padded_extent(graph.x[nodes], graph.y[nodes], pad=250.0, min_aspect=0.45,
                                        max_aspect=1.3)
    title_in, legend_in = 0.4, 0.6
    map_h = width_in * (y1 - y0) / (x1 - x0)
    height_in = title_in + map_h + legend_in
    fig = plt.figure(figsize=(width_in, height_in))
    ax = fig.add_axes((0.0, legend_in / height_in, 1.0, map_h / height_in))
    plot_network(ax, graph, title=title)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    k = len(routes)
    for i, (label, route) in enumerate(routes.items()):
        route = np.asarray(route)
        x, y = offset_polyline(graph.x[route], graph.y[route], (i - (k - 1) / 2) * ROUTE_OFFSET_M)
        ax.plot(x, y, lw=4.5 - 2.5 * i / max(k - 1, 1), alpha=0.85, label=label,
                linestyle=ROUTE_DASHES[i % len(ROUTE_DASHES)], solid_capstyle="butt", zorder=3 + i)
    for edges, colour, name in ((obstacle_edges, "#8e44ad", "obstacle"), (closed_edges, "black", "closure")):
        if len(edges):
            mid = [seg[len(seg) // 2] for seg in edge_segments(graph, np.asarray(edges))]
            ax.scatter(*np.array(mid).T, marker="x" if name == "closure" else "o", s=30, color=colour,
                       zorder=5, label=f"{name} (at departure)")
    ax.scatter(graph.x[start], graph.y[start], s=80, marker="s", color="black", zorder=6, label="start")
    ax.scatter(graph.x[goal], graph.y[goal], s=140, marker="*", color="black", zorder=6, label="goal")
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, legend_in / height_in),
               ncol=3, fontsize=8, frameon=False)
    return fig


def closed_loop_trajectory_figure(graph: RoadGraph, episode: dict, *, goal: int,
                                  graph_route: np.ndarray | None = None, title: str) -> plt.Figure:
    """One closed-loop SUMO episode (a row of :func:`unav_core.sumo_eval.evaluate_closed_loop`) on the
    map: the roads the policy chose (``graph_edges``), the vehicle's SUMO positions every 5 s
    (``trace_lonlat``), the ``goal`` node and, if given, the route (node sequence) the same policy
    drove on the same task in the graph env."""
    import pyproj

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    plot_network(ax, graph, title=title)
    edges = np.asarray(episode["graph_edges"], dtype=np.int64)
    xs = [graph.x[graph.edge_u[edges]], graph.x[graph.edge_v[edges]]]
    ys = [graph.y[graph.edge_u[edges]], graph.y[graph.edge_v[edges]]]
    for seg in edge_segments(graph, edges):
        ax.plot(seg[:, 0], seg[:, 1], color="tab:blue", lw=4, alpha=0.6)
    ax.plot([], [], color="tab:blue", lw=4, alpha=0.6, label="roads chosen in SUMO")
    trace = np.asarray(episode["trace_lonlat"], dtype=float).reshape(-1, 2)
    if len(trace):
        tx, ty = pyproj.Transformer.from_crs("EPSG:4326", graph.crs, always_xy=True).transform(trace[:, 0], trace[:, 1])
        ax.scatter(tx, ty, s=9, color="black", zorder=5, label="SUMO vehicle every 5 s")
        xs.append(np.asarray(tx))
        ys.append(np.asarray(ty))
    if graph_route is not None and len(graph_route):
        route = np.asarray(graph_route)
        ax.plot(graph.x[route], graph.y[route], color="tab:orange", lw=2, ls="--", label="same policy, graph env")
        xs.append(graph.x[route])
        ys.append(graph.y[route])
    start = int(graph.edge_u[edges[0]])
    ax.scatter(graph.x[start], graph.y[start], s=80, marker="s", color="tab:green", zorder=6, label="start")
    ax.scatter(graph.x[goal], graph.y[goal], s=120, marker="*", color="tab:red", zorder=6, label="goal")
    pad = 250.0
    allx, ally = np.concatenate([*xs, [graph.x[goal]]]), np.concatenate([*ys, [graph.y[goal]]])
    ax.set_xlim(allx.min() - pad, allx.max() + pad)
    ax.set_ylim(ally.min() - pad, ally.max() + pad)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def traffic_figure(graph: RoadGraph, offpeak, peak, *, title: str | None = None) -> plt.Figure:
    """Congestion map (peak-hour mean of recorded / free-flow speed per road) and the network's
    vehicle-time-weighted speed over time, off-peak against peak."""
    from ..traffic import network_speed

    fig, (ax_map, ax_t) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.15, 1]})
    ratio = peak.congestion(graph.edge_speed).mean(axis=0)
    two_way = graph.reverse_edge >= 0  # a road shows its slower direction
    ratio[two_way] = np.minimum(ratio[two_way], ratio[graph.reverse_edge[two_way]])
    lc = plot_network(ax_map, graph, edge_values=ratio, cmap="RdYlGn", vmin=0.3, vmax=1.0,
                      title=f"{title or graph.city}: peak-hour speed / free flow")
    fig.colorbar(lc, ax=ax_map, shrink=0.7, label="mean recorded / free-flow speed")
    for series, color in ((offpeak, "tab:green"), (peak, "tab:red")):
        minutes = (np.arange(series.n_intervals) + 0.5) * series.interval_s / 60.0
        ax_t.plot(minutes, network_speed(series, graph) * 3.6, color=color, label=series.level)
    ax_t.set_xlabel("simulated minute (after warm-up)")
    ax_t.set_ylabel("network speed, km/h (vehicle-time weighted)")
    ax_t.set_ylim(bottom=0)
    ax_t.grid(alpha=0.3)
    ax_t.legend()
    fig.tight_layout()
    return fig
