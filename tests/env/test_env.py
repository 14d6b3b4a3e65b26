"""The navigation MDP: rewards against hand-computed values, masks, events, determinism, API."""

from __future__ import annotations

import math

import gymnasium as gym
import networkx as nx
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from unav_core.env import EnvConfig, NavEnv, NavVectorEnv, NavWorld, RewardConfig, no_events
from unav_core.env.config import ROAD_FEATURES
from unav_core.maps.graph import graph_from_networkx
from unav_core.tasks.curriculum import FixedSampler
from unav_core.tasks.scenario_types import scenario_code
from unav_core.tasks.scenarios import build_task_set
from unav_core.tasks.tasksets import GoalPool, assemble_tasks
from unav_core.traffic import TrafficSeries
from unav_core.traffic.events import OBSTACLE_TYPES, EventTimeline
from unav_core.world_building import ENV_ID

F = {name: i for i, name in enumerate(ROAD_FEATURES)}
TAU, GAMMA, STEP = 1e-3, 0.99, 0.05


def _plus_graph():
    """0 -100m- 1 -100m- 2 (east), 1 -100m- 3 (south), 3 -100m- 4 (east); all two-way minor roads."""
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for n, (x, y) in {0: (0, 0), 1: (100, 0), 2: (200, 0), 3: (100, -100), 4: (200, -100)}.items():
        G.add_node(n, x=float(x), y=float(y))
    for u, v in [(0, 1), (1, 2), (1, 3), (3, 4)]:
        G.add_edge(u, v, length=100.0, road_class="minor")
        G.add_edge(v, u, length=100.0, road_class="minor")
    return graph_from_networkx(G, city="plus")


def _edge(g, u, v) -> int:
    return int(np.flatnonzero((g.edge_u == u) & (g.edge_v == v))[0])


def _slot(g, u, v) -> int:
    return _edge(g, u, v) - int(g.indptr[u])


def _world(g, *, obstacle=None, closed=None, scenario="dense_intersections", start=0, goal=2):
    pool = GoalPool.build(g, np.array([goal]))
    m = g.n_edges
    tasks = assemble_tasks(g, pool, np.array([start]), np.array([0]), scenario=np.array([scenario_code(scenario)]),
                           traffic_time_s=np.array([0.0]), split=np.array(["train"]), occupancy=np.zeros(m),
                           bottleneck=np.zeros(m))
    ts = TrafficSeries.free_flow(g, interval_s=60.0, n_intervals=10)
    ev = no_events(ts)
    if obstacle is not None or closed is not None:
        ob = np.zeros((1, 10, m), np.int8)
        cl = np.zeros((1, 10, m), bool)
        for e, k in (obstacle or {}).items():
            ob[:, :, e] = k
        for e in closed or ():
            cl[:, :, e] = True
        prob = np.zeros(len(OBSTACLE_TYPES))
        prob[1:] = 1.0
        ev = EventTimeline(60.0, ob, cl, prob)
    return NavWorld(g, tasks, traffic=ts, events=ev)


def _env(world, *, miss=0.0, mode="potential", **cfg):
    return NavEnv(world=world, config=EnvConfig(sensor_miss_rate=miss, **cfg),
                  reward=RewardConfig(shaping_tau=TAU, gamma=GAMMA, step_cost=STEP, schedule="constant",
                                      shaping_mode=mode))


@pytest.fixture(scope="module")
def plus():
    return _plus_graph()


