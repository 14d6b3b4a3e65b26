"""The grid's executors on the same 8 short runs: the local pool and Ray, at 1 and 2 workers.

Each run trains a small torch MLP (one thread, fixed number of steps, seeded by the run), so a
run's work does not depend on the executor. Every configuration starts from an empty result
store. For each it prints the wall time, the speed-up over the same executor with one worker,
the overhead per run: (wall time x workers - the runs' own seconds, as measured inside the
workers) / runs, i.e. worker start-up, imports, shipping specs and results, storing them and
idle slots; and the CPU seconds each run got, which fall below its wall seconds when the cores
are busy with other work. Ray's start-up (``ray.init``) is timed apart: a cluster pays it
once, not per grid.

Targets: Ray with 2 workers >= 1.8x Ray with 1; overhead per run <= 1 s. The
machine may be shared: the load average at the start is recorded with the results.

Writes ``benchmarks/results/bench_grid.json`` (the machine record of ``machine.py``: commit, date, CPU
model, cores, load; then the rows).

Usage::

    .venv/bin/python benchmarks/bench_grid.py [--runs 8] [--steps 400]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
from machine import describe, machine, results_path, write_results

from unav_core.study.grid.runner import result_path, run_grid
from unav_core.study.registry.spec import RunSpec

RESULTS = results_path("bench_grid")


def short_run(spec: RunSpec) -> dict:
    """Train a 64-256-256-8 MLP with Adam for ``spec.overrides["steps"]`` steps on seeded data;
    returns the final loss and the CPU seconds the run got (below its wall time on busy cores)."""
    import torch

    cpu0 = time.process_time()
    torch.manual_seed(spec.seed)
    net = torch.nn.Sequential(torch.nn.Linear(64, 256), torch.nn.Tanh(), torch.nn.Linear(256, 256),
                              torch.nn.Tanh(), torch.nn.Linear(256, 8))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x, y = torch.randn(256, 64), torch.randn(256, 8)
    for _ in range(int(spec.overrides["steps"])):
        loss = torch.nn.functional.mse_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return {"final_loss": loss.item(), "cpu_s": time.process_time() - cpu0}


def measure(specs: list[RunSpec], executor: str, workers: int) -> dict:
    """Run ``specs`` into an empty result store; wall time and the runs' own seconds."""
    with tempfile.TemporaryDirectory(prefix="bench_grid_") as cache:
        os.environ["UNAV_CACHE_DIR"] = cache
        t0 = time.perf_counter()
        report = run_grid(specs, short_run, workers=workers, executor=executor, progress=False)
        wall = time.perf_counter() - t0
        report.raise_on_failure()
        run_s = sum(json.loads(pq.read_schema(result_path(key)).metadata[b"unav_spec"])["seconds"]
                    for key in report.computed)
        cpu_s = sum(pd.read_parquet(result_path(key))["cpu_s"].item() for key in report.computed)
    n = len(specs)
    overhead = (wall * workers - run_s) / n
    print(f"{executor:5s} {workers} worker(s): {wall:6.2f} s wall, runs {run_s / n:5.2f} s each "
          f"({cpu_s / n:4.2f} s of CPU), overhead {overhead:5.2f} s per run", flush=True)
    return {"executor": executor, "workers": workers, "wall_s": round(wall, 3), "mean_run_s": round(run_s / n, 3),
            "mean_run_cpu_s": round(cpu_s / n, 3), "overhead_per_run_s": round(overhead, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=400, help="training steps of each run")
    args = parser.parse_args()
    import ray
    import torch

    torch.set_num_threads(1)  # the in-process baseline (local, 1 worker) gets one thread like the workers

    info = machine()
    print(describe(info), flush=True)
    specs = [RunSpec("plan_eval", "astar", "erbil", seed, (), "smoke", {"steps": args.steps})
             for seed in range(args.runs)]
    rows = [measure(specs, "local", 1), measure(specs, "local", 2)]
    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(Path(__file__).resolve().parent)}})
    ray_start_s = time.perf_counter() - t0
    print(f"ray.init: {ray_start_s:.1f} s", flush=True)
    rows += [measure(specs, "ray", 1), measure(specs, "ray", 2)]
    ray.shutdown()
    wall = {(r["executor"], r["workers"]): r["wall_s"] for r in rows}
    speedup = {ex: round(wall[ex, 1] / wall[ex, 2], 2) for ex in ("local", "ray")}
    worst = max(r["overhead_per_run_s"] for r in rows)
    print(f"speed-up 2 vs 1 worker: local {speedup['local']:.2f}x, ray {speedup['ray']:.2f}x (target >= 1.8x); "
          f"worst overhead per run {worst:.2f} s (target <= 1 s)")
    result = {**info, "runs": args.runs, "steps": args.steps, "ray_init_s": round(ray_start_s, 2),
              "rows": rows, "speedup_2_vs_1": speedup, "worst_overhead_per_run_s": worst}
    write_results(RESULTS, result)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
