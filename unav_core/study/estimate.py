"""Measured estimate of a profile's training time, before it runs.

Runs that train alike — one method, one run kind (``train_eval``, ``loco``, ``spatial``,
``budget``), the same :data:`COST_SWITCHES` — cost about the same per env step; methods do
not (a discrete-SAC step costs several PPO steps: it takes gradient steps every env step).
:func:`estimate_training` probes each such group on the training envs of its runs still to do
(their real world, sampler, reward and learner; nothing is written to the cache), and predicts
a run's time as

    run seconds = episodes × steps per episode × seconds per env step.

* **Units of work, as the grid cuts them.** The grid trains runs that differ only by seed as one
  population where their learner trains as one
  (:func:`~unav_core.agents.train.trains_as_population`), at most the profile's seeds together,
  every other run alone: :func:`~unav_core.study.executors.units_of` with the study's rule
  (``run_spec.populations``: :func:`~unav_core.study.runs.population_key`). The estimate cuts
  each group's runs still to do with the same call, and a group's probe trains one of its units:
  a population of that unit's runs (:func:`~unav_core.agents.train.train_population`, each member
  with its own env and seed, as :func:`~unav_core.study.runs.run_population` builds them), or the
  run alone. A group with units of several sizes is probed once per size.
* **Seconds per env step** are measured in the probe's second half (start-up and SAC's replay
  warm-up fall in the first): its wall time over the env steps of all its members, i.e. the
  population's wall time shared among its members, as the grid records a member's seconds
  (for a run alone, its own seconds per env step). The probe's unit trains ``min(workers,
  cores)`` times side by side in forked processes (:func:`sharing_copies`), as the grid's
  workers run that many units on the cores of one machine at once: the mean over the copies
  carries the slow-down of shared caches and memory bandwidth. Seconds per env step hardly change
  over training (a PPO update follows every ``rollout_steps × N`` env steps, SAC takes a fixed
  number of gradient steps per env step).
* **Steps per episode** come from the probe's second half too (over all its members). They may
  change over a run: a policy that learns reaches goals sooner, one that collapses into waiting
  runs every episode to its step limit (as some SAC runs do). The estimate therefore also gives an
  upper bound, every episode at the mean step limit of the tasks the run trains on
  (``limit_steps_per_episode``; the env's sampler pool: a uniform sampler's ``indices``, else
  each world's training split).
* **Held-out evaluation** after training: the probe's (first) learner is evaluated as the run
  evaluates its own city (greedy, every scenario's held-out tasks, side by side as its training
  was, on a grid worker's share of the cores:
  :func:`~unav_core.study.executors.worker_threads`), and a run's evaluation costs its episodes
  (:func:`~unav_core.study.runs.evaluation_episodes`: greedy and stochastic, transfer cities,
  budget checkpoints) × the probe's seconds per evaluation episode.
* **A unit's wall time** is the sum of its runs' seconds (:func:`unit_seconds`): a population's
  members train at the population's pace, then are evaluated one after another in its worker.

A group's runs are skipped where a stored result exists (the grid skips them too). Runs may be
given per notebook (a mapping, notebook name → its runs; a run listed by several notebooks counts
in the first, which trains it): each notebook's wall time on W workers is the longest-first greedy
schedule of its units (:func:`schedule_seconds`), and the notebooks run one after another, so the
total is their sum. ``unav reproduce`` reads the per-notebook times for its running ETA.

Not counted: planners and building the worlds (SUMO traffic, task sets).
``unav estimate`` prints every group's probe so a reader can judge, and ``unav reproduce``
records the estimate in ``timings.json`` beside the measured times.
"""

from __future__ import annotations

import heapq
import math
import multiprocessing
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from ..agents.train import Member, train_population
from .executors import units_of, worker_threads
from .grid import RunSpec, result_path, run_key
from .runs import (
    evaluation_episodes,
    held_out_evaluation,
    own_training_episodes,
    run_configs,
    run_spec,
    training_env,
    training_evaluations,
)

GROUP_COLUMNS = ("notebook", "kind", "method", "switches", "runs", "to_run", "units", "members", "episodes",
                 "probe_episodes",
                 "s_per_env_step", "steps_per_episode", "limit_steps_per_episode", "s_per_episode",
                 "eval_episodes", "s_per_eval_episode", "eval_worker_s", "worker_s", "worker_s_at_limit")
"""Columns of :attr:`TrainingEstimate.groups`, one row per (notebook, kind, method, switches) group
(``notebook`` is "" where the runs were given as one sequence; ``units``: the grid's units of work of
the runs still to do; ``members``: runs in the largest of them (1: each run alone, 0: nothing to do),
whose probe the row's per-step and per-episode columns show; ``eval_episodes`` per run still to do;
``worker_s`` counts training and evaluation, ``eval_worker_s`` the evaluation alone)."""

