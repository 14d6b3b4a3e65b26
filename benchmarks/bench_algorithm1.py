"""Algorithm 1 as an episode-synchronous population: its cost per learner, against solo runs and the engineered model.

On one city world of a profile (``--profile``, default smoke: the world the smoke study trains on) and
one torch thread, each learner configured exactly as the study configures its method's runs
(:func:`~unav_core.study.runs.kinds.run_configs`, :func:`~unav_core.study.runs.kinds.training_env`: the Proposed
Method as written trains as Algorithm 1, one env per run), the script trains for ``--episodes`` episodes
per run and reports microseconds of wall time per env step per learner (all members' env steps over the
unit's wall time) for

* ``as_written_solo``: ``--members`` as-written runs of one env each, one after another;
* ``as_written_population``: the same runs as one episode-synchronous population (the grid's unit);
* ``engineered_population``, ``sac_population``: the engineered model's and SAC's runs as the grid
  trains them (one population of their seeds, the profile's ``num_envs`` envs each);

the ratios the issue sets targets for, measured in this one run — solo ÷ population (target ≥ 5×) and
as-written population ÷ engineered population (target ≤ 1.5×) — and the aten operations per gradient
step of the as-written update (``torch.profiler`` over a few updates after warm-up): per member's
gradient step alone and per batched gradient step of the population. Results, with the machine record
of ``machine.py`` (commit, date, CPU model, cores, load), go to ``benchmarks/results/bench_algorithm1.json``
and into the ``algorithm_1`` section of ``benchmarks/results/bench_train.json``.

Usage::

    .venv/bin/python benchmarks/bench_algorithm1.py [--profile smoke] [--city erbil] [--members 3] [--episodes 300]
        [--population-sizes 3 9]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from machine import describe, machine, results_path, write_results
from torch.profiler import ProfilerActivity, profile

from unav_core.agents.train import LearnerConfig, Member, make_learner, train_population
from unav_core.env.multi import MultiWorldVectorEnv
from unav_core.study.registry.spec import RunSpec
from unav_core.study.runs.kinds import probe_members, run_configs

RESULTS, TRAIN_RESULTS = results_path("bench_algorithm1"), results_path("bench_train")
TARGETS = {"solo_over_population": 5.0, "as_written_over_engineered": 1.5}
"""The issue's targets: a population ≥ 5× as fast per learner as solo one-env runs; the as-written
model ≤ 1.5× the engineered model's cost per env step per learner."""


def _members(method: str, city: str, seeds: Sequence[int], profile: str, episodes: int
             ) -> tuple[list[Member], LearnerConfig]:
    """The runs ``method`` trains on ``city`` for ``seeds``, as the study builds them, cut to ``episodes``."""
    specs = [RunSpec("train_eval", method, city, seed, profile=profile) for seed in seeds]
    members = probe_members(specs, total_episodes=episodes, snapshot_episodes=(), eval_every_episodes=0,
                            progress=False)
    return members, run_configs(specs[0]).learner


def us_per_env_step(units: Sequence[Sequence[Member]], learner: LearnerConfig) -> dict[str, float]:
    """Train ``units`` one after another (each a population of its members); µs of wall time per env step
    of all their members together, and the mean steps per episode."""
    started, steps, episodes = time.perf_counter(), 0, 0
    for unit in units:
        results = train_population(list(unit), learner)
        steps += sum(r.env_steps for r in results)
        episodes += sum(r.episodes for r in results)
    wall = time.perf_counter() - started
    return {"us_per_env_step": round(wall / steps * 1e6, 1), "wall_s": round(wall, 2), "env_steps": steps,
            "steps_per_episode": round(steps / episodes, 1)}


def ops_per_gradient_step(members: Sequence[Member], learner: LearnerConfig, *, warmup: int = 3,
                          updates: int = 5) -> dict[str, float]:
    """aten operations of the episode schedule's update, per member's gradient step and per batched step
    (one ``_fused_adam_`` call), over ``updates`` rounds after ``warmup`` (``torch.profiler``)."""
    envs = [m.env for m in members]
    env = envs[0] if len(envs) == 1 else MultiWorldVectorEnv(envs)
    seeds = [m.config.seed for m in members]
    ppo = make_learner(learner, env, seed=seeds[0] if len(seeds) == 1 else seeds)
    ppo.start(env.reset(seed=seeds[0] if len(seeds) == 1 else seeds)[0])
    for _ in range(warmup):
        ppo.collect(env)
        ppo.update()
    ops = member_steps = batched_steps = 0
    for _ in range(updates):
        ppo.collect(env)
        before = sum(ppo.optimizer.row_steps)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            ppo.update()
        events = prof.key_averages()
        ops += sum(e.count for e in events if e.key.startswith("aten::"))
        batched_steps += sum(e.count for e in events if e.key == "aten::_fused_adam_")
        member_steps += sum(ppo.optimizer.row_steps) - before
    return {"aten_ops_per_member_gradient_step": round(ops / member_steps, 1),
            "aten_ops_per_batched_gradient_step": round(ops / batched_steps, 1),
            "member_gradient_steps": member_steps, "batched_gradient_steps": batched_steps}


