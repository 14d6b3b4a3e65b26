"""One run of the study grid on its own: what ``unav train`` trains and ``unav evaluate`` reports.

:func:`train_spec` builds the same :class:`~unav_core.study.registry.spec.RunSpec` the grid builds for a
``train_eval`` run, so a run trained on its own lands in the grid's run folder
(:func:`~unav_core.study.runs.kinds.train_dir`) and the notebooks pick it up. :data:`SPEC_FILE` in the
run folder records the spec (:func:`record_spec`), which is how :func:`find_run` finds the run
again; :func:`evaluation_table` gives its held-out metrics per scenario with 95 % intervals.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...agents.train import Learner, train
from ...cache import atomic_write_text, cache_dir
from ...env import NavWorld
from ...tasks.scenario_types import SCENARIOS
from ..analysis.stats import format_interval, proportion_ci, stratified_bootstrap_ci
from ..registry.methods import METHODS, get_method
from ..registry.overrides import RunConfigs
from ..registry.spec import RunSpec
from ..runs.evaluate import evaluate_scenarios, path_ratios
from ..runs.kinds import run_configs, train_dir, training_env, training_evaluations
from ..runs.worlds import get_study

SPEC_FILE = "spec.json"
"""Name of the file in a run folder that records its :class:`RunSpec`."""


def train_spec(method: str, city: str, *, seed: int, profile: str, episodes: int | None,
               overrides: Mapping[str, Any]) -> RunSpec:
    """The grid's ``train_eval`` spec of ``method`` on ``city``, with ``episodes`` and ``overrides``
    (``episodes`` other than the profile's becomes the override ``train.total_episodes``).

    Raises
    ------
    ValueError
        For an unknown method, city, profile or override key, a planner (nothing to train) or
        the number of episodes given twice.
    """
    learned = get_method(get_method(method).trained_as)
    if not learned.learned:
        raise ValueError(f"method {method!r} is a planner: there is nothing to train (learned methods: "
                         f"{', '.join(k for k, m in METHODS.items() if m.learned)})")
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


def record_spec(spec: RunSpec) -> Path:
    """Write ``spec`` into its run folder (:data:`SPEC_FILE`) and return the folder."""
    folder = train_dir(spec)
    atomic_write_text(folder / SPEC_FILE, json.dumps(asdict(spec), indent=2, sort_keys=True) + "\n")
    return folder


def find_run(run: str) -> tuple[Path, RunSpec]:
    """The folder and spec of ``run``: a run folder printed by ``unav train``, or its name (the run key).

    Raises
    ------
    ValueError
        If neither is a run folder holding :data:`SPEC_FILE`.
    """
    folder = Path(run)
    if not (folder / SPEC_FILE).is_file():
        folder = cache_dir("train") / run
    path = folder / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"no run {run!r}: expected a run folder printed by `unav train` (holding {SPEC_FILE}) "
                         f"or the name of one under {cache_dir('train')}")
    return folder, RunSpec(**json.loads(path.read_text()))


def trained_learner(folder: Path, spec: RunSpec, configs: RunConfigs) -> Learner:
    """The finished learner of the run in ``folder`` (the folder itself: the grid's folder of a spec
    moves on when the library's code changes).

    Raises
    ------
    ValueError
        If the run has not finished its training episodes.
    """
    log = folder / "episodes.parquet"
    done = len(pd.read_parquet(log, columns=["episode"])) if log.is_file() else 0
    if done < configs.train.total_episodes:
        raise ValueError(f"run {folder} has {done} of {configs.train.total_episodes} training episodes: finish it "
                         f"with `unav train` and the same arguments first")
    env = training_env(spec, configs)
    return train(env, configs.learner, config=configs.train, out_dir=folder, resume=True,
                 evaluations=training_evaluations(spec, configs, env)).learner  # finished: loads at once


def check_scenarios(names: Sequence[str]) -> list[str]:
    """``names`` if every one is a scenario key, else a ``ValueError`` naming the unknown ones."""
    known = [s.key for s in SCENARIOS]
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown scenario {', '.join(map(repr, bad))}; known: {', '.join(known)}")
    return list(names)


def evaluation_table(world: NavWorld, policy, scenarios: Sequence[str], *, max_tasks: int, seed: int,
                     configs: RunConfigs) -> pd.DataFrame:
    """Held-out metrics of ``policy`` per scenario: success and collision rate (Wilson 95% CI),
    path ratio (:func:`~unav_core.study.runs.evaluate.path_ratios`) and travel time of successful
    episodes (bootstrap 95% CI of the mean)."""
    episodes = evaluate_scenarios(world, policy, scenarios=list(scenarios), max_tasks=max_tasks, seed=seed,
                                  config=configs.env, reward=configs.reward)
    rows = []
    for key, df in episodes.groupby("scenario_key", sort=False):
        n, ok = len(df), df["success"].astype(bool)
        rows.append({
            "scenario": key,
            "success %": format_interval(*proportion_ci(int(ok.sum()), n)),
            "collision %": format_interval(*proportion_ci(int(df["collision"].astype(bool).sum()), n)),
            "path ratio": _mean_ci(path_ratios(df).to_numpy(), digits=2),
            "travel time s": _mean_ci(df.loc[ok, "travel_time_s"].to_numpy(), digits=0),
        })
    return pd.DataFrame(rows)


def _mean_ci(values: np.ndarray, *, digits: int) -> str:
    """``"mean [low, high] (n=...)"`` with a bootstrap 95% CI of the mean."""
    if len(values) == 0:
        return "n/a (no success)"
    return format_interval(*stratified_bootstrap_ci(values, np.mean), scale=1, digits=digits)