COST_SWITCHES = ("ppo.schedule", "ppo.bptt_steps", "ppo.episode_minibatch", "ppo.use_lstm", "env.local_map",
                 "env.local_map_hops", "curriculum.signal")
"""Run overrides that change the cost of an env step (the update schedule, memory length, network,
local-map encoder, the curriculum's evaluation rounds): runs that differ in one of them are probed
apart; other overrides (rates, reward constants, learning rates) leave the cost of a step alone."""


def cost_switches(spec: RunSpec) -> str:
    """The run's :data:`COST_SWITCHES` overrides as ``key=value`` text ("" for none): its group's third key."""
    return ", ".join(f"{k}={spec.overrides[k]}" for k in COST_SWITCHES if k in spec.overrides)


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


def sharing_copies(workers: int, cores: int | None = None) -> int:
    """Probe copies run side by side: the grid's workers that share this machine's cores at once,
    each training one unit of work (a run alone or a population)."""
    return max(1, min(workers, cores or os.cpu_count() or 1))


def run_seconds(s_per_env_step: float, steps_per_episode: float, episodes: int, *, eval_episodes: int = 0,
                s_per_eval_episode: float = 0.0) -> float:
    """Seconds of one run: ``episodes × steps_per_episode × s_per_env_step`` of training, plus
    ``eval_episodes × s_per_eval_episode`` of held-out evaluation."""
    return episodes * steps_per_episode * s_per_env_step + eval_episodes * s_per_eval_episode


def unit_seconds(s_per_env_step: float, steps_per_episode: float, episodes: Sequence[int],
                 eval_episodes: Sequence[int], s_per_eval_episode: float) -> float:
    """Wall seconds of one unit of work: its runs' :func:`run_seconds` (``episodes`` and
    ``eval_episodes`` one per run) at the unit's pace, summed. For a population ``s_per_env_step``
    is its wall time per env step of all its members (each member's share of it); its members
    are then evaluated one after another."""
    return sum(run_seconds(s_per_env_step, steps_per_episode, n, eval_episodes=e, s_per_eval_episode=s_per_eval_episode)
               for n, e in zip(episodes, eval_episodes, strict=True))


@dataclass(frozen=True)
class Probe:
    """What one probe measured."""

    s_per_env_step: float
    """Wall seconds per env step in the probe's second half, env steps of all its members counted
    (mean over the copies run side by side)."""
    steps_per_episode: float
    """Mean steps of the episodes its members finished in the probe's second half."""
    limit_steps_per_episode: float
    """Mean step limit of the tasks the run trains on."""
    s_per_eval_episode: float
    """Wall seconds per episode of the probe's learner evaluated on its city's held-out tasks."""


def _mean_step_limit(env, configs) -> float:
    """Mean step limit of the tasks ``env``'s samplers draw from."""
    limits = []
    for sub in getattr(env, "envs", [env]):  # a multi-world env holds one env per world
        idx = getattr(sub.sampler, "indices", None)
        idx = sub.tasks.indices(split="train") if idx is None else idx
        limits.append(configs.env.step_limit(sub.tasks.hops[idx]))
    return float(np.concatenate(limits).mean())