def population_scaling(sizes: Sequence[int], *, profile: str, city: str, episodes: int) -> dict[str, Any]:
    """The as-written model's µs per env step per learner as one population of each size in ``sizes``
    (seeds 0 .. size − 1): whether a larger population (cities × seeds, not only seeds) pays."""
    out = {}
    for size in sizes:
        runs, learner = _members("proposed", city, tuple(range(size)), profile, episodes)
        figures = us_per_env_step([runs], learner)
        out[str(size)] = figures
        print(f"population of {size:2d}: {figures['us_per_env_step']:8.1f} us per env step per learner", flush=True)
    return out


def algorithm1_figures(*, profile: str = "smoke", city: str = "erbil", members: int = 3,
                       episodes: int = 300) -> dict[str, Any]:
    """Every figure of the module docstring, printed as it is measured (one torch thread, restored after)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    seeds = tuple(range(members))
    out: dict[str, Any] = {"profile": profile, "city": city, "members": members, "episodes_per_run": episodes,
                           "targets": TARGETS}
    try:
        runs, learner = _members("proposed", city, seeds, profile, episodes)
        out["as_written_solo"] = us_per_env_step([[m] for m in runs], learner)
        runs, _ = _members("proposed", city, seeds, profile, episodes)
        out["as_written_population"] = us_per_env_step([runs], learner)
        for key, method in (("engineered_population", "proposed_engineered"), ("sac_population", "sac")):
            runs, config = _members(method, city, seeds, profile, episodes)
            out[key] = us_per_env_step([runs], config)
        for key in ("as_written_solo", "as_written_population", "engineered_population", "sac_population"):
            print(f"{key:24s} {out[key]['us_per_env_step']:8.1f} us per env step per learner "
                  f"({out[key]['steps_per_episode']} steps per episode)", flush=True)
        solo, pop = out["as_written_solo"]["us_per_env_step"], out["as_written_population"]["us_per_env_step"]
        eng = out["engineered_population"]["us_per_env_step"]
        out["ratios"] = {"solo_over_population": round(solo / pop, 2),
                         "as_written_over_engineered": round(pop / eng, 2)}
        out["meets_targets"] = {"solo_over_population": solo / pop >= TARGETS["solo_over_population"],
                                "as_written_over_engineered": pop / eng <= TARGETS["as_written_over_engineered"]}
        print(f"solo / population {solo / pop:.2f}x (target >= {TARGETS['solo_over_population']}x); as-written / "
              f"engineered {pop / eng:.2f}x (target <= {TARGETS['as_written_over_engineered']}x)", flush=True)
        out["ops"] = {}
        for key, size in (("solo", 1), ("population", members)):
            runs, learner = _members("proposed", city, seeds[:size], profile, episodes)
            out["ops"][key] = ops_per_gradient_step(runs, learner)
            print(f"aten ops per gradient step, {key}: {out['ops'][key]['aten_ops_per_member_gradient_step']:.0f} per "
                  f"member, {out['ops'][key]['aten_ops_per_batched_gradient_step']:.0f} per batched step", flush=True)
    finally:
        torch.set_num_threads(before)
    return out


def _merge_into(path: Path, key: str, section: dict[str, Any]) -> None:
    """Put ``section`` under ``key`` of the JSON results at ``path`` (its other sections kept)."""
    results = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    write_results(path, results | {key: section})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="smoke", help="the profile whose world and settings are measured")
    parser.add_argument("--city", default="erbil")
    parser.add_argument("--members", type=int, default=3, help="runs per unit (the quick profile's seeds: 3)")
    parser.add_argument("--episodes", type=int, default=300, help="training episodes of each run")
    parser.add_argument("--population-sizes", type=int, nargs="*", default=[],
                        help="also time the as-written population at these sizes (e.g. 3 9: the quick profile's "
                             "seeds of one city, and of all three cities)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON file for the figures")
    args = parser.parse_args()
    info = machine()
    print(describe(info), flush=True)
    figures = algorithm1_figures(profile=args.profile, city=args.city, members=args.members, episodes=args.episodes)
    if args.population_sizes:
        torch.set_num_threads(1)
        figures["population_sizes"] = population_scaling(args.population_sizes, profile=args.profile, city=args.city,
                                                         episodes=args.episodes)
    section = {"machine": info, **figures}
    write_results(args.out, section)
    if args.out == RESULTS:
        _merge_into(TRAIN_RESULTS, "algorithm_1", section)
    print(f"wrote {args.out}" + (f" and the algorithm_1 section of {TRAIN_RESULTS}" if args.out == RESULTS else ""))


if __name__ == "__main__":
    main()
