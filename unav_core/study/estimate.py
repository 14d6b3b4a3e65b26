"""Measured estimate of a profile's training time, before it runs.

Runs that train alike — one method, one run kind (``train_eval``, ``loco``, ``spatial``,
``budget``) — cost about the same per training episode; methods do not (a discrete-SAC episode
costs several times a PPO one: it takes gradient steps every env step). :func:`estimate_training`
therefore trains one short probe per such group, on the training env of the group's first
run (its real world, sampler, reward and learner; nothing is written to the cache), and
scales the probe's seconds per episode by the episodes of a run and by the group's runs that
have no stored result yet (finished runs are skipped by the grid, so they cost nothing). The
wall time on W workers is the longest-first greedy schedule of those runs
(:func:`schedule_seconds`).

Not counted: planners, held-out evaluation, building the worlds (SUMO traffic, task sets), and
the slow-down when workers share the cores. A probe's cost per episode is that of an early,
untrained policy; later episodes get shorter or longer as the policy learns, so the estimate
is only as good as a short probe: ``unav estimate`` prints every group's probe so a reader
can judge.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import pandas as pd
from tqdm.auto import tqdm

from ..agents.train import train
from .grid import RunSpec, result_path, run_key
from .runs import run_configs, training_env, training_evaluations

GROUP_COLUMNS = ("kind", "method", "runs", "to_run", "episodes", "probe_episodes", "s_per_episode", "worker_s")
"""Columns of :attr:`TrainingEstimate.groups`, one row per (kind, method) group."""


def schedule_seconds(durations: Sequence[float], workers: int) -> float:
    """Makespan of ``durations`` run longest first, each on the worker that frees up first.

    Raises
    ------
    ValueError
        If ``workers`` is below 1.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    loads = [0.0] * workers
    for d in sorted(durations, reverse=True):
        heapq.heapreplace(loads, loads[0] + d)  # loads[0] is the least-loaded worker (a min-heap)
    return max(loads)


@dataclass(frozen=True)
class TrainingEstimate:
    """What :func:`estimate_training` measured and extrapolated."""

    groups: pd.DataFrame
    """One row per (kind, method) group: :data:`GROUP_COLUMNS`."""
    workers: int
    wall_s: float
    """Makespan of the runs still to do on ``workers`` workers (:func:`schedule_seconds`)."""

    @property
    def worker_s(self) -> float:
        """Training seconds of all runs still to do, summed over workers."""
        return float(self.groups["worker_s"].sum())

    def summary(self) -> str:
        """The per-group table and the totals, as printed by ``unav estimate``."""
        table = self.groups.assign(s_per_episode=self.groups["s_per_episode"].round(4),
                                   worker_s=self.groups["worker_s"].round(0))
        return (f"{table.to_string(index=False)}\n"
                f"training still to do: {self.worker_s / 3600:.2f} worker-hours, about {self.wall_s / 3600:.2f} h "
                f"on {self.workers} worker(s) (probes of {int(self.groups['probe_episodes'].max())} episodes; "
                f"planners, evaluation and world building not counted)")


def probe_seconds_per_episode(spec: RunSpec, *, episodes: int) -> float:
    """Wall seconds per training episode in the second half of a fresh ``episodes``-episode run of
    ``spec``'s training: start-up and SAC's replay warm-up (no gradient steps before
    ``learning_starts``) fall in the first half and are not counted."""
    configs = run_configs(spec)
    finished_at = {}  # update count -> time the update ended
    env = training_env(spec, configs)
    probe = train(env, configs.learner,
                  config=replace(configs.train, total_episodes=episodes, snapshot_episodes=(), progress=False),
                  callback=lambda update, _: finished_at.setdefault(update, time.perf_counter()),
                  evaluations=training_evaluations(spec, configs, env))
    collected_in = probe.log["update"].to_numpy()  # the update (0-based) each episode finished in
    half = int(collected_in[len(collected_in) // 2])
    later = int((collected_in > half).sum())
    if later == 0:  # the whole probe finished within one update
        return probe.wall_s / max(probe.episodes, 1)
    # the iteration holding update `half` ended at the first callback past it (one update per episode: several)
    return (finished_at[probe.updates] - finished_at[min(u for u in finished_at if u > half)]) / later


def estimate_training(specs: Sequence[RunSpec], *, workers: int, probe_episodes: int = 300,
                      progress: bool = True) -> TrainingEstimate:
    """Estimate the training time of the learned runs among ``specs`` (planner runs are free).

    Parameters
    ----------
    specs
        The runs, e.g. :func:`~unav_core.study.runs.study_specs` plus
        :func:`~unav_core.study.runs.generalization_specs` of a study.
    workers
        Runs trained at once.
    probe_episodes
        Episodes of each group's probe run.
    progress
        Show a progress bar over the probes.

    Raises
    ------
    ValueError
        If ``probe_episodes`` or ``workers`` is below 1.
    """
    if probe_episodes < 1:
        raise ValueError(f"probe_episodes must be at least 1, got {probe_episodes}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    groups: dict[tuple[str, str], list[RunSpec]] = {}
    for spec in dict.fromkeys(specs):
        if spec.kind != "plan_eval":
            groups.setdefault((spec.kind, spec.method), []).append(spec)
    rows, durations = [], []
    for (kind, method), members in tqdm(groups.items(), desc="probes", disable=not progress):
        to_run = [s for s in members if not result_path(run_key(s)).exists()]
        episodes = run_configs(members[0]).train.total_episodes
        per_episode = probe_seconds_per_episode(to_run[0], episodes=probe_episodes) if to_run else math.nan
        run_s = per_episode * episodes if to_run else 0.0
        durations += [run_s] * len(to_run)
        rows.append(dict(zip(GROUP_COLUMNS, (kind, method, len(members), len(to_run), episodes, probe_episodes,
                                             per_episode, run_s * len(to_run)))))
    table = pd.DataFrame(rows, columns=list(GROUP_COLUMNS))
    return TrainingEstimate(table, workers, schedule_seconds(durations, workers))
