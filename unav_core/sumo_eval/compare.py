"""The transfer gap: each method on the same held-out tasks in the graph env and in closed-loop SUMO.

For every available city of a profile and every method of :data:`CLOSED_LOOP_METHODS`, the
method's policy (the study's trained checkpoint, :func:`unav_core.study.runs.train_dir`, or its
planner) drives the same held-out tasks (:func:`closed_loop_tasks` of :func:`closed_loop_world`,
the city within the profile's ``closed_loop_radius_m``) once in the graph env
(:func:`unav_core.study.evaluate.run_episodes`) and once inside SUMO (:func:`evaluate_closed_loop`).
:func:`transfer_gap_table` puts the two side by side. A trained method without a checkpoint is
reported as missing (train it with the study first: ``unav reproduce``), not replaced.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..cache import cache_dir, config_key
from ..env import EnvConfig, NavWorld
from ..maps.graph import RoadGraph
from ..tasks.difficulty import TaskSet
from ..tasks.scenarios import SCENARIOS
from .closed_loop import evaluate_closed_loop

CLOSED_LOOP_METHODS: tuple[str, ...] = ("proposed", "ppo", "sac", "astar", "astar_replan")
"""Methods compared in closed loop (the oracle needs future travel times a live simulation lacks)."""


class NotTrainedError(LookupError):
    """A trained method has no checkpoint yet."""


class PolicyTemplate:
    """A policy factory that gives every closed-loop episode a fresh copy of one policy.

    Parameters
    ----------
    policy
        A policy (trained or planner); copied once here, so later use of the original (e.g. in
        the graph env) does not change what the closed loop drives.
    """

    def __init__(self, policy: Any) -> None:
        self.policy = copy.deepcopy(policy)

    def __call__(self, graph: RoadGraph) -> Any:
        return copy.deepcopy(self.policy)


def closed_loop_tasks(tasks: TaskSet, *, per_scenario: int, window_s: float) -> np.ndarray:
    """Held-out tasks for the closed loop: per scenario, the first ``per_scenario`` evaluation tasks
    (task-set order) whose start time lies within the first ``window_s`` seconds of traffic."""
    out = []
    for sc in SCENARIOS:
        idx = tasks.indices(split="eval", scenario=sc.key)
        out.append(idx[tasks.traffic_time_s[idx] < window_s][:per_scenario])
    return np.concatenate(out).astype(np.int64)


class CheckpointPolicy:
    """A policy factory for a trained checkpoint: each call (in the SUMO child process) loads the
    weights with ``weights_only=True`` (:func:`unav_core.agents.train.load_checkpoint`) and returns the
    evaluation policy (sampling, as the study evaluates, unless ``greedy``).

    Raises
    ------
    NotTrainedError
        If ``checkpoint`` does not exist.
    """

    def __init__(self, checkpoint: Path, learner_config, *, seed: int = 0, greedy: bool = False) -> None:
        self.checkpoint = Path(checkpoint)
        if not self.checkpoint.exists():
            raise NotTrainedError(f"no checkpoint at {self.checkpoint}: train the method first (unav reproduce)")
        self.learner_config, self.seed, self.greedy = learner_config, seed, greedy

    def __call__(self, graph: RoadGraph | None = None) -> Any:
        from types import SimpleNamespace

        from ..agents.train import load_checkpoint, make_learner
        from ..env import observation_space

        spaces = SimpleNamespace(single_observation_space=observation_space(EnvConfig().max_actions_roads),
                                 num_envs=1)
        learner = make_learner(self.learner_config, spaces, seed=self.seed)
        learner.load_state_dict(load_checkpoint(self.checkpoint)["learner"])
        return learner.policy(greedy=self.greedy, seed=self.seed)


def study_policy(method: str, world: NavWorld, *, city: str, profile: str, seed: int):
    """The study's policy factory of ``method`` on ``city``: its planner, or its trained checkpoint for ``seed``.

    Raises
    ------
    NotTrainedError
        If the method is trained and the study has not trained it for this city, profile and seed.
    """
    from ..study import runs as study

    method = study.ALIASES.get(method, method)
    if method in study.PLANNERS:
        return PolicyTemplate(study.planner(method, world))
    specs = [s for s in study.study_specs(profile, methods=(method,)) if s.city == city and s.seed == seed]
    if not specs:
        raise NotTrainedError(f"{city}: the {profile!r} study has no {method} run with seed {seed}")
    return CheckpointPolicy(study.train_dir(specs[0]) / "checkpoint.pt", study.learner_config(method), seed=seed)


def closed_loop_world(city: str, profile: str) -> NavWorld:
    """The world the closed loop runs in: the study's world of ``city``, or its world within the
    profile's ``closed_loop_radius_m`` (same seed, traffic length and task counts)."""
    from ..config import get_profile
    from ..env import load_world
    from ..study import runs as study

    radius = get_profile(profile).closed_loop_radius_m
    if radius is None:
        return study.world(city, profile)
    return load_world(city, radius_m=radius, profile=profile, seed=study.WORLD_SEED)


