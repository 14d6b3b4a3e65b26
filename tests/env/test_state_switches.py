"""The paper's state as switches: Eq. 2's position, and the local map (ego graph ≥ 2 hops ahead)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from hand_graphs import hand_graph

from unav_core.agents.nets import NetConfig, ObsShapes, StateEncoder, to_tensors
from unav_core.env import EnvConfig, NavEnv, NavVectorEnv, NavWorld, no_events
from unav_core.env.config import EGO_FEATURES, LOCAL_MAP_FEATURES, ROAD_FEATURES
from unav_core.tasks.scenario_types import scenario_code
from unav_core.tasks.tasksets import GoalPool, assemble_tasks
from unav_core.traffic import TrafficSeries
from unav_core.traffic.events import OBSTACLE_TYPES, EventTimeline

L = {name: i for i, name in enumerate(LOCAL_MAP_FEATURES)}
NODES = {0: (0, 0), 1: (100, 0), 2: (200, 0), 3: (100, 100), 4: (300, 0), 5: (100, 200), 6: (0, 100)}


def _graph(*, dead_end: bool):
    """0 - 1 - 2 - 4 east; 1 - 3 north, and 3 - 5 - 6 - 0 back round unless 3 is a dead end."""
    roads = [(0, 1), (1, 2), (2, 4), (1, 3)] + ([] if dead_end else [(3, 5), (5, 6), (6, 0)])
    return hand_graph(NODES, roads)


def _edge(g, u, v) -> int:
    return int(np.flatnonzero((g.edge_u == u) & (g.edge_v == v))[0])


def _world(g, *, closed=(), start=0, goal=4):
    pool = GoalPool.build(g, np.array([goal]))
    m = g.n_edges
    scenario = np.array([scenario_code("dense_intersections")])
    tasks = assemble_tasks(g, pool, np.array([start]), np.array([0]), scenario=scenario,
                           traffic_time_s=np.array([0.0]), split=np.array(["train"]), occupancy=np.zeros(m),
                           bottleneck=np.zeros(m))
    ts = TrafficSeries.free_flow(g, interval_s=60.0, n_intervals=10)
    ev = no_events(ts)
    if closed:
        cl = np.zeros((1, 10, m), bool)
        cl[:, :, list(closed)] = True
        ev = EventTimeline(60.0, np.zeros((1, 10, m), np.int8), cl, np.zeros(len(OBSTACLE_TYPES)))
    return NavWorld(g, tasks, traffic=ts, events=ev)


def _obs(world, **cfg):
    env = NavEnv(world=world, config=EnvConfig(sensor_miss_rate=0.0, **cfg))
    obs, _ = env.reset(seed=0)
    return env, obs


def _split(obs, hops=2):
    """One-hop columns and the ``(K, S, F)`` local map of a single observation."""
    K = obs["roads"].shape[0]
    return obs["roads"][:, :len(ROAD_FEATURES)], obs["roads"][:, len(ROAD_FEATURES):].reshape(K, -1, len(L))


def test_the_state_carries_the_normalised_position():
    g = _graph(dead_end=False)
    env, obs = _obs(_world(g), observe_position=True)
    assert obs["ego"].shape == (len(EGO_FEATURES) + 2,)
    np.testing.assert_allclose(obs["ego"][-2:], [0.0, 0.0])  # node 0 is the bounding box's south-west corner
    obs, *_ = env.step(_edge(g, 0, 1) - int(g.indptr[0]))
    np.testing.assert_allclose(obs["ego"][-2:], [100 / 300, 0.0], atol=1e-6)  # node 1: x 100 of 0..300
    node = int(env.planner_state()["node"][0])
    x, y = g.x[node], g.y[node]
    np.testing.assert_allclose(obs["ego"][-2:], [(x - g.x.min()) / np.ptp(g.x), (y - g.y.min()) / np.ptp(g.y)],
                               atol=1e-6)
    _, plain = _obs(_world(g))
    assert plain["ego"].shape == (len(EGO_FEATURES),)


def test_a_closure_two_hops_ahead_changes_the_local_map_but_not_the_one_hop_view():
    g = _graph(dead_end=False)
    _, base = _obs(_world(g), local_map="ego_graph")
    _, closed = _obs(_world(g, closed=[_edge(g, 1, 2)]), local_map="ego_graph")
    one_base, lm_base = _split(base)
    one_closed, lm_closed = _split(closed)
    np.testing.assert_array_equal(one_base, one_closed)  # the one-hop view cannot tell
    slot = _edge(g, 0, 1) - int(g.indptr[0])
    pos = int(np.flatnonzero(g.out_edges[1] == _edge(g, 1, 2))[0])  # road 1->2 in slot (0->1)'s tree
    assert lm_closed[slot, pos, L["closure_seen"]] == 1 and lm_base[slot, pos, L["closure_seen"]] == 0
    assert lm_base[slot, pos, L["valid"]] == 1
    # the U-turn 1->0 is not part of the tree
    assert not np.any(lm_base[slot, :, L["valid"]] * np.isclose(lm_base[slot, :, L["rel_cos"]], -1.0))
    # out of sensor range the closure is not seen (1->2 starts 100 m from the vehicle)
    _, far = _obs(_world(g, closed=[_edge(g, 1, 2)]), local_map="ego_graph", sensor_range_m=50.0)
    assert _split(far)[1][slot, pos, L["closure_seen"]] == 0


def test_a_dead_end_two_hops_ahead_and_a_closure_three_hops_ahead_show_in_the_local_map():
    open_g, dead_g = _graph(dead_end=False), _graph(dead_end=True)
    one_open, lm_open = _split(_obs(_world(open_g), local_map="ego_graph")[1])
    one_dead, lm_dead = _split(_obs(_world(dead_g), local_map="ego_graph")[1])
    s_open = _edge(open_g, 0, 1) - int(open_g.indptr[0])
    s_dead = _edge(dead_g, 0, 1) - int(dead_g.indptr[0])
    row = lambda one, s: one[s]  # noqa: E731
    np.testing.assert_array_equal(row(one_open, s_open), row(one_dead, s_dead))  # road 0->1 looks the same
    p_open = int(np.flatnonzero(open_g.out_edges[1] == _edge(open_g, 1, 3))[0])
    p_dead = int(np.flatnonzero(dead_g.out_edges[1] == _edge(dead_g, 1, 3))[0])
    assert lm_open[s_open, p_open, L["dead_end"]] == 0 and lm_dead[s_dead, p_dead, L["dead_end"]] == 1
    # three hops: 2->4 lies beyond 1->2; closed, it is seen once the sensor reaches it (starts 200 m away)
    g = open_g
    kw = {"local_map": "ego_graph", "local_map_hops": 3, "sensor_range_m": 250.0}
    _, lm3 = _split(_obs(_world(g), **kw)[1])
    _, lm3c = _split(_obs(_world(g, closed=[_edge(g, 2, 4)]), **kw)[1])
    assert lm3.shape[1] == 8 + 64 and (lm3 != lm3c).any()
    changed = np.argwhere(lm3 != lm3c)
    assert set(changed[:, 2]) == {L["closure_seen"]} and np.all(lm3c[tuple(changed.T)] == 1)
    assert np.all(lm3c[changed[:, 0], changed[:, 1], L["depth"]] == pytest.approx(1.0))  # hop 3 of 3


def test_the_local_map_encoder_sees_what_the_one_hop_encoder_cannot():
    g = _graph(dead_end=False)
    torch.manual_seed(0)
    space = NavVectorEnv(1, world=_world(g), config=EnvConfig(local_map="ego_graph")).single_observation_space
    shapes = ObsShapes.from_space(space)
    assert shapes.local_map_roads == 8 and shapes.one_hop_features == len(ROAD_FEATURES)
    enc = StateEncoder(shapes, NetConfig())
    a = to_tensors(_obs(_world(g), local_map="ego_graph")[1])
    b = to_tensors(_obs(_world(g, closed=[_edge(g, 1, 2)]), local_map="ego_graph")[1])
    assert not torch.allclose(enc(a), enc(b))
    plain_space = NavVectorEnv(1, world=_world(g)).single_observation_space
    plain = StateEncoder(ObsShapes.from_space(plain_space), NetConfig())
    pa, pb = (to_tensors(_obs(_world(g, closed=c))[1]) for c in ((), [_edge(g, 1, 2)]))
    assert torch.equal(plain(pa), plain(pb))


def test_check_env_passes_with_every_state_switch_on():
    g = _graph(dead_end=False)
    check_env(NavEnv(world=_world(g), config=EnvConfig(local_map="ego_graph", local_map_hops=3,
                                                       observe_position=True)))


def test_the_batched_local_map_equals_the_single_env_one():
    g = _graph(dead_end=False)
    world = _world(g, closed=[_edge(g, 1, 2)])
    venv = NavVectorEnv(3, world=world, config=EnvConfig(local_map="ego_graph", sensor_miss_rate=0.0))
    obs, _ = venv.reset(seed=0)
    _, single = _obs(world, local_map="ego_graph")
    for i in range(3):
        np.testing.assert_array_equal(obs["roads"][i], single["roads"])
