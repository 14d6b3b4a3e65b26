"""Closed-loop SUMO evaluation: one SUMO run per policy (before) against runs shared by all policies (after).

Usage: ``python benchmarks/bench_sumo_eval.py [--city erbil] [--profile quick] [--per-scenario 5]
[--workers 2] [--out benchmarks/results/bench_sumo_eval.json]``.

Builds the city's closed-loop world of ``--profile`` (``unav_core.sumo_eval.compare.closed_loop_world``:
the city within the profile's ``closed_loop_radius_m``, its SUMO traffic, events and tasks; cached)
and its held-out closed-loop tasks (``--per-scenario`` per scenario within the profile's
``closed_loop_window_s``), then drives five policies through them, as notebook 12 does with its
five methods: A*, replanning A*, and PPO (MLP), PPO-LSTM and SAC policies from 4-episode training
checkpoints (untrained weights: they cost what a trained network costs per decision, but wander,
mostly to the step limit, so their episodes are longer than a trained policy's). Two designs,
same tasks, same seed, ``--workers`` SUMO processes at a time, no progress cache:

* ``separate``: one :func:`~unav_core.sumo_eval.evaluate_closed_loop` call per policy (each
  policy's own SUMO runs: the design before the runs were shared);
* ``shared``: one call with all five policies, every SUMO run carrying the egos of all of them.

Printed and written to ``--out`` (JSON, with commit, date, CPU model, cores and load): per design the
end-to-end wall seconds, SUMO runs, summed simulated and in-child wall seconds, episodes, and per
policy its success rate and the share of episodes in which another ego led it (``ego_follow_pct``).
Timings are noisy on a shared machine: compare the rows of one run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from machine import describe, machine, results_path, write_results


def _policies(world, folder: Path) -> dict:
    """The five policy factories (planners, and learners from 4-episode checkpoints in ``folder``)."""
    from unav_core.agents.astar import AStarPlanner, ReplanningAStar
    from unav_core.agents.ppo import PPOConfig
    from unav_core.agents.sac import SACConfig
    from unav_core.agents.train import TrainConfig, train
    from unav_core.env import NavVectorEnv
    from unav_core.sumo_eval.policies import CheckpointPolicy

    policies = {"astar": AStarPlanner, "astar_replan": ReplanningAStar}
    for name, cfg in (("ppo", PPOConfig()), ("ppo_lstm", PPOConfig(use_lstm=True)), ("sac", SACConfig())):
        out = folder / name
        train(NavVectorEnv(4, world=world), cfg, config=TrainConfig(total_episodes=4), out_dir=out)
        policies[name] = CheckpointPolicy(out / "checkpoint.pt", cfg, seed=0)
    return policies


def _summary(frames: list, wall: float) -> dict:
    import pandas as pd

    df = pd.concat(frames, ignore_index=True)
    batches = [b for f in frames for b in f.attrs["batches"]]
    per_policy = {str(p): {"episodes": int(len(g)), "success_pct": 100.0 * float(g["success"].mean()),
                           "ego_follow_pct": 100.0 * float((g["ego_follow_s"] > 0).mean())}
                  for p, g in df.groupby("policy", sort=False)}
    return {"wall_s": wall, "sumo_runs": len(batches), "episodes": int(len(df)),
            "sim_s": float(sum(b["sim_s"] for b in batches)), "run_wall_s": float(sum(b["wall_s"] for b in batches)),
            "policies": per_policy}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--city", default="erbil")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--per-scenario", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=results_path("bench_sumo_eval"))
    args = parser.parse_args()
    info = machine()
    print(describe(info), flush=True)

    from unav_core.config import get_profile
    from unav_core.sumo_eval import demand_routes, evaluate_closed_loop
    from unav_core.sumo_eval.compare import closed_loop_tasks, closed_loop_world
    from unav_core.traffic import TrafficConfig, sumo_network

    prof = get_profile(args.profile)
    t0 = time.perf_counter()
    world = closed_loop_world(args.city, args.profile)
    idx = closed_loop_tasks(world.tasks, per_scenario=args.per_scenario, window_s=prof.closed_loop_window_s)
    with tempfile.TemporaryDirectory() as tmp:
        policies = _policies(world, Path(tmp))
        net = sumo_network(world.graph)
        for series in world.traffic:  # the background demand, regenerated once and cached
            demand_routes(net, series, config=TrafficConfig())
        setup = time.perf_counter() - t0
        print(f"{args.city} ({args.profile}): {world.graph.n_nodes} nodes, {len(idx)} tasks x {len(policies)} "
              f"policies, workers {args.workers} (setup {setup:.0f} s)")
        results = {}
        for design in ("separate", "shared"):
            t1 = time.perf_counter()
            if design == "separate":
                frames = [evaluate_closed_loop(world, {name: f}, idx, seed=0, workers=args.workers)
                          for name, f in policies.items()]
            else:
                frames = [evaluate_closed_loop(world, policies, idx, seed=0, workers=args.workers)]
            results[design] = _summary(frames, time.perf_counter() - t1)
            print(f"{design}: {results[design]['wall_s']:.1f} s", flush=True)
    print(f"{'design':9s} {'wall s':>7s} {'runs':>5s} {'episodes':>8s} {'sim s':>8s} {'run wall s':>10s}  "
          "success % / ego-follow % per policy")
    for design, r in results.items():
        pol = ", ".join(f"{p} {v['success_pct']:.0f}/{v['ego_follow_pct']:.0f}" for p, v in r["policies"].items())
        print(f"{design:9s} {r['wall_s']:7.1f} {r['sumo_runs']:5d} {r['episodes']:8d} {r['sim_s']:8.0f} "
              f"{r['run_wall_s']:10.1f}  {pol}")
    speedup = results["separate"]["wall_s"] / results["shared"]["wall_s"]
    print(f"shared runs: {speedup:.2f}x faster end to end")
    report = {"benchmark": "bench_sumo_eval", "commit": info["commit"], "date": info["date"],
              "cpu_model": info["cpu"], "cores": info["cores"], "load_average_1min": info["load_average_1min"],
              "city": args.city, "profile": args.profile, "tasks": int(len(idx)),
              "tasks_per_scenario": args.per_scenario, "workers": args.workers, "policies": list(policies),
              "setup_s": setup, "designs": results, "speedup": speedup}
    write_results(args.out, report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
