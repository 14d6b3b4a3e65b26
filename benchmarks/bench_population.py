"""Population training against solo runs: aggregate env-steps/s of S members in one learner.

For each learner that supports populations (discrete SAC), trains S seeds once as S solo
learners one after another and once as one population of S members (each member with the
same envs per member as a solo run), on one world and one thread, and prints the aggregate
env-steps/s (env steps + updates, as ``train`` runs them, after the replay warm-up) and the
ratio population ÷ solo. Both are measured in the same run; the machine's load average is
recorded because other work on the machine disturbs absolute rates more than ratios.
Results go to ``benchmarks/results/bench_population.json`` (commit, date, CPU model).

Usage::

    .venv/bin/python benchmarks/bench_population.py [--city erbil] [--radius-m 800] [--members 5]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from bench_train import machine

from unav_core.agents.sac import SAC, SACConfig
from unav_core.cache import atomic_path
from unav_core.env import NavVectorEnv
from unav_core.env.multi import MultiWorldVectorEnv
from unav_core.tasks.curriculum import UniformSampler
from unav_core.world_building import load_world

RESULTS = Path(__file__).parent / "results" / "bench_population.json"


def _member_env(world, n: int) -> NavVectorEnv:
    return NavVectorEnv(n, world=world, sampler=UniformSampler(world.tasks.indices(split="train")))


def steps_per_second(world, seeds: tuple[int, ...], n_per_member: int, config: SACConfig, rounds: int) -> float:
    """Aggregate env-steps/s of one learner holding ``seeds`` as members, after its replay warm-up."""
    env = MultiWorldVectorEnv([_member_env(world, n_per_member) for _ in seeds])
    learner = SAC(env.single_observation_space, env.num_envs, config=config, seed=seeds)
    obs, _ = env.reset(seed=list(seeds))
    learner.start(obs)
    while learner.replay.size < config.learning_starts:  # warm-up: no gradient steps yet
        learner.collect(env)
    t0 = time.perf_counter()
    for _ in range(rounds):
        learner.collect(env)
        learner.update()
    return rounds * config.rollout_steps * env.num_envs / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--city", default="erbil")
    parser.add_argument("--radius-m", type=float, default=800.0)
    parser.add_argument("--members", type=int, default=5)
    parser.add_argument("--num-envs", type=int, default=64, help="envs per member (the profiles' 64)")
    parser.add_argument("--rounds", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    world = load_world(args.city, radius_m=args.radius_m, profile="smoke")
    config = SACConfig()
    seeds = tuple(range(args.members))
    solo_seconds = sum(1.0 / steps_per_second(world, (s,), args.num_envs, config, args.rounds) for s in seeds)
    solo = len(seeds) / solo_seconds  # S solo runs one after another: aggregate steps / total time
    population = steps_per_second(world, seeds, args.num_envs, config, args.rounds)
    results = {
        "machine": {**machine(), "load_average": os.getloadavg()},
        "world": {"city": args.city, "radius_m": args.radius_m, "profile": "smoke"},
        "sac": {"members": args.members, "envs_per_member": args.num_envs, "rounds": args.rounds,
                "gradient_steps_per_round": config.gradient_steps, "batch_size": config.batch_size,
                "solo_env_steps_per_s": round(solo, 1), "population_env_steps_per_s": round(population, 1),
                "ratio": round(population / solo, 3)},
    }
    print(json.dumps(results, indent=2))
    with atomic_path(RESULTS) as tmp:
        tmp.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
