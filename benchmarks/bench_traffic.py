"""Time to build each city's SUMO network and to simulate each demand level with libsumo.

Usage: ``python benchmarks/bench_traffic.py [--cities baghdad erbil mosul] [--sim-seconds 3600]
[--levels offpeak peak] [--radius 5000] [--workers 1] [--microscopic] [--keep-cache]``.

Per city: netconvert + mapping seconds, coverage; per level: demand generation seconds
(randomTrips + duarouter), libsumo wall seconds, simulated-to-wall ratio, steps/s, mean
vehicles running, vehicles inserted, teleports, network speed ratio and travel-time index
(the calibration figures of :class:`~unav_core.traffic.TrafficConfig`). By default a fresh
cache folder is used so everything is really built and simulated; ``--keep-cache`` reuses
the normal cache (then cached entries report the timings of the run that built them).
Target: a city's traffic data in <= 5 minutes on one core.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from machine import describe, machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cities", nargs="+", default=["baghdad", "erbil", "mosul"])
    parser.add_argument("--levels", nargs="+", default=["offpeak", "peak"])
    parser.add_argument("--sim-seconds", type=float, default=3600.0)
    parser.add_argument("--radius", type=float, default=None, help="study radius in m (default: city core)")
    parser.add_argument("--workers", type=int, default=1, help="SUMO runs at a time")
    parser.add_argument("--microscopic", action="store_true", help="SUMO's microscopic model (default: mesoscopic)")
    parser.add_argument("--keep-cache", action="store_true")
    args = parser.parse_args()
    print(describe(machine()), flush=True)
    if not args.keep_cache:
        os.environ["UNAV_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_traffic-")

    from unav_core.maps.graph import load_city_graph
    from unav_core.traffic import TrafficConfig, load_traffic_many, sumo_network, traffic_summary

    config = TrafficConfig(mesoscopic=not args.microscopic)
    graphs = [load_city_graph(c, radius_m=args.radius)[0] for c in args.cities]
    print(f"cache {os.environ.get('UNAV_CACHE_DIR', 'data/cache')}, {args.sim_seconds:g} s recorded after "
          f"{config.warmup_s:g} s warm-up, {'microscopic' if args.microscopic else 'mesoscopic'}, "
          f"{args.workers} worker(s), {os.cpu_count()} CPUs")
    for g in graphs:
        t0 = time.perf_counter()
        net = sumo_network(g, config=config)
        print(f"{g.city:8s} network: {time.perf_counter() - t0:6.1f} s wall (build {net.build_seconds:.1f} s), "
              f"{net.n_sumo_edges} SUMO edges, {net.n_junctions} junctions, {net.lane_km:.0f} lane-km, "
              f"coverage {net.coverage_count:.1%} of edges / {net.coverage_length:.1%} of length")
    t0 = time.perf_counter()
    series = load_traffic_many(graphs, levels=args.levels, config=config, sim_seconds=args.sim_seconds,
                               seed=0, workers=args.workers)
    total = time.perf_counter() - t0
    for g in graphs:
        net = sumo_network(g, config=config)
        for level in args.levels:
            s = series[(g.city, level)]
            row, m = traffic_summary(g, net, s), s.meta
            sim_total = m["warmup_s"] + m["sim_seconds"]
            print(f"{g.city:8s} {level:8s} demand {m['demand_s']:6.1f} s | sim {m['sim_wall_s']:7.1f} s wall, "
                  f"{sim_total / m['sim_wall_s']:5.1f}x real time, {m['steps_per_s']:6.1f} steps/s, "
                  f"{m['mean_running']:6.0f} vehicles running, {m['inserted']} inserted, "
                  f"{m['teleports']} teleports | speed ratio {row['speed_ratio']:.3f}, "
                  f"travel-time index {row['travel_time_index']:.2f}, trip speed {row['trip_speed_kmh']:.1f} km/h")
    print(f"all runs: {total:.1f} s wall")


if __name__ == "__main__":
    main()
