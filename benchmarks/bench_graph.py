"""Cold build and warm (cache) load time of each available city's study graph.

Usage: ``python benchmarks/bench_graph.py [--repeat 5]``. The cold build runs in a fresh
cache folder so nothing earlier is reused; the warm load is the best of ``--repeat`` loads.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from machine import describe, machine

from unav_core.maps.cities import CITIES
from unav_core.maps.sources import NoDataError, find_source


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(describe(machine()), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["UNAV_CACHE_DIR"] = tmp
        from unav_core.maps.graph import load_city_graph

        print(f"{'city':10s} {'nodes':>7s} {'edges':>7s} {'cold build s':>13s} {'warm load ms':>13s} {'ratio':>7s}")
        for city in CITIES:
            try:
                find_source(city)
            except NoDataError:
                print(f"{city.key:10s} no data on this machine")
                continue
            t0 = time.perf_counter()
            graph, _ = load_city_graph(city)
            cold = time.perf_counter() - t0
            warm = min(_timed(load_city_graph, city) for _ in range(args.repeat))
            print(f"{city.key:10s} {graph.n_nodes:7d} {graph.n_edges:7d} {cold:13.2f} {warm * 1e3:13.1f} "
                  f"{cold / warm:7.0f}x")


def _timed(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
