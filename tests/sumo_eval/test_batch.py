"""Batches of closed-loop episodes: policies share one SUMO run spread in time; a crashed simulation
fails only the episodes under way and a rerun reads the finished ones back."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from sumo_helpers import (
    KillsSumo,
    world_of,
)

from unav_core.agents.astar import AStarPlanner
from unav_core.sumo_eval import ClosedLoopConfig, evaluate_closed_loop


def test_policies_share_one_sumo_run_spread_in_time(sumo_crop):
    """Two policies in one call drive in the same SUMO runs (one per batch, as one policy alone);
    their copies of a task start ego_spacing_s apart, the later slot rotating from task to task."""
    world = world_of(sumo_crop)
    tasks = world.tasks.indices(split="eval")[:2]
    alone = evaluate_closed_loop(world, AStarPlanner, tasks, seed=0)
    shared = evaluate_closed_loop(world, {"a": AStarPlanner, "b": AStarPlanner}, tasks, seed=0)
    assert shared["policy"].tolist() == ["a", "a", "b", "b"] and (alone["policy"] == "").all()
    assert shared["task_index"].tolist() == tasks.tolist() * 2
    assert len(shared.attrs["batches"]) == len(alone.attrs["batches"])
    assert sum(b["episodes"] for b in shared.attrs["batches"]) == 4
    spacing = ClosedLoopConfig().ego_spacing_s
    delay = shared["start_s"].to_numpy() - np.tile(alone["start_s"].to_numpy(), 2)
    np.testing.assert_allclose(delay, [0.0, spacing, spacing, 0.0])
    assert shared["success"].all(), shared[["policy", "task_index", "reason"]]
    for name in ("a", "b"):  # A* plans on free-flow times: the same roads whenever it starts
        assert shared.loc[shared["policy"] == name, "graph_edges"].tolist() == alone["graph_edges"].tolist()
    assert (shared["ego_follow_s"] >= 0).all()
    with pytest.raises(ValueError, match="empty mapping"):
        evaluate_closed_loop(world, {}, tasks, seed=0)


def test_a_crashed_simulation_fails_only_the_episodes_under_way(sumo_crop, tmp_path):
    world = world_of(sumo_crop)
    tasks = world.tasks.indices(split="eval")[:6]
    victim = int(tasks[np.argsort(world.tasks.traffic_time_s[tasks])[1]])
    df = evaluate_closed_loop(world, functools.partial(KillsSumo, task=victim), tasks, seed=0,
                              progress_dir=tmp_path)
    assert len(df) == len(tasks)
    crashed = df[df["reason"].str.startswith("simulation crashed")]
    assert victim in crashed["task_index"].tolist()
    assert "exited with code 7" in crashed["reason"].iloc[0]
    rest = df[~df["reason"].str.startswith("simulation crashed")]
    assert len(rest) >= 1 and rest["success"].all()  # finished before, or rerun in a fresh process
    # a rerun with the same arguments reads every episode back instead of simulating again
    again = evaluate_closed_loop(world, functools.partial(KillsSumo, task=victim), tasks, seed=0,
                                 progress_dir=tmp_path)
    assert again.drop(columns=["trace_lonlat"]).equals(df.drop(columns=["trace_lonlat"]))
