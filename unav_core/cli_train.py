"""``unav train`` and ``unav evaluate``: one run of the study grid from the command line.

``unav train`` builds the same :class:`~unav_core.study.grid.RunSpec` the grid builds for a
``train_eval`` run, so it trains into the grid's run folder (:func:`~unav_core.study.runs.train_dir`)
and the notebooks pick the run up; a killed run resumes from its checkpoint. ``--episodes``
other than the profile's and every ``--set section.field=value`` become
:attr:`RunSpec.overrides` (and so a run folder of their own). ``spec.json`` in the run folder
records the spec, which is how ``unav evaluate RUN`` finds the run again.

The library is imported inside the commands (lazy), so ``unav --help`` starts without torch or SUMO.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .cache import atomic_write_text, cache_dir
from .study.grid import RunSpec
from .study.stats import format_interval, proportion_ci, stratified_bootstrap_ci

SPEC_FILE = "spec.json"
"""Name of the file in a run folder that records its :class:`RunSpec`."""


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


def train_spec(method: str, city: str, *, seed: int, profile: str, episodes: int | None,
               overrides: dict[str, Any]) -> RunSpec:
    """The grid's ``train_eval`` spec of ``method`` on ``city``, with ``episodes`` and ``overrides``.

    Raises
    ------
    ValueError
        For an unknown method, city, profile or override key, a planner (nothing to train) or
        ``--episodes`` given twice.
    """
    from .study.methods import get_method
    from .study.runs import run_configs
    from .study.worlds import get_study

    learned = get_method(get_method(method).trained_as)
    if not learned.learned:
        raise ValueError(f"method {method!r} is a planner: there is nothing to train (learned methods: "
                         f"{', '.join(_learned_methods())})")
    study = get_study(profile)
    overrides = dict(overrides)
    if episodes is not None:
        if "train.total_episodes" in overrides:
            raise ValueError("give the number of episodes once: --episodes or --set train.total_episodes")
        if episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {episodes}")
        if episodes != study.profile.train_episodes:  # the profile's own length keeps the grid's run folder
            overrides["train.total_episodes"] = episodes
    spec = RunSpec("train_eval", learned.key, city, int(seed), study.scenario_keys, study.name, overrides)
    if spec.city not in study.cities:
        why = study.no_data.get(spec.city, f"not in the {study.name!r} profile")
        raise ValueError(f"city {spec.city!r} has no road data here ({why}); cities with data: "
                         f"{', '.join(study.cities)}")
    run_configs(spec)  # every override key and value checked before anything is built
    return spec


def _learned_methods() -> list[str]:
    from .study.methods import METHODS

    return [k for k, m in METHODS.items() if m.learned]


def find_run(run: str) -> tuple[Path, RunSpec]:
    """The folder and spec of ``run``: a run folder printed by ``unav train``, or its name (the run key)."""
    folder = Path(run)
    if not (folder / SPEC_FILE).is_file():
        folder = cache_dir("train") / run
    path = folder / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"no run {run!r}: expected a run folder printed by `unav train` (holding {SPEC_FILE}) "
                         f"or the name of one under {cache_dir('train')}")
    return folder, RunSpec(**json.loads(path.read_text()))


def cmd_train(args: argparse.Namespace) -> int:
    """``unav train``: train one method on one city (resumes a killed run), print its folder."""
    from .study.runs import train_dir, train_method

    spec = train_spec(args.method, args.city, seed=args.seed, profile=args.profile, episodes=args.episodes,
                      overrides=parse_overrides(args.set))
    folder = train_dir(spec)
    atomic_write_text(folder / SPEC_FILE, json.dumps(asdict(spec), indent=2, sort_keys=True) + "\n")
    result = train_method(spec, progress=True)
    success = float(result.log["success"].tail(100).mean())
    print(f"trained {spec.method} on {spec.city} (seed {spec.seed}, {result.episodes} episodes, "
          f"{result.env_steps} env steps; success over the last 100 training episodes {success:.2f})")
    print(f"run folder: {folder}")
    print(f"evaluate it with: unav evaluate {folder}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``unav evaluate``: held-out metrics of a trained run, per scenario, with 95% CIs."""
    from .agents.train import train
    from .study.runs import run_configs, training_env, training_evaluations
    from .study.worlds import get_study

    folder, spec = find_run(args.run)
    configs = run_configs(spec)
    log = folder / "episodes.parquet"
    done = _episodes_logged(log)
    if done < configs.train.total_episodes:
        raise ValueError(f"run {folder} has {done} of {configs.train.total_episodes} training episodes: finish it "
                         f"with `unav train` and the same arguments first")
    scenarios = _check_scenarios(args.scenario or list(spec.scenarios))
    study = get_study(spec.profile)
    # the run in `folder` itself (train_dir(spec) moves on when the library's code changes); finished: loads at once
    env = training_env(spec, configs)
    learner = train(env, configs.learner, config=configs.train, out_dir=folder, resume=True,
                    evaluations=training_evaluations(spec, configs, env)).learner
    print(f"{spec.method} on {spec.city}, seed {spec.seed} ({folder.name}); greedy policy, held-out tasks")
    print(evaluation_table(study.world(args.city or spec.city), learner.policy(greedy=True, seed=spec.seed),
                           scenarios, max_tasks=args.tasks or study.profile.n_eval_tasks, seed=spec.seed,
                           configs=configs).to_string(index=False))
    return 0


def _episodes_logged(log: Path) -> int:
    import pandas as pd

    return len(pd.read_parquet(log, columns=["episode"])) if log.is_file() else 0


def _check_scenarios(names: list[str]) -> list[str]:
    from .tasks.scenario_types import SCENARIOS

    known = [s.key for s in SCENARIOS]
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown scenario {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    return names


def evaluation_table(world, policy, scenarios: list[str], *, max_tasks: int, seed: int, configs):
    """Held-out metrics of ``policy`` per scenario: success and collision rate (Wilson 95% CI),
    path ratio and travel time of successful episodes (bootstrap 95% CI of the mean)."""
    import pandas as pd

    from .study.evaluate import evaluate_scenarios

    episodes = evaluate_scenarios(world, policy, scenarios=scenarios, max_tasks=max_tasks, seed=seed,
                                  config=configs.env, reward=configs.reward)
    rows = []
    for key, df in episodes.groupby("scenario_key", sort=False):
        n, ok = len(df), df["success"].astype(bool)
        ratio = (df.loc[ok, "path_length_m"] / df.loc[ok, "shortest_length_m"].clip(lower=1e-9)).to_numpy()
        time_s = df.loc[ok, "travel_time_s"].to_numpy()
        rows.append({
            "scenario": key,
            "success %": format_interval(*proportion_ci(int(ok.sum()), n)),
            "collision %": format_interval(*proportion_ci(int(df["collision"].astype(bool).sum()), n)),
            "path ratio": _mean_ci(ratio, digits=2),
            "travel time s": _mean_ci(time_s, digits=0),
        })
    return pd.DataFrame(rows)


def _mean_ci(values: np.ndarray, *, digits: int) -> str:
    """``"mean [low, high] (n=...)"`` with a bootstrap 95% CI of the mean."""
    if len(values) == 0:
        return "n/a (no success)"
    return format_interval(*stratified_bootstrap_ci(values, np.mean), scale=1, digits=digits)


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
