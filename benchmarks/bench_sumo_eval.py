"""Closed-loop SUMO evaluation speed: episodes per second per core and simulated-to-wall time.

Usage: ``python benchmarks/bench_sumo_eval.py [--city erbil] [--radius 1500] [--tasks 24]
[--sim-seconds 1200] [--events model|none]``.

Builds the city crop's off-peak SUMO traffic (cached), its task set and (``--events model``)
the events model's timeline, then drives A* and replanning A* through ``--tasks`` held-out
tasks in one SUMO run each (one process, one core). Printed per method: episodes, the batch's
simulated seconds and wall seconds (inside the SUMO child, from the first step to the last),
the share of that wall time spent inside ``simulationStep`` (the rest: reading the network,
realising events, the egos' observations and decisions), episodes per second per core
(episodes / batch wall seconds), the simulated-to-wall ratio (simulated seconds / batch wall
seconds; every ego drives in the same simulation, so it is the whole city that runs that
fast), ego-seconds per wall second (summed episode durations / batch wall), and the end-to-end
wall seconds of the call (process start, loading, demand). Timings are noisy on a shared
machine: compare rows of one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--city", default="erbil")
    parser.add_argument("--radius", type=float, default=1500.0)
    parser.add_argument("--tasks", type=int, default=24)
    parser.add_argument("--sim-seconds", type=float, default=1200.0)
    parser.add_argument("--events", choices=("model", "none"), default="model")
    args = parser.parse_args()

    from unav_core.agents.astar import AStarPlanner, ReplanningAStar
    from unav_core.env import NavWorld, no_events
    from unav_core.maps.graph import load_city_graph
    from unav_core.sumo_eval import evaluate_closed_loop
    from unav_core.tasks.scenarios import load_task_set
    from unav_core.traffic import load_traffic, sumo_network

    t0 = time.perf_counter()
    graph, _ = load_city_graph(args.city, radius_m=args.radius)
    net = sumo_network(graph)
    traffic = load_traffic(graph, "offpeak", sim_seconds=args.sim_seconds, seed=0)
    if args.events == "model":
        from unav_core.traffic.events import sample_events

        events = sample_events(graph, traffic, seed=0)
    else:
        events = no_events(traffic)
    tasks = load_task_set(graph, n_tasks=max(60, 12 * args.tasks), n_eval=max(2, -(-args.tasks // 6)),
                          horizon_s=traffic.horizon_s, seed=0)
    world = NavWorld(graph, tasks, traffic=traffic, events=events)
    idx = tasks.indices(split="eval")[:args.tasks]
    print(f"{args.city} r={args.radius:g} m: {graph.n_nodes} nodes, {net.n_sumo_edges} SUMO edges, "
          f"{net.lane_km:.0f} lane-km, {traffic.meta.get('routed_vehicles', 0)} background vehicles over "
          f"{traffic.meta.get('warmup_s', 0) + args.sim_seconds:g} s; {len(idx)} tasks, events: {args.events} "
          f"(setup {time.perf_counter() - t0:.1f} s)")
    print(f"{'method':18s} {'episodes':>8s} {'success':>8s} {'sim s':>7s} {'wall s':>7s} {'in SUMO':>8s} "
          f"{'ep/s/core':>10s} {'sim/wall':>9s} {'ego-s/s':>8s} {'call s':>7s}")
    for name, factory in (("astar", AStarPlanner), ("replanning_astar", ReplanningAStar)):
        t1 = time.perf_counter()
        df = evaluate_closed_loop(world, factory, idx, seed=0)
        call = time.perf_counter() - t1
        (b,) = df.attrs["batches"]
        ego_seconds = float(np.nansum(df["travel_time_s"]))
        print(f"{name:18s} {len(df):8d} {df['success'].mean():8.2f} {b['sim_s']:7.0f} {b['wall_s']:7.2f} "
              f"{b['sumo_s'] / b['wall_s']:8.0%} {len(df) / b['wall_s']:10.2f} {b['sim_s'] / b['wall_s']:9.0f} "
              f"{ego_seconds / b['wall_s']:8.0f} {call:7.1f}")


if __name__ == "__main__":
    main()
