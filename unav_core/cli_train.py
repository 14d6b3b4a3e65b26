"""``unav train`` and ``unav evaluate``: one run of the study grid from the command line.

``unav train`` trains the grid's own ``train_eval`` run (:func:`unav_core.study.experiments.single_runs.train_spec`)
into the grid's run folder, so the notebooks pick the run up; a killed run resumes from its
checkpoint. ``--episodes`` other than the profile's and every ``--set section.field=value``
become the run's config overrides (and so a run folder of their own). ``unav evaluate RUN``
finds the run again from the spec recorded in its folder.

This module only parses and prints; the library is imported inside the commands (lazy), so
``unav --help`` starts without torch or SUMO.
"""

from __future__ import annotations

import argparse
import json
from typing import Any


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["ppo.learning_rate=1e-4", "sampler.kind=uniform"]`` → ``{"ppo.learning_rate": 1e-4, ...}``.

    Values are read as JSON (numbers, ``true``, ``null``, lists), anything else as a string.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: write section.field=value, e.g. --set ppo.learning_rate=1e-4")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out[key.strip()] = value
    return out


def cmd_train(args: argparse.Namespace) -> int:
    """``unav train``: train one method on one city (resumes a killed run), print its folder."""
    from .study.experiments.single_runs import record_spec, train_spec
    from .study.runs.kinds import train_method

    spec = train_spec(args.method, args.city, seed=args.seed, profile=args.profile, episodes=args.episodes,
                      overrides=parse_overrides(args.set))
    folder = record_spec(spec)
    result = train_method(spec, progress=True)
    success = float(result.log["success"].tail(100).mean())
    print(f"trained {spec.method} on {spec.city} (seed {spec.seed}, {result.episodes} episodes, "
          f"{result.env_steps} env steps; success over the last 100 training episodes {success:.2f})")
    print(f"run folder: {folder}")
    print(f"evaluate it with: unav evaluate {folder}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``unav evaluate``: held-out metrics of a trained run, per scenario, with 95% CIs."""
    from .study.experiments.single_runs import check_scenarios, evaluation_table, find_run, trained_learner
    from .study.runs.kinds import run_configs
    from .study.runs.worlds import get_study

    folder, spec = find_run(args.run)
    configs = run_configs(spec)
    scenarios = check_scenarios(args.scenario or spec.scenarios)
    learner = trained_learner(folder, spec, configs)
    study = get_study(spec.profile)
    print(f"{spec.method} on {spec.city}, seed {spec.seed} ({folder.name}); greedy policy, held-out tasks")
    print(evaluation_table(study.world(args.city or spec.city), learner.policy(greedy=True, seed=spec.seed),
                           scenarios, max_tasks=args.tasks or study.profile.n_eval_tasks, seed=spec.seed,
                           configs=configs).to_string(index=False))
    return 0


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate`` to the ``unav`` command's subparsers."""
    t = sub.add_parser("train", help="train one method on one city into the grid's run folder (resumable)")
    t.add_argument("--method", required=True, help="a learned method, e.g. proposed, ppo, sac, no_shaping")
    t.add_argument("--city", required=True, help="a city key, e.g. erbil (see `unav data list`)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--episodes", type=int, default=None, help="training episodes (default: the profile's)")
    t.add_argument("--profile", default="quick", help="profile that scales the run (smoke, quick, paper)")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, e.g. --set ppo.learning_rate=1e-4 (repeatable)")
    t.set_defaults(fn=cmd_train)
    e = sub.add_parser("evaluate", help="held-out metrics of a trained run, with 95%% confidence intervals")
    e.add_argument("run", help="run folder printed by `unav train` (or its name)")
    e.add_argument("--scenario", nargs="+", default=None, help="scenario keys (default: all six)")
    e.add_argument("--city", default=None, help="evaluate on another city (default: the training city)")
    e.add_argument("--tasks", type=int, default=None, help="held-out tasks per scenario (default: the profile's)")
    e.set_defaults(fn=cmd_evaluate)
