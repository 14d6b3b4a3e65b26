"""Steps per second of the batched navigation env against gymnasium's SyncVectorEnv.

Usage: ``python benchmarks/bench_env.py [--city erbil] [--traffic sumo|free_flow] [--pin]
[--part all|throughput|switches]``.

Random masked actions (uniform over each env's allowed actions, drawn for all envs at once)
drive :class:`~unav_core.env.NavVectorEnv` at 1, 64 and 1024 envs and, for comparison,
gymnasium's ``SyncVectorEnv`` over 64 :class:`~unav_core.env.NavEnv` (same world, same
SAME_STEP autoreset). ``--traffic sumo`` uses the city's SUMO traffic and events
(:func:`~unav_core.world_building.load_world`); ``free_flow`` uses empty roads and no events (the
stepping cost is the same, only the values differ). ``--pin`` pins the process to one CPU.
Each figure is the best of ``--repeat`` timed runs, by CPU time of this process (other load
on a shared machine does not count) and by wall time. Targets: >= 1M steps/s at 1024 envs
on one core, and >= 20x SyncVectorEnv at 64 envs.

The last rows time the paper's state switches at 64 envs (the training size): the engineered
state against Eq. 2's position (``observe_position``) and the ego-graph local map
(``local_map="ego_graph"``, 2 and 3 hops), alone and together, as the ratio of steps/s to the
engineered state's.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from machine import describe, machine


def _world(city: str, traffic: str, profile: str):
    from unav_core.config import get_profile
    from unav_core.env import NavWorld, no_events
    from unav_core.maps.graph import load_city_graph
    from unav_core.tasks.scenarios import load_task_set
    from unav_core.traffic import TrafficSeries
    from unav_core.world_building import load_world

    if traffic == "sumo":
        return load_world(city, profile=profile)
    prof = get_profile(profile)
    graph, _ = load_city_graph(city, radius_m=prof.radius_m)
    ts = TrafficSeries.free_flow(graph)
    tasks = load_task_set(graph, n_tasks=prof.n_tasks, n_eval=prof.n_eval_tasks, horizon_s=ts.horizon_s, seed=0)
    return NavWorld(graph, tasks, traffic=ts, events=no_events(ts))


def _random_actions(rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
    return (rng.random(mask.shape) * mask).argmax(axis=1)


def _rate(env, steps: int, repeat: int) -> tuple[float, float, int]:
    """Best steps/s over ``repeat`` runs of ``steps`` batched steps, by CPU time of this
    process and by wall time, and the episodes finished."""
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=0)
    cpu, wall, episodes = 0.0, 0.0, 0
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, info = env.step(_random_actions(rng, info["action_mask"]))
            episodes += int((term | trunc).sum())
        cpu = max(cpu, steps * env.num_envs / (time.process_time() - c0))
        wall = max(wall, steps * env.num_envs / (time.perf_counter() - w0))
    return cpu, wall, episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--city", default="erbil")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--traffic", choices=("sumo", "free_flow"), default="sumo")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--pin", action="store_true")
    parser.add_argument("--part", choices=("all", "throughput", "switches"), default="all",
                        help="throughput: the env against SyncVectorEnv; switches: the state switches at 64 envs")
    args = parser.parse_args()
    if args.pin:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    print(describe(machine()), flush=True)
    world = _world(args.city, args.traffic, args.profile)
    g = world.graph
    print(f"{args.city}: {g.n_nodes} nodes, {g.n_edges} edges, {len(world.tasks)} tasks, traffic={args.traffic}, "
          f"cpus={len(os.sched_getaffinity(0))}", flush=True)
    print(f"{'env':28s} {'N':>5s} {'steps/s (cpu)':>14s} {'steps/s (wall)':>15s} {'episodes':>9s}", flush=True)
    if args.part != "switches":
        _throughput(world, args.repeat)
    if args.part != "throughput":
        _switches(world, args.repeat)


def _throughput(world, repeat: int) -> None:
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from unav_core.env import NavEnv, NavVectorEnv

    rates = {}
    for n, steps in ((1, 3000), (64, 600), (1024, 150)):
        rates[n], wall, eps = _rate(NavVectorEnv(n, world=world), steps, repeat)
        print(f"{'NavVectorEnv (numpy)':28s} {n:5d} {rates[n]:14,.0f} {wall:15,.0f} {eps:9d}", flush=True)
    sync = SyncVectorEnv([lambda: NavEnv(world=world) for _ in range(64)], autoreset_mode=AutoresetMode.SAME_STEP)
    sync_rate, wall, eps = _rate(sync, 100, repeat)
    print(f"{'SyncVectorEnv(NavEnv)':28s} {64:5d} {sync_rate:14,.0f} {wall:15,.0f} {eps:9d}")
    print(f"by CPU time: speed-up at 64 envs {rates[64] / sync_rate:.1f}x (target >= 20x); "
          f"1024 envs {rates[1024] / 1e6:.2f}M steps/s (target >= 1M)", flush=True)


def _switches(world, repeat: int) -> None:
    from unav_core.env import EnvConfig, NavVectorEnv

    switches = {"engineered state": {}, "+ observe_position": {"observe_position": True},
                "+ local_map (2 hops)": {"local_map": "ego_graph"},
                "+ local_map (3 hops)": {"local_map": "ego_graph", "local_map_hops": 3},
                "as-written state (2 hops)": {"observe_position": True, "local_map": "ego_graph"}}
    base = None
    for name, fields in switches.items():
        rate, wall, eps = _rate(NavVectorEnv(64, world=world, config=EnvConfig(**fields)), 600, repeat)
        base = base or rate
        print(f"{name:28s} {64:5d} {rate:14,.0f} {wall:15,.0f} {eps:9d}   {rate / base:.2f}x the engineered state",
              flush=True)


if __name__ == "__main__":
    main()
