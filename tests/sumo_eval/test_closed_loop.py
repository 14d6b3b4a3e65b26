"""evaluate_closed_loop on a real Erbil crop: A* reaches its goal along the graph path, deterministically;
bad input is rejected with a clear error."""

from __future__ import annotations

import numpy as np
import pytest
from sumo_helpers import (
    Illegal,
    world_of,
)

from unav_core.agents.astar import AStarPlanner
from unav_core.sumo_eval import ClosedLoopConfig, ClosedLoopError, evaluate_closed_loop


def test_astar_reaches_its_goal_in_sumo_and_the_route_is_the_graph_path(sumo_crop):
    world = world_of(sumo_crop)
    tasks = world.tasks.indices(split="eval")[:2]
    df = evaluate_closed_loop(world, AStarPlanner, tasks, seed=0)
    assert df["task_index"].tolist() == tasks.tolist()
    assert df["success"].all(), df[["task_index", "reason"]]
    assert not df["failed"].any() and not df["collision"].any()
    g = world.graph
    for row in df.itertuples():
        edges = np.array(row.graph_edges)
        assert g.edge_u[edges[0]] == world.tasks.start[row.task_index]
        assert g.edge_v[edges[-1]] == world.tasks.goal[row.task_index]
        assert np.all(g.edge_v[edges[:-1]] == g.edge_u[edges[1:]])  # a connected path
        assert row.steps == len(edges)  # no waits or turn-backs without events
        assert row.graph_path_m == pytest.approx(g.edge_length[edges].sum())
        # SUMO drove a comparable distance in a positive time at no more than free-flow speed
        assert 0.8 * row.graph_path_m < row.path_length_m < 1.2 * row.graph_path_m
        assert row.travel_time_s >= g.free_flow_time()[edges].sum() * 0.9
        assert len(row.trace_lonlat) > 0
    again = evaluate_closed_loop(world, AStarPlanner, tasks, seed=0)
    assert again.drop(columns=["trace_lonlat"]).equals(df.drop(columns=["trace_lonlat"]))  # deterministic


def test_bad_input_is_rejected_with_a_clear_error(sumo_crop):
    world = world_of(sumo_crop)
    with pytest.raises(ValueError, match="ClosedLoopConfig.step_length_s must be a finite number > 0, got 0"):
        ClosedLoopConfig(step_length_s=0)
    with pytest.raises(ValueError, match="ClosedLoopConfig.max_restarts must be a finite number >= 0, got -1"):
        ClosedLoopConfig(max_restarts=-1)
    with pytest.raises(ValueError, match="distinct indices"):
        evaluate_closed_loop(world, AStarPlanner, [0, 0], seed=0)
    with pytest.raises(ValueError, match="non-empty"):
        evaluate_closed_loop(world, AStarPlanner, [], seed=0)
    with pytest.raises(TypeError, match="cannot be pickled"):
        evaluate_closed_loop(world, lambda g: AStarPlanner(g), [0], seed=0)
    with pytest.raises(ClosedLoopError, match="not allowed"):
        evaluate_closed_loop(world, Illegal, world.tasks.indices(split="eval")[:1], seed=0)
