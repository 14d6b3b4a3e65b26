"""Population training against solo runs: aggregate env-steps/s of S members in one learner.

For each named learner configuration of :data:`CONFIGS` (discrete SAC; LSTM-PPO at the engineered
minibatch, the default rollout schedule's 64 sequences × 8 steps; LSTM-PPO at 64-transition
minibatches, 8 sequences × 8 steps), trains S seeds once as S solo learners one after another and
once as one population of S members (each member with the same envs as a solo run, the env reset
and the learner built as ``train_population`` does), on one world and one thread, and reports the
aggregate env-steps/s (rollouts + updates, after SAC's replay warm-up and one warm-up round), the
ratio population ÷ solo and the issue's target for it (≥ 1.4× at the engineered minibatch, ≥ 1.7×
at 64-transition minibatches, which SAC's minibatches of 64 transitions are too). Algorithm 1's
episode schedule has its own measurement (``bench_algorithm1.py``). Both rates of a configuration are
measured in the same run; the machine's load
average is recorded because other work on the machine disturbs absolute rates more than ratios.
This script owns the population figures: its world (Erbil within 800 m, the smoke profile's tasks),
sizes and configurations are the measurement. Results go to ``benchmarks/results/bench_population.json``
(with the machine record of ``machine.py``: commit, date, CPU model, cores, load);
``bench_train.py`` runs the same measurement (:func:`population_figures`, its defaults) and records it
under ``populations`` in ``bench_train.json``.

Usage::

    .venv/bin/python benchmarks/bench_population.py [--city erbil] [--radius-m 800] [--members 5]
        [--num-envs 64] [--env-steps 19200] [--configs sac ppo_lstm_engineered_minibatch ...] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from machine import describe, machine, results_path, write_results

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.agents.train import LearnerConfig, make_learner
from unav_core.env import NavVectorEnv
from unav_core.env.multi import MultiWorldVectorEnv
from unav_core.tasks.curriculum import UniformSampler
from unav_core.world_building import load_world

RESULTS = results_path("bench_population")

CONFIGS: dict[str, tuple[LearnerConfig, float]] = {
    "sac": (SACConfig(), 1.7),
    "ppo_lstm_engineered_minibatch": (PPOConfig(), 1.4),
    "ppo_lstm_64_transition_minibatch": (PPOConfig(batch_size=8, bptt_steps=8), 1.7),
}
"""Name -> (learner configuration, target ratio population ÷ solo): SAC (minibatches of 64
transitions), LSTM-PPO's default rollout schedule (64 sequences × 8 steps per minibatch) and
LSTM-PPO with 64-transition minibatches (8 sequences × 8 steps)."""

ENVS_PER_MEMBER = 64
"""Envs per member (and per solo run): the profiles' ``num_envs``."""

CITY, RADIUS_M, PROFILE = "erbil", 800.0, "smoke"
"""The measurement's world: the city, cropped to this radius, with the profile's tasks."""

MEMBERS, ENV_STEPS = 5, 19_200
"""Members of each population (and solo runs compared), and env steps per member in each timed measurement."""


def _member_env(world, n: int) -> NavVectorEnv:
    return NavVectorEnv(n, world=world, sampler=UniformSampler(world.tasks.indices(split="train")))


def steps_per_second(world, seeds: Sequence[int], n_per_member: int, config: LearnerConfig, env_steps: int
                     ) -> tuple[float, int]:
    """Aggregate env-steps/s of one learner holding ``seeds`` as members (one seed: a solo learner on its
    own env), over rounds of ``collect`` + ``update`` making about ``env_steps`` env steps per member
    after SAC's replay warm-up and one warm-up round; and the number of rounds timed."""
    envs = [_member_env(world, n_per_member) for _ in seeds]
    env = envs[0] if len(envs) == 1 else MultiWorldVectorEnv(envs)
    learner = make_learner(config, env, seed=seeds[0] if len(seeds) == 1 else list(seeds))
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    learner.start(obs[0] if len(obs) == 1 else {k: np.concatenate([o[k] for o in obs]) for k in obs[0]})
    while isinstance(config, SACConfig) and learner.replay.size < config.learning_starts:
        learner.collect(env)  # warm-up: no gradient steps yet
    learner.collect(env)
    learner.update()
    rounds = max(1, math.ceil(env_steps / (config.rollout_steps * n_per_member)))
    t0 = time.perf_counter()
    for _ in range(rounds):
        learner.collect(env)
        learner.update()
    return rounds * config.rollout_steps * env.num_envs / (time.perf_counter() - t0), rounds


