"""The transfer gap: each method on the same held-out tasks in the graph env and in closed-loop SUMO.

For every available city of a profile and every method of :data:`CLOSED_LOOP_METHODS` (the
registry's ``closed_loop`` table), the method's policy (the study's trained checkpoint,
:func:`unav_core.study.runs.kinds.train_dir`, or its planner) drives the same held-out tasks
(:func:`closed_loop_tasks` of :func:`closed_loop_world`, the city within the profile's
``closed_loop_radius_m``) once in the graph env (:func:`unav_core.study.runs.evaluate.run_episodes`) and
once inside SUMO (:func:`evaluate_closed_loop`), both with the method's own env and reward configs
and, for learners, the study's greedy action mode. All methods of a city drive in the *same* SUMO
runs (one per traffic series and event timeline; their copies of a task spread in time by
:attr:`ClosedLoopConfig.ego_spacing_s`), so the larger task counts cost SUMO time once, not once per
method. :func:`transfer_gap_table` puts the two backends side by side, with n and a Wilson 95 %
interval per success rate. A trained method without a checkpoint is reported as missing (train
it with the study first: ``unav reproduce``), not replaced.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..cache import cache_dir, config_key
from ..env import EnvConfig, NavWorld
from ..study.analysis.stats import proportion_ci
from ..study.grid.versioning import code_version
from ..study.registry.methods import aliases, get_method, method_label, methods_in
from ..study.registry.overrides import RunConfigs, build_configs
from ..study.runs.evaluate import episode_metrics, run_episodes, trace_episode
from ..study.runs.kinds import planner, study_specs, train_dir
from ..study.runs.worlds import get_study
from ..tasks.scenario_types import SCENARIOS
from ..tasks.tasksets import TaskSet
from ..world_building import WORLD_SEED, load_world
from .closed_loop import PolicyFactory, evaluate_closed_loop
from .policies import CheckpointPolicy, NotTrainedError, PolicyTemplate

CLOSED_LOOP_METHODS: tuple[str, ...] = methods_in("closed_loop")
"""Methods compared in closed loop (the oracle needs future travel times a live simulation lacks)."""


def closed_loop_tasks(tasks: TaskSet, *, per_scenario: int, window_s: float) -> np.ndarray:
    """Held-out tasks for the closed loop: per scenario, the first ``per_scenario`` evaluation tasks
    (task-set order) whose start time lies within the first ``window_s`` seconds of traffic."""
    out = []
    for sc in SCENARIOS:
        idx = tasks.indices(split="eval", scenario=sc.key)
        out.append(idx[tasks.traffic_time_s[idx] < window_s][:per_scenario])
    return np.concatenate(out).astype(np.int64)


def method_configs(method: str, profile: str, *, seed: int) -> RunConfigs:
    """The configs the study runs ``method`` with (its registry settings on the defaults)."""
    key = aliases().get(method, method)
    return build_configs(get_method(key), get_study(profile).profile, seed=seed)


def study_policy(method: str, world: NavWorld, *, city: str, profile: str, seed: int) -> PolicyFactory:
    """The study's policy factory of ``method`` on ``city``: its planner, or its trained checkpoint for ``seed``.

    Raises
    ------
    NotTrainedError
        If the method is trained and the study has not trained it for this city, profile and seed.
    """
    key = aliases().get(method, method)
    if not get_method(key).learned:
        return PolicyTemplate(planner(key, world))
    specs = [s for s in study_specs(get_study(profile), methods=(key,)) if s.city == city and s.seed == seed]
    if not specs:
        raise NotTrainedError(f"{city}: the {profile!r} study has no {method} run with seed {seed}")
    configs = method_configs(key, profile, seed=seed)
    return CheckpointPolicy(train_dir(specs[0]) / "checkpoint.pt", configs.learner, env_config=configs.env, seed=seed)


def closed_loop_world(city: str, profile: str) -> NavWorld:
    """The world the closed loop runs in: the study's world of ``city``, or its world within the
    profile's ``closed_loop_radius_m`` (same seed, traffic length and task counts)."""
    study = get_study(profile)
    radius = study.profile.closed_loop_radius_m
    if radius is None:
        return study.world(city)
    return load_world(city, radius_m=radius, profile=profile, seed=WORLD_SEED)