def _probe_once(unit: Sequence[RunSpec], episodes: int, threads: int) -> tuple[float, float, float, float]:
    """One probe: ``unit``'s runs trained together for ``episodes`` episodes each (a population, or a
    run alone), as the grid's worker would train them. Returns seconds per env step of all members
    and steps per episode in its second half, the mean step limit, and seconds per episode of its
    first member's held-out evaluation on ``threads`` torch threads (a grid worker's: training sets
    its own, ``TrainConfig.torch_threads``)."""
    configs = [run_configs(spec) for spec in unit]
    envs = [training_env(spec, c) for spec, c in zip(unit, configs)]
    members = [Member(env, replace(c.train, total_episodes=episodes, snapshot_episodes=(), progress=False),
                      evaluations=training_evaluations(spec, c, env)) for spec, c, env in zip(unit, configs, envs)]
    finished_at = {}  # update count after an iteration -> the time it ended (an iteration makes >= 1 update)
    results = train_population(members, configs[0].learner,
                               callback=lambda update, _: finished_at.setdefault(update, time.perf_counter()))
    log = pd.concat([r.log for r in results], ignore_index=True)
    env_steps = sum(r.env_steps for r in results)
    # An episode's `update` and `env_step` are its member's counts when the iteration it ended in began, i.e.
    # when the previous iteration's callback ran: the timed span starts at the iteration of the median episode.
    start = int(log["update"].sort_values().iloc[len(log) // 2])
    if start not in finished_at:  # the median episode ended in the first iteration: no earlier time point
        later, s_per_step = log, max(r.wall_s for r in results) / max(env_steps, 1)
    else:
        later = log[log["update"] >= start]
        steps_then = sum(_env_steps_at(r.log, start, r.env_steps) for r in results)
        last = max(r.updates for r in results)
        s_per_step = (finished_at[last] - finished_at[start]) / max(env_steps - steps_then, 1)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)  # copies on more threads than their cores would time oversubscription
    try:
        started = time.perf_counter()
        n_eval = len(held_out_evaluation(unit[0], configs[0], results[0].learner))
        s_per_eval_episode = (time.perf_counter() - started) / n_eval
    finally:
        torch.set_num_threads(before)
    return s_per_step, float(later["steps"].mean()), _mean_step_limit(envs[0], configs[0]), s_per_eval_episode


def _env_steps_at(log: pd.DataFrame, update: int, total: int) -> int:
    """A member's env steps when its iteration at ``update`` updates began: the ``env_step`` of its first
    episode from then on (``total``, its final count, if it finished none)."""
    later = log.loc[log["update"] >= update, "env_step"]
    return int(later.iloc[0]) if len(later) else total


def _probe_copy(args: tuple[tuple[RunSpec, ...], int, int]) -> tuple[float, float, float, float]:
    return _probe_once(*args)


def probe_run(unit: Sequence[RunSpec], *, episodes: int, copies: int = 1, cores: int | None = None) -> Probe:
    """Probe the training of ``unit`` (one run, or runs that train as one population) for ``episodes``
    episodes, ``copies`` copies side by side on ``cores`` cores (default: ``os.cpu_count()``), each
    evaluating on its share of them.

    The copies are the same unit (same seeds, the same episodes), forked once this process has
    built the unit's world, so they start together on warm caches.
    """
    threads = worker_threads(copies, cores)
    if copies == 1:
        return Probe(*_probe_once(unit, episodes, threads))
    training_env(unit[0], run_configs(unit[0]))  # builds the world once, in the study's cache the forks inherit
    with multiprocessing.get_context("fork").Pool(copies) as pool:
        results = pool.map(_probe_copy, [(tuple(unit), episodes, threads)] * copies)
    # the copies' episodes are identical; their times are averaged
    return Probe(float(np.mean([r[0] for r in results])), *results[0][1:3], float(np.mean([r[3] for r in results])))


@dataclass(frozen=True)
class TrainingEstimate:
    """What :func:`estimate_training` measured and extrapolated."""

    groups: pd.DataFrame
    """One row per (notebook, kind, method, switches) group: :data:`GROUP_COLUMNS`."""
    workers: int
    copies: int
    """Probe copies run side by side (:func:`sharing_copies`)."""
    notebook_wall_s: dict[str, float]
    """Per notebook, the makespan of its units of work still to do on ``workers`` workers (:func:`schedule_seconds`)."""
    notebook_wall_s_at_limit: dict[str, float]
    """The same if every episode ran to its step limit (the upper bound)."""

    @property
    def wall_s(self) -> float:
        """Training wall time: the notebooks' makespans, one notebook after another."""
        return float(sum(self.notebook_wall_s.values()))

    @property
    def wall_s_at_limit(self) -> float:
        """The same if every episode ran to its step limit (the upper bound)."""
        return float(sum(self.notebook_wall_s_at_limit.values()))

    @property
    def worker_s(self) -> float:
        """Training seconds of all runs still to do, summed over workers."""
        return float(self.groups["worker_s"].sum())

    def summary(self) -> str:
        """The per-group table and the totals, as printed by ``unav estimate``."""
        g = self.groups
        table = g.assign(s_per_env_step=(g["s_per_env_step"] * 1e6).round(1), s_per_episode=g["s_per_episode"].round(4),
                         **{c: g[c].round(1) for c in ("steps_per_episode", "limit_steps_per_episode")},
                         s_per_eval_episode=g["s_per_eval_episode"].round(4),
                         **{c: g[c].round(0) for c in ("eval_episodes", "eval_worker_s", "worker_s",
                                                       "worker_s_at_limit")})
        per_notebook = "".join(f"{name}: {s / 60:.1f} min\n" for name, s in self.notebook_wall_s.items() if name)
        return (f"{table.rename(columns={'s_per_env_step': 'us_per_env_step'}).to_string(index=False)}\n"
                f"{per_notebook}training still to do: {self.worker_s / 3600:.2f} worker-hours, "
                f"about {self.wall_s / 3600:.2f} h "
                f"on {self.workers} worker(s); at most {self.wall_s_at_limit / 3600:.2f} h if every episode ran to "
                f"its step limit (probes of {int(g['probe_episodes'].max())} episodes per member, {self.copies} units "
                f"side by side; "
                f"held-out evaluation {g['eval_worker_s'].sum() / 3600:.2f} worker-hours of it; planners and world "
                "building not counted)")

    def record(self) -> dict:
        """The estimate as plain JSON values (``unav reproduce`` keeps it in ``timings.json``)."""
        return {"workers": self.workers, "copies": self.copies, "wall_s": round(self.wall_s, 1),
                "wall_s_at_limit": round(self.wall_s_at_limit, 1), "worker_s": round(self.worker_s, 1),
                "notebooks_wall_s": {k: round(v, 1) for k, v in self.notebook_wall_s.items()},
                "groups": self.groups.replace({math.nan: None}).to_dict(orient="records")}


def estimate_training(specs: Sequence[RunSpec] | Mapping[str, Sequence[RunSpec]], *, workers: int,
                      probe_episodes: int = 300, cores: int | None = None, progress: bool = True
                      ) -> TrainingEstimate:
    """Estimate the training time of the learned runs among ``specs`` (planner runs are free).

    Parameters
    ----------
    specs
        The runs, e.g. :func:`~unav_core.study.runs.study_specs` plus
        :func:`~unav_core.study.runs.generalization_specs` of a study; or per notebook, in the
        order the notebooks run (:func:`~unav_core.study.profile_estimate.notebook_runs`).
    workers
        Units of work (runs alone or populations) trained at once, as the grid's workers.
    probe_episodes
        Episodes of each run of a group's probe (of each member, where it is a population).
    cores
        Cores of the machine the workers share (default: ``os.cpu_count()``).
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
    copies = sharing_copies(workers, cores)
    by_notebook = dict(specs) if isinstance(specs, Mapping) else {"": specs}
    groups: dict[tuple[str, str, str, str], list[RunSpec]] = {}
    counted: set[RunSpec] = set()
    for notebook, runs in by_notebook.items():
        for spec in dict.fromkeys(runs):
            if spec.kind != "plan_eval" and spec not in counted:  # trained by the first notebook listing it
                counted.add(spec)
                groups.setdefault((notebook, spec.kind, spec.method, cost_switches(spec)), []).append(spec)
    # one probe per (kind, method, switches) and unit size, whichever notebook
    probes: dict[tuple[str, str, str, int], Probe] = {}
    durations = {notebook: ([], []) for notebook in by_notebook}  # per unit: expected, every episode at the limit
    rows = []
    for (notebook, kind, method, switches), runs in tqdm(groups.items(), desc="probes", disable=not progress):
        to_run = {run_key(s): s for s in runs if not result_path(run_key(s)).exists()}
        units = [tuple(spec for _, spec in unit) for unit in units_of(to_run, run_spec.populations)]
        for unit in units:
            if (kind, method, switches, len(unit)) not in probes:
                probes[kind, method, switches, len(unit)] = probe_run(unit, episodes=probe_episodes, copies=copies,
                                                                      cores=cores)
        unit_s, limit_s, eval_counts, eval_s = [], [], [], 0.0
        for unit in units:
            probe = probes[kind, method, switches, len(unit)]
            episodes, eval_episodes = [own_training_episodes(s) for s in unit], [evaluation_episodes(s) for s in unit]
            for steps, out in ((probe.steps_per_episode, unit_s), (_limit_steps(probe), limit_s)):
                out.append(unit_seconds(probe.s_per_env_step, steps, episodes, eval_episodes,
                                        probe.s_per_eval_episode))
            eval_counts += eval_episodes
            eval_s += sum(eval_episodes) * probe.s_per_eval_episode
        durations[notebook][0].extend(unit_s)
        durations[notebook][1].extend(limit_s)
        members = max(map(len, units), default=0)
        probe = probes[kind, method, switches, members] if units else Probe(*[math.nan] * 4)
        rows.append(dict(zip(GROUP_COLUMNS, (
            notebook, kind, method, switches, len(runs), len(to_run), len(units), members,
            own_training_episodes(runs[0]), probe_episodes, probe.s_per_env_step, probe.steps_per_episode,
            _limit_steps(probe), probe.s_per_env_step * probe.steps_per_episode,
            float(np.mean(eval_counts)) if eval_counts else math.nan, probe.s_per_eval_episode, eval_s,
            sum(unit_s), sum(limit_s)), strict=True)))
    table = pd.DataFrame(rows, columns=list(GROUP_COLUMNS))
    return TrainingEstimate(table, workers, copies,
                            {nb: schedule_seconds(d[0], workers) for nb, d in durations.items()},
                            {nb: schedule_seconds(d[1], workers) for nb, d in durations.items()})


def _limit_steps(probe: Probe) -> float:
    """Steps per episode if every episode ran to its step limit (at least the steps measured)."""
    return max(probe.limit_steps_per_episode, probe.steps_per_episode)
