"""The live observation in SUMO equals the env's, events included, and actions become the vehicle's route."""

from __future__ import annotations

import functools

import numpy as np
from sumo_helpers import (
    GEOMETRY,
    NO_MISS,
    F,
    Recorder,
    env_obs,
    records,
    world_of,
)

from unav_core.agents.astar import GraphSearch
from unav_core.sumo_eval import evaluate_closed_loop
from unav_core.traffic import sumo_network
from unav_core.traffic.events import EventTimeline


def test_live_observation_matches_the_env_and_actions_become_the_route(sumo_crop, tmp_path):
    """Events on the start node's out-roads: obstacle and closure seen live as in the env; every
    chosen road's SUMO edges end the vehicle's route at the next decision."""
    graph, traffic, tasks = sumo_crop
    net = sumo_network(graph)
    covered = net.covered
    long_enough = np.array([bool(p) and all(net.sumo_length[s] > 20 for s in p) for p in net.graph_to_sumo])
    task = next(int(i) for i in tasks.indices(split="eval")
                if (graph.out_edges[tasks.start[i]] >= 0).sum() >= 3
                and long_enough[graph.out_edges[tasks.start[i]][graph.out_edges[tasks.start[i]] >= 0]].all())
    slots = graph.out_edges[tasks.start[task]]
    _, path = GraphSearch(graph).shortest_path(int(tasks.start[task]), int(tasks.goal[task]), graph.free_flow_time())
    others = [j for j in range(int((slots >= 0).sum())) if slots[j] != path[0]]  # roads A* does not take
    e_obst, e_closed = int(slots[others[0]]), int(slots[others[1]])
    T, m = traffic.n_intervals, graph.n_edges
    obstacle, closed = np.zeros((1, T, m), np.int8), np.zeros((1, T, m), bool)
    obstacle[:, :, e_obst] = 1  # a stopped vehicle
    closed[:, :, e_closed] = True
    world = world_of(sumo_crop, EventTimeline(traffic.interval_s, obstacle, closed, np.zeros(5)))
    env_first = env_obs(world, task, NO_MISS)
    df = evaluate_closed_loop(world, functools.partial(Recorder, out=str(tmp_path)), [task], seed=0,
                              env_config=NO_MISS)
    recs = records(tmp_path, task)
    live = {k: np.array(v, dtype=np.float32) for k, v in recs[0]["obs"].items()}
    for k in ("roads", "ego", "goal", "action_mask"):
        assert live[k].shape == env_first[k].shape
    for f in GEOMETRY:
        np.testing.assert_allclose(live["roads"][:, F[f]], env_first["roads"][:, F[f]], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(live["goal"], env_first["goal"])
    np.testing.assert_array_equal(live["ego"], env_first["ego"])  # start: no speed, heading, steps, wait
    np.testing.assert_array_equal(live["action_mask"], env_first["action_mask"])
    cong = live["roads"][:, F["congestion"]]
    valid = live["roads"][:, F["valid"]] > 0
    assert np.all((cong >= 0) & (cong <= 1)) and np.all(cong[valid] > 0)
    for f in ("obstacle_seen", "closure_seen"):
        np.testing.assert_array_equal(live["roads"][:, F[f]], env_first["roads"][:, F[f]])
    assert live["roads"][others[0], F["obstacle_seen"]] == 1 and live["roads"][others[1], F["closure_seen"]] == 1
    assert live["action_mask"][others[1]] == 0
    # every decision's road: its SUMO edges end the route SUMO reports at the next decision
    moves = [r for r in recs if r["edge"] >= 0]
    assert len(moves) >= 3
    checked = 0
    for prev, nxt in zip(recs, recs[1:]):
        pieces = net.graph_to_sumo[prev["edge"]] if prev["edge"] >= 0 else []
        if pieces and nxt["route"]:
            assert nxt["route"][-len(pieces):] == pieces
            checked += 1
    assert checked >= 2
    entered = df["graph_edges"][0]  # the roads driven are the roads chosen (up to where the episode ended)
    assert len(entered) >= 3 and entered == [r["edge"] for r in moves][:len(entered)]
    assert covered[e_obst] and covered[e_closed]
