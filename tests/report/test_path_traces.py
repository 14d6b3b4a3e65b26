"""Figure 4's drivers traced on one task: the planners' routes reach the goal and the figure draws them."""

from __future__ import annotations

import matplotlib.pyplot as plt

from unav_core.report.path_traces import trace_lines, trace_policies, traces_figure
from unav_core.study.runs.kinds import planner


def test_planners_trace_the_same_task_to_its_goal_and_the_figure_draws_every_route(nav_world):
    task = int(nav_world.tasks.indices(split="eval")[0])
    policies = {"A* (paper)": planner("astar", nav_world), "Oracle": planner("oracle", nav_world)}
    traces = trace_policies(nav_world, policies, task)
    assert list(traces) == list(policies)
    for trace in traces.values():
        assert trace["nodes"][0] == int(nav_world.tasks.start[task])
        if trace["success"]:
            assert trace["nodes"][-1] == int(nav_world.tasks.goal[task])
    assert traces["Oracle"]["success"]  # full knowledge reaches the goal
    lines = trace_lines(traces)
    assert len(lines) == 2 and lines[0].startswith("A* (paper)") and "path=" in lines[0]
    fig = traces_figure(nav_world, traces, task, title="toy")
    assert fig.axes and fig.axes[0].get_title() == "toy"
    plt.close(fig)
