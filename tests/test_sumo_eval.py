"""Closed-loop SUMO evaluation on a real Erbil crop: goal reached, observation parity, actions
become the vehicle's route, events realised in SUMO, faults recorded as failed episodes."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
import pytest

from unav_core.agents.astar import AStarPlanner, GraphSearch
from unav_core.env import EnvConfig, NavEnv, NavWorld, no_events
from unav_core.env.config import ROAD_FEATURES
from unav_core.events import EventTimeline
from unav_core.graph import load_city_graph
from unav_core.scenarios import load_task_set
from unav_core.sumo_eval import ClosedLoopError, evaluate_closed_loop
from unav_core.traffic import load_traffic, sumo_network

F = {name: i for i, name in enumerate(ROAD_FEATURES)}
GEOMETRY = ("rel_cos", "rel_sin", "length", "highway", "major", "minor", "next_degree", "u_turn", "valid",
            "end_goal_dist")
NO_MISS = EnvConfig(sensor_miss_rate=0.0)


# ----------------------------------------------------------------------------- policies
# They run in the SUMO child process (imported from this module there), and report what they saw
# through files.

class Recorder(AStarPlanner):
    """A* that logs every observation, its action, the chosen road and the SUMO route to ``out``."""

    def __init__(self, graph, *, out: str):
        super().__init__(graph)
        self.out = Path(out)

    def act(self, obs, env):
        import libsumo

        a = int(super().act(obs, env)[0])
        node = int(env.planner_state()["node"][0])
        vid = env.vehicle_id
        running = vid in libsumo.vehicle.getIDList()
        k = obs["action_mask"].shape[1] - 1
        rec = {"vid": vid, "node": node, "action": a, "edge": int(self.graph.out_edges[node, a]) if a < k else -1,
               "route": list(libsumo.vehicle.getRoute(vid)) if running else [],
               "obs": {k: v[0].tolist() for k, v in obs.items()}}
        with open(self.out / f"{vid}.jsonl", "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")
        return np.array([a])


class RemovesItself(AStarPlanner):
    """A* whose vehicle is taken out of SUMO (``vehicle.remove``) from its third decision on, once on the road."""

    def act(self, obs, env):
        import libsumo

        self.calls = getattr(self, "calls", 0) + 1
        if self.calls >= 3 and env.vehicle_id in libsumo.vehicle.getIDList():
            libsumo.vehicle.remove(env.vehicle_id)
        return super().act(obs, env)


class KillsSumo(AStarPlanner):
    """A* that makes the whole SUMO process die at the second decision of task ``task``."""

    def __init__(self, graph, *, task: int):
        super().__init__(graph)
        self.task, self.calls = task, 0

    def act(self, obs, env):
        self.calls += 1
        if self.calls == 2 and env.vehicle_id.endswith(f"_{self.task}"):
            os._exit(7)
        return super().act(obs, env)


class Illegal(AStarPlanner):
    """Returns a masked action (a policy bug, not a SUMO fault)."""

    def act(self, obs, env):
        return np.array([int(np.flatnonzero(obs["action_mask"][0] == 0)[0])])


def _records(folder: Path, task: int) -> list[dict]:
    (path,) = folder.glob(f"*_{task}.jsonl")
    return [json.loads(line) for line in path.read_text().splitlines()]


# ----------------------------------------------------------------------------- world
@pytest.fixture(scope="module")
def crop():
    """Erbil within 700 m of the centre, its SUMO off-peak traffic (10 min) and tasks."""
    graph, _ = load_city_graph("erbil", radius_m=700.0)
    traffic = load_traffic(graph, "offpeak", sim_seconds=600.0, seed=0)
    tasks = load_task_set(graph, n_tasks=60, n_eval=3, horizon_s=traffic.horizon_s, seed=0)
    return graph, traffic, tasks


def _world(crop, events=None) -> NavWorld:
    graph, traffic, tasks = crop
    return NavWorld(graph, tasks, traffic=traffic, events=events if events is not None else no_events(traffic))


def _env_obs(world: NavWorld, task: int, config: EnvConfig) -> dict[str, np.ndarray]:
    env = NavEnv(world=world, config=config)
    obs, _ = env.reset(seed=0, options={"task": task})
    return obs


# ----------------------------------------------------------------------------- tests
def test_astar_reaches_its_goal_in_sumo_and_the_route_is_the_graph_path(crop):
    world = _world(crop)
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


def test_live_observation_matches_the_env_and_actions_become_the_route(crop, tmp_path):
    """Events on the start node's out-roads: obstacle and closure seen live as in the env; every
    chosen road's SUMO edges end the vehicle's route at the next decision."""
    graph, traffic, tasks = crop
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
    world = _world(crop, EventTimeline(traffic.interval_s, obstacle, closed, np.zeros(5)))
    env_obs = _env_obs(world, task, NO_MISS)
    df = evaluate_closed_loop(world, functools.partial(Recorder, out=str(tmp_path)), [task], seed=0,
                              env_config=NO_MISS)
    recs = _records(tmp_path, task)
    live = {k: np.array(v, dtype=np.float32) for k, v in recs[0]["obs"].items()}
    for k in ("roads", "ego", "goal", "action_mask"):
        assert live[k].shape == env_obs[k].shape
    for f in GEOMETRY:
        np.testing.assert_allclose(live["roads"][:, F[f]], env_obs["roads"][:, F[f]], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(live["goal"], env_obs["goal"])
    np.testing.assert_array_equal(live["ego"], env_obs["ego"])  # start: no speed, heading, steps, wait
    np.testing.assert_array_equal(live["action_mask"], env_obs["action_mask"])
    cong = live["roads"][:, F["congestion"]]
    valid = live["roads"][:, F["valid"]] > 0
    assert np.all((cong >= 0) & (cong <= 1)) and np.all(cong[valid] > 0)
    for f in ("obstacle_seen", "closure_seen"):
        np.testing.assert_array_equal(live["roads"][:, F[f]], env_obs["roads"][:, F[f]])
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


def test_a_removed_ego_is_a_failed_episode_and_the_others_are_kept(crop, tmp_path):
    world = _world(crop)
    tasks = world.tasks.indices(split="eval")[:2]
    df = evaluate_closed_loop(world, RemovesItself, tasks, seed=0, progress_dir=tmp_path)
    assert df["failed"].all() and (df["reason"] == "ego removed").all()
    assert not df["success"].any()
    assert (df["steps"] >= 2).all()
    logged = [json.loads(x) for f in tmp_path.glob("batch-*.jsonl") for x in f.read_text().splitlines()]
    assert sorted(r["task_index"] for r in logged if r["kind"] == "episode") == sorted(tasks.tolist())


def test_a_crashed_simulation_fails_only_the_episodes_under_way(crop, tmp_path):
    world = _world(crop)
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


def test_bad_input_is_rejected_with_a_clear_error(crop):
    world = _world(crop)
    with pytest.raises(ValueError, match="distinct indices"):
        evaluate_closed_loop(world, AStarPlanner, [0, 0], seed=0)
    with pytest.raises(ValueError, match="non-empty"):
        evaluate_closed_loop(world, AStarPlanner, [], seed=0)
    with pytest.raises(TypeError, match="cannot be pickled"):
        evaluate_closed_loop(world, lambda g: AStarPlanner(g), [0], seed=0)
    with pytest.raises(ClosedLoopError, match="not allowed"):
        evaluate_closed_loop(world, Illegal, world.tasks.indices(split="eval")[:1], seed=0)
