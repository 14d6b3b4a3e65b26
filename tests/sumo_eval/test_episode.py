"""One closed-loop episode: a wait holds the vehicle for one interval; a removed ego is a failed episode."""

from __future__ import annotations

import functools
import json

from sumo_helpers import (
    RemovesItself,
    Waits,
    world_of,
)

from unav_core.agents.astar import AStarPlanner
from unav_core.sumo_eval import evaluate_closed_loop


def test_wait_holds_the_vehicle_at_the_junction_for_one_interval(sumo_crop, tmp_path):
    world = world_of(sumo_crop)
    task = int(world.tasks.indices(split="eval")[0])
    plain = evaluate_closed_loop(world, AStarPlanner, [task], seed=0)
    waits = evaluate_closed_loop(world, functools.partial(Waits, out=str(tmp_path)), [task], seed=0)
    assert plain["success"][0] and waits["success"][0], waits["reason"][0]
    assert waits["waits"][0] == 2 and waits["steps"][0] == plain["steps"][0] + 2
    assert waits["graph_edges"][0] == plain["graph_edges"][0]
    (log,) = tmp_path.glob("*.json")
    seen = json.loads(log.read_text())
    assert seen["stopped"] and seen["last_wait"] == 1.0  # standing at the stop when the hold ends
    times, k = seen["times"], seen["second"]
    assert times[1] - times[0] == world.interval_s  # the wait before the start delays the departure
    assert times[k] - times[k - 1] >= world.interval_s  # one interval standing (plus driving to the stop)


def test_a_removed_ego_is_a_failed_episode_and_the_others_are_kept(sumo_crop, tmp_path):
    world = world_of(sumo_crop)
    tasks = world.tasks.indices(split="eval")[:2]
    df = evaluate_closed_loop(world, RemovesItself, tasks, seed=0, progress_dir=tmp_path)
    assert df["failed"].all() and (df["reason"] == "ego removed").all()
    assert not df["success"].any()
    assert (df["steps"] >= 2).all()
    logged = [json.loads(x) for f in tmp_path.glob("batch-*.jsonl") for x in f.read_text().splitlines()]
    assert sorted(r["task_index"] for r in logged if r["kind"] == "episode") == sorted(tasks.tolist())
