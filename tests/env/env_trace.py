"""A fixed-seed trace of the env's outputs, and the digest the bit-identity test compares against.

:func:`trace` steps a :class:`~unav_core.env.NavVectorEnv` with seeded random legal actions and
records, every step, what the env returns (observation, reward, terminated, truncated, every
``info`` entry) and what its planner view answers (planner state, sensed and true edge costs,
events now). :func:`digest` reduces a trace to the rewards and done flags themselves and one
SHA-256 per output stream, so a stored digest stays small.

The stored digest ``env_trace.npz`` beside this file was written by the env core before its
state was named (commit 031acbf, ``python tests/env/env_trace.py``); the test
``test_env_trace.py`` requires the current core to reproduce it bit for bit. Rewrite it only
for a change meant to alter the env's behaviour, and say so in the commit.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from unav_core.env import EnvConfig, NavVectorEnv, NavWorld, RewardConfig
from unav_core.tasks.difficulty import DifficultyConfig
from unav_core.tasks.scenario_types import SCENARIOS
from unav_core.tasks.scenarios import build_task_set
from unav_core.traffic import TrafficSeries
from unav_core.traffic.events import OBSTACLE_TYPES, EventTimeline

DIGEST_PATH = Path(__file__).with_name("env_trace.npz")
STEPS, NUM_ENVS, SEED = 300, 8, 11


def hand_world() -> NavWorld:
    """A 6 × 6 street grid (tests/hand_graphs.py) with random peak and off-peak speeds, and
    obstacles and closures that differ by scenario, over 10 intervals and 2 realisations."""
    sys.path.insert(0, str(Path(__file__).parents[1]))
    from hand_graphs import hand_graph

    nodes = {i * 6 + j: (100.0 * j + 7.0 * ((i * j) % 3), 100.0 * i) for i in range(6) for j in range(6)}
    roads = ([(i * 6 + j, i * 6 + j + 1) for i in range(6) for j in range(5)]
             + [(i * 6 + j, (i + 1) * 6 + j) for i in range(5) for j in range(6)])
    g = hand_graph(nodes, roads)
    rng = np.random.default_rng(0)
    T, R, m = 10, 2, g.n_edges
    tasks = build_task_set(g, n_tasks=120, n_eval=4, horizon_s=T * 60.0, seed=0,
                           config=DifficultyConfig(min_distance_m=150.0, max_distance_m=900.0))
    free = TrafficSeries.free_flow(g, interval_s=60.0, n_intervals=T)

    def series(level: str, low: float) -> TrafficSeries:
        speed = (free.speed * rng.uniform(low, 1.0, free.speed.shape)).astype(np.float32)
        return TrafficSeries(g.city, level, 60.0, speed, free.density, free.count, free.covered)

    traffic = {"offpeak": series("offpeak", 0.5), "peak": series("peak", 0.1)}
    prob = np.linspace(0.0, 0.6, len(OBSTACLE_TYPES))

    def timeline(rate: float) -> EventTimeline:
        obstacle = np.where(rng.random((R, T, m)) < rate, rng.integers(1, len(OBSTACLE_TYPES), (R, T, m)), 0)
        return EventTimeline(60.0, obstacle.astype(np.int8), rng.random((R, T, m)) < rate, prob)

    events = {sc.key: timeline(0.05 + 0.03 * i) for i, sc in enumerate(SCENARIOS)}
    return NavWorld(g, tasks, traffic=traffic, events=events)


def trace(world: NavWorld, *, sensor_miss_rate: float = 0.3) -> dict[str, list[np.ndarray]]:
    """Every output of ``STEPS`` seeded random legal steps of ``NUM_ENVS`` vehicles, by stream."""
    env = NavVectorEnv(NUM_ENVS, world=world, config=EnvConfig(sensor_miss_rate=sensor_miss_rate),
                       reward=RewardConfig(schedule="progress"))
    env.set_progress(0.4)
    rng = np.random.default_rng(SEED)
    out: dict[str, list[np.ndarray]] = {}

    def put(prefix: str, values: dict) -> None:
        for key, v in values.items():
            out.setdefault(f"{prefix}{key}", []).append(np.asarray(v))

    obs, info = env.reset(seed=SEED)
    put("obs/", obs)
    put("info/", info)
    for step in range(STEPS):
        mask = info["action_mask"]
        actions = (rng.random(mask.shape) * mask).argmax(axis=1)
        obs, reward, terminated, truncated, info = env.step(actions)
        put("obs/", obs)
        put("", {"reward": reward, "terminated": terminated, "truncated": truncated})
        for key, v in info.items():
            put(f"info/{key}/", v) if isinstance(v, dict) else put("info/", {key: v})
        put("planner/", env.planner_state())
        i = step % NUM_ENVS
        now = float(env.planner_state()["time_s"][i])
        obstacles, closed = env.events_now(i)
        put("planner/", {"sensed": env.sensed_edge_cost(i), "true": env.true_edge_cost(i, now),
                         "true_obstacles": env.true_edge_cost(i, now + 90.0, obstacles=True),
                         "obstacles": obstacles, "closed": closed})
    return out


def digest(streams: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    """Rewards and done flags as arrays, and one SHA-256 (32 uint8) per stream: every step's
    dtype, shape and bytes in order (a stream missing from a step changes its step count)."""
    result = {k: np.stack(streams[k]) for k in ("reward", "terminated", "truncated")}
    for key, values in streams.items():
        h = hashlib.sha256()
        for v in values:
            h.update(f"{v.dtype.str}{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        result[f"sha256:{key}"] = np.frombuffer(h.digest(), dtype=np.uint8)
        result[f"steps:{key}"] = np.array(len(values))
    return result


def worlds() -> dict[str, NavWorld]:
    """The traced worlds: the hand grid, and the real Erbil crop of the test suite's ``nav_world``."""
    from unav_core.study.worlds import load_world

    erbil = load_world("erbil", radius_m=800.0, profile="smoke",
                       difficulty=DifficultyConfig(min_distance_m=200.0, max_distance_m=700.0))
    return {"hand": hand_world(), "erbil": erbil}


def record() -> dict[str, np.ndarray]:
    """The digest of every traced world, keys prefixed by the world's name."""
    return {f"{name}/{k}": v for name, world in worlds().items() for k, v in digest(trace(world)).items()}


if __name__ == "__main__":
    np.savez_compressed(DIGEST_PATH, **record())
    print(f"wrote {DIGEST_PATH}")
