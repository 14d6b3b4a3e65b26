"""Figure 4: every route visible where routes share roads."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hand_graphs import hand_graph

from unav_core.report.figures import ROUTE_OFFSET_M, offset_polyline, path_comparison_figure


def test_offset_moves_a_polyline_sideways_by_the_distance():
    x, y = offset_polyline(np.array([0.0, 100.0, 200.0]), np.array([0.0, 0.0, 0.0]), 10.0)
    assert x.tolist() == [0.0, 100.0, 200.0] and y == pytest.approx([10.0, 10.0, 10.0])  # left of eastbound
    x, y = offset_polyline(np.array([0.0, 0.0]), np.array([0.0, 50.0]), 5.0)
    assert x == pytest.approx([-5.0, -5.0])  # left of northbound


def test_routes_on_the_same_roads_are_all_drawn_apart():
    g = hand_graph({i: (100.0 * i, 0.0) for i in range(4)} | {4: (0.0, 300.0)}, [(0, 1), (1, 2), (2, 3), (0, 4)])
    same = np.arange(4)
    fig = path_comparison_figure(g, {"A*": same, "replanning A*": same, "learned": same}, start=0, goal=3,
                                 obstacle_edges=np.array([], dtype=int), closed_edges=np.array([], dtype=int),
                                 title="hand")
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert set(lines) == {"A*", "replanning A*", "learned"}
    heights = sorted(float(np.mean(ln.get_ydata())) for ln in lines.values())
    assert np.diff(heights) == pytest.approx([ROUTE_OFFSET_M, ROUTE_OFFSET_M])  # side by side, not on top
    assert len({str(ln.get_linestyle()) for ln in lines.values()}) == 3
    widths = [ln.get_linewidth() for ln in lines.values()]
    assert widths == sorted(widths, reverse=True)  # the first drawn is the widest
    plt.close(fig)
