"""Closed-loop SUMO evaluation on a real Erbil crop: goal reached, observation parity, actions
become the vehicle's route, events realised in SUMO, faults recorded as failed episodes."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from unav_core.agents.astar import AStarPlanner, GraphSearch
from unav_core.env import EnvConfig, NavEnv, NavWorld, no_events
from unav_core.env.config import ROAD_FEATURES
from unav_core.maps.graph import load_city_graph
from unav_core.sumo_eval import ClosedLoopConfig, ClosedLoopError, evaluate_closed_loop
from unav_core.tasks.scenarios import load_task_set
from unav_core.traffic import load_traffic, sumo_network
from unav_core.traffic.events import EventTimeline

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


class Waits(AStarPlanner):
    """A* that waits at its first decision (before the vehicle is on the road) and at its first
    decision on the road from the fourth on, and logs whether SUMO holds the vehicle stopped when
    the decision after that second wait comes."""

    def __init__(self, graph, *, out: str):
        super().__init__(graph)
        self.out, self.calls, self.second = Path(out), 0, None

    def act(self, obs, env):
        import libsumo

        self.calls += 1
        wait = obs["action_mask"].shape[1] - 1
        self.times = getattr(self, "times", []) + [float(env.planner_state()["time_s"][0])]
        if self.second is not None and self.calls == self.second + 1:
            (self.out / f"{env.vehicle_id}.json").write_text(json.dumps(
                {"stopped": bool(libsumo.vehicle.isStopped(env.vehicle_id)), "last_wait": float(obs["ego"][0, 4]),
                 "times": self.times, "second": self.second}))
        if self.second is None and self.calls >= 4 and env.vehicle_id in libsumo.vehicle.getIDList():
            self.second = self.calls
        return np.array([wait]) if self.calls == 1 or self.calls == self.second else super().act(obs, env)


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


def test_policies_share_one_sumo_run_spread_in_time(crop):
    """Two policies in one call drive in the same SUMO runs (one per batch, as one policy alone);
    their copies of a task start ego_spacing_s apart, the later slot rotating from task to task."""
    world = _world(crop)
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


def test_wait_holds_the_vehicle_at_the_junction_for_one_interval(crop, tmp_path):
    world = _world(crop)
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


AS_WRITTEN_STATE = EnvConfig(local_map="ego_graph", observe_position=True)


@pytest.mark.parametrize(("env_cfg", "schedule"), [(EnvConfig(), "rollout"), (AS_WRITTEN_STATE, "episode")],
                         ids=["engineered", "as_written"])
def test_a_checkpointed_ppo_lstm_policy_drives_in_closed_loop(crop, tmp_path, env_cfg, schedule):
    """The learned-policy path: a train.py checkpoint (one short update) of a learner trained on 4
    envs, loaded into a learner of one env, copied per episode, its LSTM fed r_{t-1} by the closed
    loop; as written (local map, position, Algorithm 1's store of episodes in flight) the ego builds
    the same observation from the live simulation."""
    from unav_core.agents.ppo import PPOConfig
    from unav_core.agents.train import TrainConfig, train
    from unav_core.env import NavVectorEnv
    from unav_core.sumo_eval.compare import CheckpointPolicy

    world = _world(crop)
    cfg = PPOConfig(use_lstm=True, schedule=schedule, bptt_steps=0 if schedule == "episode" else 8)
    train(NavVectorEnv(4, world=world, config=env_cfg), cfg, config=TrainConfig(total_episodes=4), out_dir=tmp_path)
    tasks = world.tasks.indices(split="eval")[:2]
    policy = CheckpointPolicy(tmp_path / "checkpoint.pt", cfg, env_config=env_cfg, seed=0)
    df = evaluate_closed_loop(world, policy, tasks, seed=0, env_config=env_cfg)
    assert len(df) == 2 and (df["steps"] > 0).all()
    assert not df["reason"].str.startswith("simulation crashed").any()
    # an untrained policy wanders: it ends by reaching the goal, the step limit or a SUMO outcome
    limit = EnvConfig().step_limit(world.tasks.hops[tasks])
    assert ((df["steps"] <= limit) | df["success"]).all()
    assert np.isfinite(df["return"]).all()


def test_transfer_gap_table_puts_both_backends_side_by_side():
    from unav_core.sumo_eval.compare import failure_reasons_table, transfer_gap_table

    base = {"city": "erbil", "method": "astar", "collision": False, "shortest_length_m": 100.0}
    graph = [dict(base, backend="graph", success=s, path_length_m=120.0, travel_time_s=60.0) for s in (1, 1, 1, 0)]
    sumo = [dict(base, backend="sumo", success=s, path_length_m=115.0, graph_path_m=130.0, travel_time_s=90.0,
                 failed=not s, reason="" if s else "teleport", background_collision_pct=2.0, ego_follow_s=f)
            for s, f in ((1, 0.0), (0, 4.0), (0, 0.0), (0, 0.0))]
    episodes = pd.DataFrame(graph + sumo)
    row = transfer_gap_table(episodes, {("erbil", "ppo"): "no checkpoint"}).set_index("method")
    assert row.loc["astar", "success_graph_pct"] == 75.0 and row.loc["astar", "success_sumo_pct"] == 25.0
    assert row.loc["astar", "success_gap_pp"] == -50.0
    assert row.loc["astar", "n_graph"] == 4 and row.loc["astar", "n_sumo"] == 4
    # Wilson 95 % intervals, by hand: 3/4 -> [30.06, 95.44] %, 1/4 -> [4.56, 69.94] %
    assert row.loc["astar", "success_graph_low_pct"] == pytest.approx(30.06, abs=0.01)
    assert row.loc["astar", "success_graph_high_pct"] == pytest.approx(95.44, abs=0.01)
    assert row.loc["astar", "success_sumo_low_pct"] == pytest.approx(4.56, abs=0.01)
    assert row.loc["astar", "success_sumo_high_pct"] == pytest.approx(69.94, abs=0.01)
    assert row.loc["astar", "ego_follow_pct"] == 25.0
    assert row.loc["astar", "path_ratio_graph"] == pytest.approx(1.2)
    assert row.loc["astar", "path_ratio_sumo"] == pytest.approx(1.3)  # graph lengths of the roads taken
    assert row.loc["astar", "sumo_odometer_m"] == 115.0 and row.loc["astar", "sumo_failed_pct"] == 75.0
    assert row.loc["ppo", "status"] == "not trained"
    out = failure_reasons_table(episodes).set_index("outcome")["episodes"]
    assert out.to_dict() == {"success": 1, "teleport": 3}


def test_closed_loop_scope_names_the_cities_and_what_drives_there():
    from unav_core.sumo_eval.compare import closed_loop_scope

    scope = closed_loop_scope("smoke", ["erbil", "atlantis"])
    assert scope.cities == ["erbil"] and scope.no_data == {}
    assert scope.summary == ("closed loop on ['erbil'] within the study area: 1 held-out task(s) per scenario "
                             "(6 per city and method) starting within the first 300 s of traffic; all methods "
                             "share each city's SUMO runs")
