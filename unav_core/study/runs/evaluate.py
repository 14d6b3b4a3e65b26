"""Evaluation on held-out tasks: per-episode records, rates with confidence intervals, generalization.

A policy is a :class:`~unav_core.agents.policy.Policy`: ``reset(num_envs)``,
``act(obs, env) -> actions`` and ``observe(reward, terminated, truncated)`` (learned policies
from :mod:`unav_core.agents` and the planners of :mod:`unav_core.agents.astar` alike). Each
held-out task is driven exactly once (:class:`~unav_core.tasks.curriculum.FixedSampler`).

Metrics (paper Table 4): success rate and collision rate (% of episodes), path length
(metres driven in successful episodes, and relative to the shortest route), and the
generalization score (success on a city left out of training ÷ success on it when seen).
Aggregation over runs (IQM, stratified bootstrap) is :mod:`unav_core.study.analysis.results`' job.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ...agents.policy import Policy
from ...env import EPISODE_KEYS, EnvConfig, NavVectorEnv, NavWorld, RewardConfig
from ...tasks.curriculum import FixedSampler
from ...tasks.scenario_types import SCENARIOS


def run_episodes(world: NavWorld, policy: Policy, task_indices: np.ndarray, *, num_envs: int = 64, seed: int = 0,
                 config: EnvConfig | None = None, reward: RewardConfig | None = None) -> pd.DataFrame:
    """Drive ``policy`` once through each task of ``task_indices``; one row per episode.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`~unav_core.env.EPISODE_KEYS` (less ``done``), in task order.
    """
    task_indices = np.asarray(task_indices, dtype=np.int64)
    n = len(task_indices)
    if n == 0:
        raise ValueError("run_episodes needs at least one task index")
    env = NavVectorEnv(min(num_envs, n), world=world, sampler=FixedSampler(task_indices),
                       config=config, reward=reward)
    obs, _ = env.reset(seed=seed)
    policy.reset(env.num_envs)
    observe = getattr(policy, "observe", None)
    rows: dict[int, dict] = {}
    while len(rows) < n:
        obs, rew, term, trunc, info = env.step(policy.act(obs, env))
        if observe is not None:
            observe(rew, term, trunc)
        ep = info.get("episode")  # present only in steps where an episode ended
        if ep is None:
            continue
        for i in np.flatnonzero(ep["done"] & (ep["episode_id"] < n)):
            rows[int(ep["episode_id"][i])] = {k: ep[k][i].item() for k in EPISODE_KEYS if k != "done"}
    return pd.DataFrame([rows[i] for i in range(n)])


def evaluate_scenarios(world: NavWorld, policy: Policy, *, scenarios: Sequence[str] | None = None,
                       max_tasks: int | None = None, num_envs: int = 256, seed: int = 0,
                       config: EnvConfig | None = None, reward: RewardConfig | None = None) -> pd.DataFrame:
    """Held-out episodes of every scenario (column ``scenario_key`` added), ``max_tasks`` per scenario.

    The tasks of all scenarios are driven in one batched run (a scenario is a property of its
    tasks), so the slowest episodes of the batch are waited for once, not once per scenario.
    """
    keys, indices = held_out_tasks(world, scenarios=scenarios, max_tasks=max_tasks)
    if not keys:
        raise ValueError(f"{world.graph.city}: no held-out tasks for scenarios {scenarios!r}")
    df = run_episodes(world, policy, indices, num_envs=num_envs, seed=seed, config=config, reward=reward)
    return df.assign(scenario_key=keys)


def held_out_tasks(world: NavWorld, *, scenarios: Sequence[str] | None = None, max_tasks: int | None = None
                   ) -> tuple[list[str], np.ndarray]:
    """The held-out tasks :func:`evaluate_scenarios` drives: each task's scenario key and its index,
    ``max_tasks`` per scenario (every scenario for ``None``)."""
    keys, chunks = [], []
    for key in scenarios or [s.key for s in SCENARIOS]:
        idx = world.tasks.indices(split="eval", scenario=key)[:max_tasks]
        keys += [key] * len(idx)
        chunks.append(idx)
    return keys, np.concatenate(chunks)


def path_ratios(episodes: pd.DataFrame) -> pd.Series:
    """Path length / shortest-route length of each successful episode."""
    ok = episodes["success"].astype(bool)
    return episodes.loc[ok, "path_length_m"] / episodes.loc[ok, "shortest_length_m"].clip(lower=1e-9)


def episode_metrics(episodes: pd.DataFrame) -> dict[str, float]:
    """Success and collision rate (%), mean path length (m) and path ratio (:func:`path_ratios`) of
    successful episodes, and the mean shortest-route length of all its tasks (``route_m``: how long
    the tasks were)."""
    ok = episodes["success"].astype(bool)
    path = episodes.loc[ok, "path_length_m"]
    ratio = path_ratios(episodes)
    return {
        "episodes": int(len(episodes)),
        "success_rate_pct": 100.0 * float(ok.mean()),
        "collision_rate_pct": 100.0 * float(episodes["collision"].astype(bool).mean()),
        "path_length_m": float(path.mean()) if len(path) else float("nan"),
        "path_ratio": float(ratio.mean()) if len(ratio) else float("nan"),
        "travel_time_s": float(episodes.loc[ok, "travel_time_s"].mean()) if ok.any() else float("nan"),
        "route_m": float(episodes["shortest_length_m"].mean()),
    }


def generalization_score(unseen_success: float, seen_success: float) -> float:
    """Success on a city left out of training ÷ success on it when trained on it (1 = no loss)."""
    if not np.isfinite(unseen_success) or not np.isfinite(seen_success) or seen_success <= 0:
        return float("nan")
    return float(unseen_success / seen_success)


def trace_episode(world: NavWorld, policy: Policy, task_index: int, *, seed: int = 0,
                  config: EnvConfig | None = None) -> dict:
    """Drive one task and record the route: ``nodes`` visited in order, the episode's outcome
    (``success``, ``collision``, ``path_length_m``, ``travel_time_s``) and the events on the map
    at departure (``obstacle_edges``, ``closed_edges``) — for the path-comparison figure."""
    env = NavVectorEnv(1, world=world, sampler=FixedSampler([task_index]), config=config)
    obs, _ = env.reset(seed=seed)
    policy.reset(1)
    observe = getattr(policy, "observe", None)
    obstacle_edges, closed_edges = env.events_now(0)
    nodes = [int(env.planner_state()["node"][0])]
    while True:
        obs, rew, term, trunc, info = env.step(policy.act(obs, env))
        if observe is not None:
            observe(rew, term, trunc)
        ep = info.get("episode")  # present only in steps where an episode ended
        if ep is not None and ep["done"][0]:
            if ep["success"][0]:
                nodes.append(int(world.tasks.goal[task_index]))
            return {"nodes": np.asarray(nodes), "obstacle_edges": obstacle_edges, "closed_edges": closed_edges,
                    **{k: ep[k][0].item() for k in ("success", "collision", "path_length_m", "travel_time_s")}}
        nodes.append(int(env.planner_state()["node"][0]))
