"""The mechanism ladders' env switches (issue 21): per-step sensor misses, the visited flag, the
privileged remaining route length and the per-second time cost. Each is off by default (the
bit-identity trace test covers that)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from test_state_switches import _edge, _graph, _world

from unav_core.agents.nets import NetConfig, ObsShapes, StateEncoder, to_tensors
from unav_core.env import EnvConfig, NavEnv, NavVectorEnv, NavWorld, RewardConfig
from unav_core.env.config import ROAD_FEATURES
from unav_core.env.core import NavCore
from unav_core.traffic import TrafficSeries
from unav_core.traffic.events import OBSTACLE_TYPES, EventTimeline

F = {name: i for i, name in enumerate(ROAD_FEATURES)}
VISITED = len(ROAD_FEATURES)


def _slot(g, u, v) -> int:
    return _edge(g, u, v) - int(g.indptr[u])


def _obstacles_everywhere(g) -> NavWorld:
    """The hand world of ``test_state_switches`` with an obstacle (never colliding) on every road."""
    base = _world(g)
    ts = TrafficSeries.free_flow(g, interval_s=60.0, n_intervals=10)
    ev = EventTimeline(60.0, np.ones((1, 10, g.n_edges), np.int8), np.zeros((1, 10, g.n_edges), bool),
                       np.zeros(len(OBSTACLE_TYPES)))
    return NavWorld(g, base.tasks, traffic=ts, events=ev)


@pytest.mark.parametrize("redraw, can_differ", [("interval", False), ("step", True)])
def test_looking_again_at_the_next_step_redraws_a_miss_only_per_step(redraw, can_differ):
    g = _graph(dead_end=False)
    core = NavCore(_obstacles_everywhere(g), 256, None, EnvConfig(sensor_miss_rate=0.5, sensor_miss_redraw=redraw),
                   RewardConfig())
    core.seed(0)
    core.start(np.arange(256))
    first = core.observe()["roads"][:, :, F["obstacle_seen"]].copy()
    core.vehicles.steps[:] += 1  # the next step, same node, same traffic interval
    again = core.observe()["roads"][:, :, F["obstacle_seen"]]
    valid = core.observe()["roads"][:, :, F["valid"]] > 0
    assert 0.3 < first[valid].mean() < 0.7  # half the obstacles are missed
    assert bool((first != again)[valid].any()) is can_differ


def test_the_planner_view_misses_what_the_observation_misses_with_per_step_redraws():
    g = _graph(dead_end=False)
    core = NavCore(_obstacles_everywhere(g), 64, None, EnvConfig(sensor_miss_rate=0.5, sensor_miss_redraw="step"),
                   RewardConfig())
    core.seed(1)
    core.start(np.arange(64))
    seen = core.observe()["roads"][:, :, F["obstacle_seen"]]
    for i in range(64):
        slots = core.vehicles.slot_edge[i]
        real = slots < g.n_edges
        blocked = np.isinf(core.sensed_edge_cost(i)[slots[real]])
        np.testing.assert_array_equal(blocked, seen[i][real] > 0)


def test_the_visited_flag_marks_roads_back_to_nodes_of_this_episode():
    g = _graph(dead_end=False)  # 0 - 1 - 2 - 4, 1 - 3 - 5 - 6 - 0
    env = NavEnv(world=_world(g), config=EnvConfig(sensor_miss_rate=0.0, observe_visited=True))
    obs, _ = env.reset(seed=0)
    assert obs["roads"].shape[1] == len(ROAD_FEATURES) + 1
    assert obs["roads"][:, VISITED].sum() == 0  # from node 0: roads to 1 and 6, neither visited
    obs, *_ = env.step(_slot(g, 0, 1))
    assert obs["roads"][_slot(g, 1, 0), VISITED] == 1  # back to the start
    assert obs["roads"][_slot(g, 1, 2), VISITED] == 0 and obs["roads"][_slot(g, 1, 3), VISITED] == 0
    obs, *_ = env.step(_slot(g, 1, 3))
    assert obs["roads"][_slot(g, 3, 1), VISITED] == 1 and obs["roads"][_slot(g, 3, 5), VISITED] == 0
    plain, _ = NavEnv(world=_world(g)).reset(seed=0)
    assert plain["roads"].shape[1] == len(ROAD_FEATURES)


def test_a_new_episode_forgets_the_visits_and_the_encoder_reads_the_flag():
    g = _graph(dead_end=False)
    env = NavVectorEnv(1, world=_world(g), config=EnvConfig(sensor_miss_rate=0.0, observe_visited=True))
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.array([_slot(g, 0, 1)]))
    assert obs["roads"][0, _slot(g, 1, 0), VISITED] == 1
    again, _ = env.reset(seed=0)
    assert again["roads"][0, :, VISITED].sum() == 0
    shapes = ObsShapes.from_space(env.single_observation_space)
    assert shapes.one_hop_features == len(ROAD_FEATURES) + 1 and shapes.local_map_roads == 0
    torch.manual_seed(0)
    enc = StateEncoder(shapes, NetConfig())
    flipped = {k: v.copy() for k, v in again.items()}
    flipped["roads"][0, 0, VISITED] = 1.0
    assert not torch.allclose(enc(to_tensors(again)), enc(to_tensors(flipped)))


def test_the_privileged_feature_is_the_graph_distance_from_each_road_end_to_the_goal():
    g = _graph(dead_end=False)  # goal 4 at (300, 0); node 6 at (0, 100)
    env = NavEnv(world=_world(g), config=EnvConfig(sensor_miss_rate=0.0, privileged_route_length=True))
    obs, _ = env.reset(seed=0)
    scale = EnvConfig().dist_scale_m
    # 1 -> 2 -> 4: 200 m; 6 -> 0 -> 1 -> 2 -> 4: 400 m (straight line from 6: sqrt(300² + 100²) = 316.2 m)
    assert obs["roads"][_slot(g, 0, 1), F["end_goal_dist"]] == pytest.approx(200 / scale)
    assert obs["roads"][_slot(g, 0, 6), F["end_goal_dist"]] == pytest.approx(400 / scale)
    plain, _ = NavEnv(world=_world(g), config=EnvConfig(sensor_miss_rate=0.0)).reset(seed=0)
    assert plain["roads"][_slot(g, 0, 6), F["end_goal_dist"]] == pytest.approx(np.hypot(300, 100) / scale, rel=1e-6)
    assert plain["roads"][_slot(g, 0, 1), F["end_goal_dist"]] == pytest.approx(200 / scale)
    obs, *_ = env.step(_slot(g, 0, 1))
    assert obs["roads"][_slot(g, 1, 2), F["end_goal_dist"]] == pytest.approx(100 / scale)
    assert obs["roads"][_slot(g, 1, 0), F["end_goal_dist"]] == pytest.approx(300 / scale)
    assert obs["roads"][_slot(g, 1, 3), F["end_goal_dist"]] == pytest.approx(300 / scale)  # 3 -> 1 -> 2 -> 4
    assert np.all(obs["roads"][obs["roads"][:, F["valid"]] == 0, F["end_goal_dist"]] == 0)


def test_the_time_cost_charges_each_second_of_the_step():
    r = RewardConfig(time_cost_per_s=0.01)
    kw = {"success": 0, "collision": 0, "d_old": 500.0, "d_new": 400.0, "terminated": False, "weight": 1.0,
          "cos_turn": 1.0, "uturn": 0, "stop_go": 0, "wait": 0}
    # -0.05 step + 1e-3 · (500 − 0.99 · 400) shaping − 0.01 · 30 s
    assert r.reward(**kw, dt_s=30.0) == pytest.approx(-0.05 + 1e-3 * (500 - 0.99 * 400) - 0.3)
    assert RewardConfig().reward(**kw, dt_s=30.0) == pytest.approx(-0.05 + 1e-3 * (500 - 0.99 * 400))
    g = _graph(dead_end=False)
    rewards = {}
    for cost in (0.0, 0.01):
        env = NavEnv(world=_world(g), config=EnvConfig(sensor_miss_rate=0.0),
                     reward=RewardConfig(time_cost_per_s=cost))
        env.reset(seed=0)
        rewards[cost] = env.step(_slot(g, 0, 1))[1]
        wait = env.step(8)[1]
    e = _edge(g, 0, 1)
    assert rewards[0.01] - rewards[0.0] == pytest.approx(-0.01 * 100 / g.edge_speed[e], rel=1e-5)
    assert wait < rewards[0.01]  # a 60-s wait costs 0.6 more


def test_check_env_passes_with_every_mechanism_switch_on():
    g = _graph(dead_end=False)
    check_env(NavEnv(world=_world(g), config=EnvConfig(observe_visited=True, privileged_route_length=True,
                                                       sensor_miss_redraw="step", local_map="ego_graph")))


def test_bad_switch_values_and_missing_views_are_refused():
    with pytest.raises(ValueError, match="sensor_miss_redraw"):
        EnvConfig(sensor_miss_redraw="episode")
    with pytest.raises(ValueError, match="time_cost_per_s"):
        RewardConfig(time_cost_per_s=-1.0)
    g = _graph(dead_end=False)
    builder = NavCore(_world(g), 1, None, EnvConfig(observe_visited=True), RewardConfig()).builder
    z = np.zeros((1, 8))
    with pytest.raises(ValueError, match="observe_visited"):
        builder.build(np.array([0]), np.array([4]), np.array([-1]), congestion=z, obstacle_seen=z.astype(bool),
                      closure_seen=z.astype(bool), speed=np.zeros(1), heading_cos=np.zeros(1),
                      heading_sin=np.zeros(1), time_frac=np.zeros(1), last_wait=np.zeros(1))