@dataclass(frozen=True)
class ClosedLoopScope:
    """Where the closed loop of a profile runs: its cities, those without data, and a one-line summary."""

    cities: list[str]
    no_data: dict[str, str]
    """City key → why it has no data."""
    summary: str


def closed_loop_scope(profile: str, cities: Sequence[str] | None = None) -> ClosedLoopScope:
    """The profile's available cities (of ``cities``, default all) and what the closed loop drives there."""
    study = get_study(profile)
    prof = study.profile
    run_cities = [c for c in study.cities if cities is None or c in cities]
    no_data = {k: v for k, v in study.no_data.items() if cities is None or k in cities}
    area = "the study area" if prof.closed_loop_radius_m is None else f"{prof.closed_loop_radius_m:g} m of the centre"
    summary = (f"closed loop on {run_cities} within {area}: {prof.closed_loop_tasks} held-out task(s) per scenario "
               f"({prof.closed_loop_tasks * len(SCENARIOS)} per city and method) starting within the first "
               f"{prof.closed_loop_window_s:g} s of traffic; all methods share each city's SUMO runs")
    return ClosedLoopScope(run_cities, no_data, summary)


def transfer_study(profile: str, *, cities: Sequence[str] | None = None,
                   methods: Sequence[str] = CLOSED_LOOP_METHODS, seed: int = 0,
                   workers: int | None = None) -> tuple[pd.DataFrame, dict[tuple[str, str], str]]:
    """Every method's graph-env and closed-loop episodes on each available city's closed-loop tasks.

    The methods of a city that share env and reward configs drive in the same SUMO runs
    (:func:`evaluate_closed_loop` with all their factories).

    Returns
    -------
    episodes
        One row per (backend, city, method, task): ``backend`` (``"graph"`` or ``"sumo"``), the
        env's episode columns, and for ``"sumo"`` the closed-loop columns
        (:data:`~unav_core.sumo_eval.EPISODE_COLUMNS`).
    missing
        ``(city, method) -> reason`` for methods that could not run (no trained checkpoint).
    """
    study = get_study(profile)
    prof = study.profile
    workers = prof.workers if workers is None else workers
    frames, missing = [], {}
    for city in cities if cities is not None else study.cities:
        world = closed_loop_world(city, profile)
        idx = closed_loop_tasks(world.tasks, per_scenario=prof.closed_loop_tasks, window_s=prof.closed_loop_window_s)
        shared: dict[str, tuple[EnvConfig, Any, dict[str, PolicyFactory]]] = {}
        for method in methods:
            try:
                factory = study_policy(method, world, city=city, profile=profile, seed=seed)
            except NotTrainedError as exc:
                missing[(city, method)] = str(exc)
                continue
            configs = method_configs(method, profile, seed=seed)
            graph = run_episodes(world, factory(world.graph), idx, seed=seed, config=configs.env,
                                 reward=configs.reward)
            frames.append(graph.assign(backend="graph", city=city, method=method))
            group = shared.setdefault(config_key(configs.env, configs.reward), (configs.env, configs.reward, {}))
            group[2][method] = factory
        for env_config, reward, factories in shared.values():
            progress = cache_dir("sumo_eval", "progress", config_key(code_version(), profile, city, list(factories),
                                                                     seed))
            sumo = evaluate_closed_loop(world, factories, idx, seed=seed, env_config=env_config, reward=reward,
                                        workers=workers, progress_dir=progress)
            frames.append(sumo.rename(columns={"policy": "method"}).assign(backend="sumo"))
    episodes = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return episodes, missing


def success_interval(success: pd.Series) -> dict[str, float]:
    """n, success rate and its Wilson 95 % interval (in %) of a column of episode outcomes
    (:func:`unav_core.study.analysis.stats.proportion_ci`); NaN rate and bounds without episodes."""
    n = int(len(success))
    if n == 0:
        return {"n": 0, "pct": float("nan"), "low_pct": float("nan"), "high_pct": float("nan")}
    ci = proportion_ci(int(success.astype(bool).sum()), n)
    return {"n": n, "pct": 100.0 * ci.point, "low_pct": 100.0 * ci.low, "high_pct": 100.0 * ci.high}