def bench_config(world, config: LearnerConfig, target: float, *, members: int, num_envs: int,
                 env_steps: int) -> dict[str, Any]:
    """One configuration: ``members`` solo learners one after another against one population of as many
    members (aggregate env-steps/s, ratio, target)."""
    seeds = tuple(range(members))
    solo_runs = [steps_per_second(world, (s,), num_envs, config, env_steps) for s in seeds]
    solo = len(seeds) / sum(1.0 / rate for rate, _ in solo_runs)  # one after another: aggregate steps / total time
    population, rounds = steps_per_second(world, seeds, num_envs, config, env_steps)
    return {"solo_env_steps_per_s": round(solo, 1), "population_env_steps_per_s": round(population, 1),
            "ratio": round(population / solo, 3), "target": target, "meets_target": population / solo >= target,
            "rounds": rounds, "env_steps_per_round_per_member": config.rollout_steps * num_envs,
            "learner": type(config).__name__, "batch_size": config.batch_size,
            **({"bptt_steps": config.bptt_steps, "schedule": config.schedule} if isinstance(config, PPOConfig)
               else {"gradient_steps_per_round": config.gradient_steps})}


def bench_populations(world, names: Sequence[str] = tuple(CONFIGS), *, members: int = MEMBERS,
                      num_envs: int = ENVS_PER_MEMBER, env_steps: int = ENV_STEPS) -> dict[str, dict[str, Any]]:
    """:func:`bench_config` of each named configuration of :data:`CONFIGS`, printed as it finishes
    (one torch thread; the caller's thread count is restored)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    out = {}
    try:
        for name in names:
            config, target = CONFIGS[name]
            out[name] = r = bench_config(world, config, target, members=members, num_envs=num_envs,
                                         env_steps=env_steps)
            print(f"population {name:34s} solo {r['solo_env_steps_per_s']:8.0f} env-steps/s, {members} members "
                  f"{r['population_env_steps_per_s']:8.0f}: {r['ratio']:.2f}x (target {target}x), "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    finally:
        torch.set_num_threads(before)
    return out


def population_figures(names: Sequence[str] = tuple(CONFIGS), *, city: str = CITY, radius_m: float = RADIUS_M,
                       members: int = MEMBERS, num_envs: int = ENVS_PER_MEMBER, env_steps: int = ENV_STEPS
                       ) -> dict[str, Any]:
    """The measurement as ``bench_population.json`` records it, less the machine: the world and sizes,
    and :func:`bench_populations` on that world under ``configs``."""
    world = load_world(city, radius_m=radius_m, profile=PROFILE)
    return {"world": {"city": city, "radius_m": radius_m, "profile": PROFILE}, "members": members,
            "envs_per_member": num_envs, "env_steps_per_member": env_steps,
            "configs": bench_populations(world, names, members=members, num_envs=num_envs, env_steps=env_steps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--city", default=CITY)
    parser.add_argument("--radius-m", type=float, default=RADIUS_M)
    parser.add_argument("--members", type=int, default=MEMBERS)
    parser.add_argument("--num-envs", type=int, default=ENVS_PER_MEMBER, help="envs per member (the profiles' 64)")
    parser.add_argument("--env-steps", type=int, default=ENV_STEPS,
                        help="env steps per member in each timed measurement (whole rounds, at least one)")
    parser.add_argument("--configs", nargs="+", choices=tuple(CONFIGS), default=tuple(CONFIGS))
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON file for the figures")
    args = parser.parse_args()
    info = machine()
    print(describe(info), flush=True)
    figures = population_figures(args.configs, city=args.city, radius_m=args.radius_m, members=args.members,
                                 num_envs=args.num_envs, env_steps=args.env_steps)
    results = {"machine": {**info, "load_average": os.getloadavg()}, **figures}
    print(json.dumps(results, indent=2))
    write_results(args.out, results)


if __name__ == "__main__":
    main()
