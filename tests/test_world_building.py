"""World building: a city's world from SUMO traffic, events and tasks, and the gymnasium entry points."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from unav_core.env import NavEnv, NavVectorEnv
from unav_core.env.config import ROAD_FEATURES
from unav_core.tasks.scenario_types import SCENARIOS, scenario_code
from unav_core.world_building import ENV_ID, EventRates, load_world, make_env

F = {name: i for i, name in enumerate(ROAD_FEATURES)}


def test_world_from_sumo_traffic_and_events():
    world = load_world("erbil", radius_m=800.0, profile="smoke")
    assert len(world.traffic) == 2 and {ts.level for ts in world.traffic} == {"offpeak", "peak"}
    peak = [ts for ts in world.traffic if ts.level == "peak"][0]
    assert world.traffic[world.scenario_traffic[scenario_code("congestion")]] is peak
    assert len(world.events) == len({s.condition for s in SCENARIOS})
    assert world.tasks.raw_o.max() > 0  # the o term sees the events model
    env = NavVectorEnv(32, world=world)
    obs, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen, collisions, episodes = 0.0, 0, 0
    for _ in range(400):
        a = (rng.random(info["action_mask"].shape) * info["action_mask"]).argmax(axis=1)
        obs, r, term, trunc, info = env.step(a)
        seen += obs["roads"][:, :, F["obstacle_seen"]].sum()
        if "episode" in info:
            ep = info["episode"]
            collisions += int(ep["collision"].sum())
            episodes += int(ep["done"].sum())
    assert seen > 0 and collisions > 0 and episodes > collisions


def test_event_rates_multiply_the_events_and_keep_the_tasks():
    today = load_world("erbil", radius_m=800.0, profile="smoke")
    busy = load_world("erbil", radius_m=800.0, profile="smoke", rates=EventRates(3.0, 10.0))
    np.testing.assert_array_equal(busy.tasks.start, today.tasks.start)
    np.testing.assert_array_equal(busy.tasks.goal, today.tasks.goal)
    np.testing.assert_array_equal(busy.tasks.raw_o, today.tasks.raw_o)  # tasks drawn under today's events
    obstacles = [(w.events[0].obstacle != 0).mean() for w in (today, busy)]
    closed = [w.events[0].closed.mean() for w in (today, busy)]
    assert 2.0 < obstacles[1] / obstacles[0] < 4.0  # about 3x the road-time under an obstacle
    assert closed[1] > 3.0 * closed[0]
    with pytest.raises(ValueError, match="closure_multiplier"):
        EventRates(closure_multiplier=-1.0)


def test_unknown_city_is_a_clear_error():
    with pytest.raises(ValueError, match="atlantis"):
        load_world("atlantis")


def test_entry_points_build_the_city_world():
    env = gym.make(ENV_ID, city="erbil", radius_m=800.0, profile="smoke")
    assert isinstance(env.unwrapped, NavEnv) and env.unwrapped.graph.city == "erbil"
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", city="erbil",
                        radius_m=800.0, profile="smoke")
    assert isinstance(venv, NavVectorEnv) and venv.reset(seed=0)[0]["roads"].shape[0] == 2
    with pytest.raises(TypeError, match="either world= .* or city="):
        make_env()


def test_worlds_built_side_by_side_equal_those_built_one_by_one(tmp_path, monkeypatch):
    from unav_core.world_building import load_worlds

    alone = {city: load_world(city, radius_m=800.0, profile="smoke") for city in ("mosul", "erbil")}
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path))  # a cold cache: the SUMO runs happen here, two at a time
    together = load_worlds(["mosul", "erbil"], radius_m=800.0, profile="smoke", workers=2)
    assert list(together) == ["mosul", "erbil"]
    assert len(list((tmp_path / "traffic").iterdir())) == 4  # simulated here, not read from the shared cache
    for city, world in together.items():
        assert world.graph.city == city
        for a, b in zip(alone[city].traffic, world.traffic, strict=True):
            assert (a.level, a.interval_s) == (b.level, b.interval_s)
            for name in ("speed", "density", "count", "covered"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_array_equal(alone[city].tasks.start, world.tasks.start)
        np.testing.assert_array_equal(alone[city].tasks.goal, world.tasks.goal)