def transfer_gap_table(episodes: pd.DataFrame, missing: dict[tuple[str, str], str] | None = None) -> pd.DataFrame:
    """Per city and method: success (with ``n`` and its Wilson 95 % interval per backend), collision,
    travel time and path ratio in the graph env and in SUMO, the gaps (SUMO − graph), the share of
    SUMO episodes that SUMO itself ended (teleport, vehicle lost, simulation error), the share in which
    another ego of the shared run led the ego for a while (``ego_follow_pct``: how much the egos
    interacted) and, as the reference for the SUMO collision rate, the share of SUMO's own background
    vehicles that collided in the same runs. Path ratio: graph length of the roads taken / shortest
    route, over successful episodes (SUMO's own odometer is ``sumo_odometer_m``)."""
    rows = []
    for (city, method), grp in episodes.groupby(["city", "method"], sort=False) if len(episodes) else ():
        g_eps, s_eps = grp[grp["backend"] == "graph"], grp[grp["backend"] == "sumo"]
        g = episode_metrics(g_eps)
        s = episode_metrics(s_eps.assign(path_length_m=s_eps["graph_path_m"]))
        g_ci, s_ci = success_interval(g_eps["success"]), success_interval(s_eps["success"])
        ok = s_eps["success"].astype(bool)
        rows.append({
            "city": city, "method": method, "label": method_label(method),
            "n_graph": g_ci["n"], "success_graph_pct": g_ci["pct"],
            "success_graph_low_pct": g_ci["low_pct"], "success_graph_high_pct": g_ci["high_pct"],
            "n_sumo": s_ci["n"], "success_sumo_pct": s_ci["pct"],
            "success_sumo_low_pct": s_ci["low_pct"], "success_sumo_high_pct": s_ci["high_pct"],
            "success_gap_pp": s_ci["pct"] - g_ci["pct"],
            "collision_graph_pct": g["collision_rate_pct"], "collision_sumo_pct": s["collision_rate_pct"],
            "travel_time_graph_s": g["travel_time_s"], "travel_time_sumo_s": s["travel_time_s"],
            "path_ratio_graph": g["path_ratio"], "path_ratio_sumo": s["path_ratio"],
            "sumo_odometer_m": float(s_eps.loc[ok, "path_length_m"].mean()) if ok.any() else float("nan"),
            "sumo_failed_pct": 100.0 * float(s_eps["failed"].astype(bool).mean()),
            "ego_follow_pct": 100.0 * float((s_eps["ego_follow_s"] > 0).mean()),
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


@dataclass(frozen=True)
class ClosedLoopExample:
    """One closed-loop episode beside the same task driven in the graph env (for the trajectory figure)."""

    world: NavWorld
    episode: dict
    """The closed-loop episode's row (:func:`example_episode`)."""
    graph_route: list[int]
    """Nodes the same policy visits on the same task in the graph env."""
    goal: int
    title: str
    """What happened in each backend, e.g. ``"erbil, proposed, task 12: SUMO success in 140 s, graph env ..."``."""


def closed_loop_example(episodes: pd.DataFrame, methods: Sequence[str] = CLOSED_LOOP_METHODS, *, profile: str,
                        seed: int) -> ClosedLoopExample | None:
    """The :func:`example_episode` of ``episodes`` with the graph env's run of the same policy and task;
    ``None`` without closed-loop episodes."""
    ep = example_episode(episodes, methods)
    if ep is None:
        return None
    task = int(ep["task_index"])
    world = closed_loop_world(ep["city"], profile)
    policy = study_policy(ep["method"], world, city=ep["city"], profile=profile, seed=seed)(world.graph)
    env_config = method_configs(aliases().get(ep["method"], ep["method"]), profile, seed=seed).env  # its state
    graph_run = trace_episode(world, policy, task, seed=seed, config=env_config)
    title = (f"{ep['city']}, {ep['method']}, task {task}: SUMO {ep['reason'] or 'success'} in "
             f"{ep['travel_time_s']:.0f} s, graph env {'success' if graph_run['success'] else 'no success'} in "
             f"{graph_run['travel_time_s']:.0f} s")
    return ClosedLoopExample(world, ep, list(graph_run["nodes"]), int(world.tasks.goal[task]), title)