def transfer_study(profile: str, *, cities: Sequence[str] | None = None,
                   methods: Sequence[str] = CLOSED_LOOP_METHODS, seed: int = 0,
                   workers: int | None = None) -> tuple[pd.DataFrame, dict[tuple[str, str], str]]:
    """Every method's graph-env and closed-loop episodes on each available city's closed-loop tasks.

    Returns
    -------
    episodes
        One row per (backend, city, method, task): ``backend`` (``"graph"`` or ``"sumo"``), the
        env's episode columns, and for ``"sumo"`` the closed-loop columns
        (:data:`~unav_core.sumo_eval.EPISODE_COLUMNS`).
    missing
        ``(city, method) -> reason`` for methods that could not run (no trained checkpoint).
    """
    from ..config import get_profile
    from ..study import runs as study
    from ..study.evaluate import run_episodes
    from ..study.grid import code_version

    prof = get_profile(profile)
    workers = prof.workers if workers is None else workers
    frames, missing = [], {}
    for city in cities if cities is not None else study.available_cities(profile):
        world = closed_loop_world(city, profile)
        idx = closed_loop_tasks(world.tasks, per_scenario=prof.closed_loop_tasks, window_s=prof.closed_loop_window_s)
        for method in methods:
            try:
                factory = study_policy(method, world, city=city, profile=profile, seed=seed)
            except NotTrainedError as exc:
                missing[(city, method)] = str(exc)
                continue
            graph = run_episodes(world, factory(world.graph), idx, seed=seed)
            progress = cache_dir("sumo_eval", "progress", config_key(code_version(), profile, city, method, seed))
            sumo = evaluate_closed_loop(world, factory, idx, seed=seed, workers=workers, progress_dir=progress)
            frames.append(graph.assign(backend="graph", city=city, method=method))
            frames.append(sumo.assign(backend="sumo", method=method))
    episodes = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return episodes, missing


def transfer_gap_table(episodes: pd.DataFrame, missing: dict[tuple[str, str], str] | None = None) -> pd.DataFrame:
    """Per city and method: success, collision, travel time and path ratio in the graph env and in
    SUMO, the gaps (SUMO − graph), the share of SUMO episodes that SUMO itself ended (teleport,
    vehicle lost, simulation error) and, as the reference for the SUMO collision rate, the share of
    SUMO's own background vehicles that collided in the same runs. Path ratio: graph length of the
    roads taken / shortest route, over successful episodes (SUMO's own odometer is ``sumo_odometer_m``)."""
    from ..study.evaluate import episode_metrics
    from ..study.grid import method_label

    rows = []
    for (city, method), grp in episodes.groupby(["city", "method"], sort=False) if len(episodes) else ():
        g = episode_metrics(grp[grp["backend"] == "graph"])
        s_eps = grp[grp["backend"] == "sumo"]
        s = episode_metrics(s_eps.assign(path_length_m=s_eps["graph_path_m"]))
        ok = s_eps["success"].astype(bool)
        rows.append({
            "city": city, "method": method, "label": method_label(method), "episodes": g["episodes"],
            "success_graph_pct": g["success_rate_pct"], "success_sumo_pct": s["success_rate_pct"],
            "success_gap_pp": s["success_rate_pct"] - g["success_rate_pct"],
            "collision_graph_pct": g["collision_rate_pct"], "collision_sumo_pct": s["collision_rate_pct"],
            "travel_time_graph_s": g["travel_time_s"], "travel_time_sumo_s": s["travel_time_s"],
            "path_ratio_graph": g["path_ratio"], "path_ratio_sumo": s["path_ratio"],
            "sumo_odometer_m": float(s_eps.loc[ok, "path_length_m"].mean()) if ok.any() else float("nan"),
            "sumo_failed_pct": 100.0 * float(s_eps["failed"].astype(bool).mean()),
            "background_collision_pct": float(s_eps["background_collision_pct"].mean()),
            "status": "ok", "reason": ""})
    for (city, method), reason in (missing or {}).items():
        rows.append({"city": city, "method": method, "label": method_label(method), "status": "not trained",
                     "reason": reason})
    return pd.DataFrame(rows)


def failure_reasons_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Closed-loop episodes per city, method and outcome (``"success"`` or the failure reason,
    SUMO messages cut after the colon)."""
    sumo = episodes[episodes["backend"] == "sumo"] if len(episodes) else episodes
    if not len(sumo):
        return pd.DataFrame(columns=["city", "method", "outcome", "episodes"])
    outcome = np.where(sumo["success"].astype(bool), "success", sumo["reason"].str.split(":").str[0])
    return (sumo.assign(outcome=outcome).groupby(["city", "method", "outcome"], sort=False).size()
            .rename("episodes").reset_index())


def example_episode(episodes: pd.DataFrame, methods: Sequence[str] = CLOSED_LOOP_METHODS) -> dict | None:
    """A closed-loop episode to draw: the first successful one of the first method (in ``methods``
    order) that has one, else the first closed-loop episode; ``None`` without closed-loop episodes."""
    sumo = episodes[episodes["backend"] == "sumo"] if len(episodes) else episodes
    if not len(sumo):
        return None
    for method in methods:
        ok = sumo[(sumo["method"] == method) & sumo["success"].astype(bool)]
        if len(ok):
            return ok.iloc[0].to_dict()
    return sumo.iloc[0].to_dict()