def test_reward_terms_match_hand_computed_values(plus):
    g = plus
    env = _env(_world(g))
    obs, info = env.reset(seed=0)
    assert obs["roads"].shape == (8, len(ROAD_FEATURES)) and info["action_mask"].sum() == 2  # one road + wait
    # 0 -> 1: Φ-shaping τ(d(s) - γ d(s')) = 1e-3 (200 - 0.99*100); first move: no turn, no stop-go
    _, r, term, trunc, _ = env.step(_slot(g, 0, 1))
    assert r == pytest.approx(TAU * (200 - GAMMA * 100) - STEP) and not term and not trunc
    # wait at 1: no shaping (d_geo unchanged), the wait cost 0.02 and a stop-go switch 0.02
    _, r, *_ = env.step(8)
    assert r == pytest.approx(-STEP - 0.02 - 0.02)
    # 1 -> 3: 90° turn (0.02 * 0.5) and moving away (d 100 -> 200), and a wait->move switch
    _, r, *_ = env.step(_slot(g, 1, 3))
    assert r == pytest.approx(TAU * (100 - GAMMA * 200) - STEP - 0.02 * 0.5 - 0.02)
    # 3 -> 1: U-turn penalty 0.1 (no turn term on top)
    obs, r, *_ = env.step(_slot(g, 3, 1))
    assert r == pytest.approx(TAU * (200 - GAMMA * 100) - STEP - 0.1)
    assert obs["roads"][_slot(g, 1, 3), F["u_turn"]] == 1 and obs["roads"][_slot(g, 1, 2), F["u_turn"]] == 0
    # 1 -> 2 is a 90° turn from heading north: goal bonus, terminal potential 0
    _, r, term, trunc, info = env.step(_slot(g, 1, 2))
    assert r == pytest.approx(10.0 + TAU * 100 - STEP - 0.02 * 0.5)
    assert term and not trunc
    ep = info["episode"]
    assert ep["success"] and not ep["collision"] and ep["steps"] == 5
    assert ep["path_length_m"] == pytest.approx(400.0) and ep["shortest_length_m"] == pytest.approx(200.0)
    # free flow on minor roads: 30 km/h -> 12 s per 100 m road, plus one 60 s wait
    assert ep["travel_time_s"] == pytest.approx(4 * 100 / (30 / 3.6) + 60.0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(8)


def test_paper_mode_shaping_is_minus_tau_d_every_step(plus):
    env = _env(_world(plus), mode="paper")
    env.reset(seed=0)
    _, r, *_ = env.step(_slot(plus, 0, 1))
    assert r == pytest.approx(-TAU * 100 - STEP)


def test_observation_features_on_hand_graph(plus):
    g = plus
    env = _env(_world(g))
    obs, _ = env.reset(seed=0)
    row = obs["roads"][_slot(g, 0, 1)]
    # the road 0->1 points straight at the goal (east): rel heading (1, 0)
    assert row[F["rel_cos"]] == pytest.approx(1.0) and row[F["rel_sin"]] == pytest.approx(0.0, abs=1e-6)
    assert row[F["length"]] == pytest.approx(0.5) and row[F["minor"]] == 1 and row[F["highway"]] == 0
    assert row[F["congestion"]] == pytest.approx(1.0) and row[F["valid"]] == 1
    assert row[F["next_degree"]] == pytest.approx(3 / 8)
    assert row[F["end_goal_dist"]] == pytest.approx(100 / 2000)
    assert obs["roads"][1:].sum() == 0  # empty slots are zero
    assert obs["goal"] == pytest.approx([200 / 2000, 0.0, 200 / 2000])
    np.testing.assert_array_equal(obs["action_mask"], [1, 0, 0, 0, 0, 0, 0, 0, 1])


def test_masked_and_out_of_range_actions_raise(plus):
    env = _env(_world(plus))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not allowed"):
        env.step(3)
    with pytest.raises(ValueError, match="not allowed"):
        env.step(9)


def test_collision_on_an_obstacle_terminates_with_penalty(plus):
    g = plus
    e12 = _edge(g, 1, 2)
    env = _env(_world(g, obstacle={e12: OBSTACLE_TYPES.index("stopped_vehicle")}))
    env.reset(seed=0)
    obs, *_ = env.step(_slot(g, 0, 1))
    assert obs["roads"][_slot(g, 1, 2), F["obstacle_seen"]] == 1
    assert env.sensed_edge_cost(0)[e12] == math.inf
    _, r, term, trunc, info = env.step(_slot(g, 1, 2))  # collision probability 1
    assert term and not trunc and info["episode"]["collision"] and not info["episode"]["success"]
    assert r == pytest.approx(-10.0 + TAU * 100 - STEP)
    assert env.true_edge_cost(0, 0.0)[e12] < math.inf and env.true_edge_cost(0, 0.0, obstacles=True)[e12] == math.inf


def test_sensed_closure_is_masked_unsensed_closure_turns_back(plus):
    g = plus
    e12 = _edge(g, 1, 2)
    env = _env(_world(g, closed=[e12]))
    env.reset(seed=0)
    obs, *_ = env.step(_slot(g, 0, 1))
    assert obs["action_mask"][_slot(g, 1, 2)] == 0 and obs["roads"][_slot(g, 1, 2), F["closure_seen"]] == 1
    with pytest.raises(ValueError):
        env.step(_slot(g, 1, 2))
    assert env.true_edge_cost(0, 0.0)[e12] == math.inf
    # a sensor that always misses: the vehicle tries the closed road and is turned back
    blind = _env(_world(g, closed=[e12]), miss=1.0, closure_turnback_s=30.0)
    blind.reset(seed=0)
    obs, *_ = blind.step(_slot(g, 0, 1))
    assert obs["action_mask"][_slot(g, 1, 2)] == 1 and obs["roads"][_slot(g, 1, 2), F["closure_seen"]] == 0
    t_before = blind.planner_state()["time_s"][0]
    obs, _, term, _, _ = blind.step(_slot(g, 1, 2))
    assert not term and blind.planner_state()["node"][0] == 1
    assert blind.planner_state()["time_s"][0] == pytest.approx(t_before + 30.0)
    assert obs["action_mask"][_slot(g, 1, 2)] == 0 and obs["roads"][_slot(g, 1, 2), F["closure_seen"]] == 1


def test_step_limit_truncates_not_terminates(plus):
    env = _env(_world(plus), min_step_limit=3, step_limit_factor=1.0)
    env.reset(seed=0)
    for k in range(3):
        _, _, term, trunc, info = env.step(8)
        assert not term and trunc == (k == 2)
    assert info["episode"]["truncated"] and not info["episode"]["success"]


def test_route_closure_scenario_closes_the_shortest_route_ahead():
    G = nx.MultiDiGraph(crs="EPSG:32638")
    for i in range(8):
        G.add_node(i, x=100.0 * i, y=0.0)
    for i in range(7):
        G.add_edge(i, i + 1, length=100.0, road_class="minor")
        G.add_edge(i + 1, i, length=100.0, road_class="minor")
    g = graph_from_networkx(G, city="line")
    env = _env(_world(g, scenario="road_closures", start=0, goal=7), route_closure_at=(0.3,),
               route_closure_ahead=2, route_closure_s=600.0)
    env.reset(seed=0)
    for i in range(3):  # ceil(0.3 * 7 hops) = 3 steps: the vehicle is at node 3
        env.step(_slot(g, i, i + 1))
    cost = env.true_edge_cost(0, env.planner_state()["time_s"][0])
    assert np.isinf(cost).sum() == 1 and cost[_edge(g, 5, 6)] == math.inf  # the road two roads ahead
    assert env.true_edge_cost(0, env.planner_state()["time_s"][0] + 601.0)[_edge(g, 5, 6)] < math.inf


@pytest.fixture(scope="module")
def crop_world(erbil_crop):
    tasks = build_task_set(erbil_crop, n_tasks=600, n_eval=20, horizon_s=600.0, seed=0)
    ts = TrafficSeries.free_flow(erbil_crop, n_intervals=10)
    return NavWorld(erbil_crop, tasks, traffic=ts, events=no_events(ts, realisations=2))


def _rollout(world, seed, steps=150):
    env = NavVectorEnv(8, world=world)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        a = (rng.random(info["action_mask"].shape) * info["action_mask"]).argmax(axis=1)
        obs, r, term, trunc, info = env.step(a)
        out.append((obs["roads"].copy(), r, term, trunc))
    return out


def test_same_seed_same_trajectory(crop_world):
    a, b, c = _rollout(crop_world, 3), _rollout(crop_world, 3), _rollout(crop_world, 4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
        np.testing.assert_array_equal(x[2], y[2])
    assert any(not np.array_equal(x[1], y[1]) for x, y in zip(a, c))


def test_vector_env_autoreset_and_episode_info(crop_world):
    tasks = crop_world.tasks
    idx = tasks.indices(split="eval")[:12]
    env = NavVectorEnv(4, world=crop_world, sampler=FixedSampler(idx))
    obs, info = env.reset(seed=0)
    assert obs["roads"].shape == (4, 8, len(ROAD_FEATURES)) and info["action_mask"].shape == (4, 9)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(400):
        a = (rng.random(info["action_mask"].shape) * info["action_mask"]).argmax(axis=1)
        obs, r, term, trunc, info = env.step(a)
        assert not (term & trunc).any()
        if "episode" in info:
            ep, done = info["episode"], info["episode"]["done"]
            np.testing.assert_array_equal(done, term | trunc)
            np.testing.assert_array_equal(info["_final_obs"], done)
            assert set(ep) >= {"done", "success", "collision", "truncated", "return", "steps", "path_length_m",
                               "shortest_length_m", "travel_time_s", "task_index", "level"}
            np.testing.assert_array_equal(ep["success"][done], term[done])
            # the new episode's first observation: elapsed time back to 0
            assert (obs["ego"][done, 3] == 0).all() and (info["final_obs"]["ego"][done, 3] > 0).all()
            seen += [(int(i), int(t)) for i, t in zip(ep["episode_id"][done], ep["task_index"][done])]
    first = sorted(p for p in seen if p[0] < len(idx))
    assert [t for _, t in first] == idx[:len(first)].tolist()  # each eval task once, in order


def test_check_env_and_registered_ids(crop_world):
    assert ENV_ID == "IraqiUNav-v0" and ENV_ID in gym.registry  # importing unav_core.world_building registers it
    check_env(gym.make(ENV_ID, world=crop_world, render_mode="rgb_array").unwrapped)
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", world=crop_world)
    obs, _ = venv.reset(seed=0)
    assert obs["roads"].shape == (3, 8, len(ROAD_FEATURES))
    env = gym.make(ENV_ID, world=crop_world)
    env.reset(seed=0)
    assert env.observation_space["roads"].shape == (8, len(ROAD_FEATURES))


def test_render_draws_an_image(plus):
    env = NavEnv(world=_world(plus), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(_slot(plus, 0, 1))
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and img.std() > 0


def test_bad_inputs(plus, crop_world):
    with pytest.raises(ValueError, match="max_actions_roads"):
        EnvConfig(max_actions_roads=0)
    with pytest.raises(ValueError, match="raise K"):
        NavEnv(world=_world(plus), config=EnvConfig(max_actions_roads=1))
    with pytest.raises(ValueError, match="sensor_miss_rate"):
        EnvConfig(sensor_miss_rate=1.5)
    with pytest.raises(ValueError, match="shaping_tau"):
        RewardConfig(shaping_tau=float("nan"))
    with pytest.raises(ValueError, match="shaping_mode"):
        RewardConfig(shaping_mode="dense")
    env = NavVectorEnv(2, world=crop_world)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([8]))
    with pytest.raises(ValueError, match="progress"):
        env.set_progress(1.5)
    with pytest.raises(ValueError, match="task indices"):
        env.reset(seed=0, options={"tasks": np.array([0, 10**6])})
    ts = TrafficSeries.free_flow(plus)
    bad = TrafficSeries(ts.city, ts.level, ts.interval_s, ts.speed * np.nan, ts.density, ts.count, ts.covered)
    with pytest.raises(ValueError, match="non-finite"):
        NavWorld(plus, _world(plus).tasks, traffic=bad, events=no_events(ts))


def test_travel_times_and_congestion_come_from_recorded_sumo_speeds():
    from unav_core.maps.graph import load_city_graph
    from unav_core.traffic import load_traffic

    g, _ = load_city_graph("erbil", radius_m=800.0)
    ts = load_traffic(g, "peak", sim_seconds=600.0, seed=0)
    tasks = build_task_set(g, n_tasks=120, n_eval=5, horizon_s=ts.horizon_s, seed=0)
    env = NavEnv(world=NavWorld(g, tasks, traffic=ts, events=no_events(ts)))
    k = int(tasks.indices(scenario="congestion")[0])
    obs, info = env.reset(seed=0, options={"task": k})
    t0, node = env.planner_state()["time_s"][0], tasks.start[k]
    tb = int(t0 // ts.interval_s)
    a = int(np.flatnonzero(info["action_mask"][:-1])[0])
    e = int(g.out_edges[node, a])
    assert obs["roads"][a, F["congestion"]] == pytest.approx(min(ts.speed[tb, e] / g.edge_speed[e], 1.0), rel=1e-5)
    env.step(a)
    dt = env.planner_state()["time_s"][0] - t0
    assert dt == pytest.approx(g.edge_length[e] / max(ts.speed[tb, e], 1.0), rel=1e-5)
    assert env.sensed_edge_cost(0)[e] == pytest.approx(
        g.edge_length[e] / max(ts.speed[min(int((t0 + dt) // 60), ts.n_intervals - 1), e], 1.0), rel=1e-5)
    # somewhere on this crop SUMO recorded a queue: slower than free flow
    assert (ts.speed < 0.5 * g.edge_speed[None, :]).any()


def test_action_masks_match_info_and_observation(crop_world):
    env = gym.make(ENV_ID, world=crop_world)
    vec = NavVectorEnv(5, world=crop_world)
    obs, info = env.reset(seed=0)
    vobs, vinfo = vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        mask = env.unwrapped.action_masks()
        assert mask.dtype == bool and mask.shape == (9,) and mask[-1]
        np.testing.assert_array_equal(mask, info["action_mask"])
        np.testing.assert_array_equal(mask, obs["action_mask"].astype(bool))
        vmask = vec.action_masks()
        np.testing.assert_array_equal(vmask, vinfo["action_mask"])
        np.testing.assert_array_equal(vmask, vobs["action_mask"].astype(bool))
        mask[0] = not mask[0]  # a copy: editing it leaves the env's mask alone
        assert env.unwrapped.action_masks()[0] != mask[0]
        obs, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
        if term or trunc:
            obs, info = env.reset()
        vobs, _, _, _, vinfo = vec.step((rng.random(vmask.shape) * vmask).argmax(axis=1))
