"""Measured estimate of a profile's training time, before it runs.

Runs that train alike — one method, one run kind (``train_eval``, ``loco``, ``spatial``,
``budget``), the same :data:`COST_SWITCHES`, one city — cost about the same per env step and
per episode; methods do not (a discrete-SAC step costs several PPO steps: it takes gradient steps
every env step), nor do cities (their tasks are of other lengths). :func:`estimate_training`
probes each such group on the training envs of its runs still to do (their real world, sampler,
reward and learner; nothing is written to the cache), and predicts a run's time as

    run seconds = (episodes × steps per episode + extra env steps) × seconds per env step.

* **Units of work, as the grid cuts them.** The grid trains runs that differ only by seed as one
  population, at most the profile's seeds together,
  every other run alone: :func:`~unav_core.study.grid.executors.units_of` with the study's rule
  (``run_spec.populations``: :func:`~unav_core.study.runs.kinds.population_key`). The estimate cuts
  each group's runs still to do with the same call, and a group's probe trains one of its units:
  a population of that unit's runs (:func:`~unav_core.agents.train.train_population`, each member
  with its own env and seed, as :func:`~unav_core.study.runs.kinds.run_population` builds them), or the
  run alone. A group with units of several sizes is probed once per size.
* **Seconds per env step** are measured in the probe's second half (start-up and SAC's replay
  warm-up fall in the first): its wall time over the env steps of all its members, i.e. the
  population's wall time shared among its members, as the grid records a member's seconds
  (for a run alone, its own seconds per env step). The probes run ``min(workers, cores)`` units
  side by side in forked processes (:func:`sharing_copies`; two cities of a group, or two groups),
  as the grid's workers run that many units on the cores of one machine at once: each probe
  carries the slow-down of shared caches and memory bandwidth. Seconds per env step hardly change
  over training (a PPO update follows every ``rollout_steps × N`` env steps, SAC takes a fixed
  number of gradient steps per env step), except where an update follows every episode (Algorithm
  1): there they follow the length of the episodes.
* **Steps per episode** are the rate at which a run's env steps grow with its finished episodes in
  the probe's second half: its env steps there over the episodes that ended there (all members).
  That is more than the mean length of those episodes: with N envs under way, the short episodes
  of a window end first, and the env steps of the episodes still running at the end count too.
  The episodes of the probe's first half are shorter (the curriculum's first levels, a policy
  still learning to move); what the probe's whole length adds beyond its episodes × that rate is
  a run's **extra env steps**, per member (negative where the short early episodes outweigh the
  envs under way at the end). Lengths may still change later in a run: a policy that learns
  reaches goals sooner, one that collapses into waiting runs every episode to its step limit (as
  some SAC runs do). The estimate therefore also gives an upper bound, every episode at the mean
  step limit of the tasks the run trains on (``limit_steps_per_episode``; the env's sampler pool:
  a uniform sampler's ``indices``, else each world's training split).
* **Planners** (``plan_eval`` runs) only evaluate: each (method, switches, city) is probed on the
  first :data:`PLANNER_PROBE_TASKS` held-out tasks of each of its scenarios
  (:func:`~unav_core.study.runs.kinds.planner_evaluation`), side by side with the other probes as the
  grid's workers evaluate them, and a run costs its evaluation episodes × the probe's seconds per
  episode (a planner that replans searches at every step).
* **Held-out evaluation** after training: the probe's (first) learner is evaluated as the run
  evaluates its own city (greedy, every scenario's held-out tasks, side by side as its training
  was, on a grid worker's share of the cores:
  :func:`~unav_core.study.grid.executors.worker_threads`), and a run's evaluation costs its episodes
  (:func:`~unav_core.study.runs.kinds.evaluation_episodes`: greedy and stochastic, transfer cities,
  budget checkpoints) × the probe's seconds per evaluation episode.
* **A unit's wall time** is the sum of its runs' seconds (:func:`unit_seconds`): a population's
  members train at the population's pace, then are evaluated one after another in its worker.

A group's runs are skipped where a stored result exists (the grid skips them too). Runs may be
given per notebook (a mapping, notebook name → its runs; a run listed by several notebooks counts
in the first, which trains it): each notebook's wall time on W workers is the longest-first greedy
schedule of its units (:func:`schedule_seconds`), and the notebooks run one after another, so the
total is their sum. ``unav reproduce`` reads the per-notebook times for its running ETA.

Not counted: building the worlds (SUMO traffic, task sets; ``unav reproduce`` builds them before it
estimates).
``unav estimate`` prints every group's probe so a reader can judge, and ``unav reproduce``
records the estimate in ``timings.json`` beside the measured times.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import multiprocessing
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from ...agents.train import train_population
from ..grid.executors import units_of, worker_threads
from ..grid.runner import result_path, run_key
from ..registry.spec import RunSpec
from ..runs.kinds import (
    evaluation_episodes,
    held_out_evaluation,
    own_training_episodes,
    planner_evaluation,
    probe_members,
    run_configs,
    run_spec,
    training_env,
)

GROUP_COLUMNS = ("notebook", "kind", "method", "switches", "city", "runs", "to_run", "units", "members",
                 "episodes", "probe_episodes",
                 "s_per_env_step", "steps_per_episode", "extra_env_steps", "limit_steps_per_episode", "s_per_episode",
                 "eval_episodes", "s_per_eval_episode", "eval_worker_s", "worker_s", "worker_s_at_limit")
"""Columns of :attr:`TrainingEstimate.groups`, one row per (notebook, kind, method, switches, city) group
(``notebook`` is "" where the runs were given as one sequence; ``units``: the grid's units of work of
the runs still to do; ``members``: runs in the largest of them (1: each run alone, 0: nothing to do),
whose probe the row's per-step and per-episode columns show (planners: no env steps, their
evaluation only); ``eval_episodes`` per run still to do; ``worker_s`` counts training and evaluation,
``eval_worker_s`` the evaluation alone)."""

COST_SWITCHES = ("ppo.schedule", "ppo.bptt_steps", "ppo.episode_minibatch", "ppo.use_lstm", "env.local_map",
                 "env.local_map_hops", "curriculum.signal", "events.closure_multiplier", "events.obstacle_multiplier")
"""Run overrides that change the cost of an env step or the length of an episode (the update schedule,
memory length, network, local-map encoder, the curriculum's evaluation rounds; the rates of closures and
obstacles, which end episodes in collisions sooner): runs that differ in one of them are probed apart;
other overrides (reward constants, learning rates, sensor noise) leave both about alone (measured on the
quick profile's mechanism ladders: within the spread of seeds)."""

PLANNER_PROBE_TASKS = 10
"""Held-out tasks per scenario a planner's probe drives."""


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


def run_seconds(s_per_env_step: float, steps_per_episode: float, episodes: int, *, extra_env_steps: float = 0.0,
                eval_episodes: int = 0, s_per_eval_episode: float = 0.0) -> float:
    """Seconds of one run: ``(episodes × steps_per_episode + extra_env_steps) × s_per_env_step`` of
    training (none for a run of no episodes), plus ``eval_episodes × s_per_eval_episode`` of held-out
    evaluation."""
    env_steps = episodes * steps_per_episode + extra_env_steps if episodes else 0.0
    return max(env_steps, 0.0) * s_per_env_step + eval_episodes * s_per_eval_episode


def unit_seconds(s_per_env_step: float, steps_per_episode: float, episodes: Sequence[int],
                 eval_episodes: Sequence[int], s_per_eval_episode: float, *, extra_env_steps: float = 0.0) -> float:
    """Wall seconds of one unit of work: its runs' :func:`run_seconds` (``episodes`` and
    ``eval_episodes`` one per run) at the unit's pace, summed. For a population ``s_per_env_step``
    is its wall time per env step of all its members (each member's share of it); its members
    are then evaluated one after another."""
    return sum(run_seconds(s_per_env_step, steps_per_episode, n, extra_env_steps=extra_env_steps, eval_episodes=e,
                           s_per_eval_episode=s_per_eval_episode)
               for n, e in zip(episodes, eval_episodes, strict=True))


@dataclass(frozen=True)
class Probe:
    """What one probe measured."""

    s_per_env_step: float
    """Wall seconds per env step in the probe's second half, env steps of all its members counted
    (with another unit trained side by side, as the grid's workers share the cores)."""
    steps_per_episode: float
    """Env steps per finished episode in the probe's second half (all members)."""
    extra_env_steps: float
    """Per member: its env steps over the whole probe beyond its finished episodes × ``steps_per_episode``."""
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


def _probe_once(unit: Sequence[RunSpec], episodes: int, threads: int) -> Probe:
    """One probe: ``unit``'s runs trained together for ``episodes`` episodes each (a population, or a
    run alone), as the grid's worker would train them: seconds per env step of all members and
    steps per episode in its second half, extra env steps per member, the mean step limit, and
    seconds per episode of its first member's held-out evaluation on ``threads`` torch threads (a
    grid worker's: training sets its own, ``TrainConfig.torch_threads``)."""
    configs = [run_configs(spec) for spec in unit]
    members = probe_members(unit, total_episodes=episodes, snapshot_episodes=(), progress=False)
    envs = [m.env for m in members]
    finished_at = {}  # update count after an iteration -> the time it ended (an iteration makes >= 1 update)
    results = train_population(members, configs[0].learner,
                               callback=lambda update, _: finished_at.setdefault(update, time.perf_counter()))
    log = pd.concat([r.log for r in results], ignore_index=True)
    env_steps = sum(r.env_steps for r in results)
    # An episode's `update` and `env_step` are its member's counts when the iteration it ended in began, i.e.
    # when the previous iteration's callback ran: the timed span starts at the iteration of the median episode.
    start = int(log["update"].sort_values().iloc[len(log) // 2])
    if start not in finished_at:  # the median episode ended in the first iteration: no earlier time point
        later, steps_then, s_per_step = log, 0, max(r.wall_s for r in results) / max(env_steps, 1)
    else:
        later = log[log["update"] >= start]
        steps_then = sum(_env_steps_at(r.log, start, r.env_steps) for r in results)
        last = max(r.updates for r in results)
        s_per_step = (finished_at[last] - finished_at[start]) / max(env_steps - steps_then, 1)
    steps_per_episode, extra_env_steps = episode_steps(env_steps, steps_then, len(log), len(later), len(results))
    before = torch.get_num_threads()
    torch.set_num_threads(threads)  # copies on more threads than their cores would time oversubscription
    try:
        started = time.perf_counter()
        n_eval = len(held_out_evaluation(unit[0], configs[0], results[0].learner))
        s_per_eval_episode = (time.perf_counter() - started) / n_eval
    finally:
        torch.set_num_threads(before)
    return Probe(s_per_step, steps_per_episode, extra_env_steps, _mean_step_limit(envs[0], configs[0]),
                 s_per_eval_episode)


def episode_steps(env_steps: int, steps_then: int, episodes: int, later_episodes: int, members: int
                  ) -> tuple[float, float]:
    """A probe's steps per episode and extra env steps per member (:class:`Probe`).

    Parameters
    ----------
    env_steps
        Env steps of all members over the whole probe.
    steps_then
        Their env steps when its second half began.
    episodes, later_episodes
        Episodes they finished in all, and in the second half.
    members
        Members of the probed unit.
    """
    rate = (env_steps - steps_then) / max(later_episodes, 1)
    return rate, (env_steps - rate * episodes) / members


def _probe_planner(spec: RunSpec) -> Probe:
    """A planner's probe: seconds per episode of its evaluation on :data:`PLANNER_PROBE_TASKS` tasks per scenario."""
    started = time.perf_counter()
    n_episodes = len(planner_evaluation(spec, max_tasks=PLANNER_PROBE_TASKS))
    return Probe(0.0, 0.0, 0.0, 0.0, (time.perf_counter() - started) / n_episodes)


def _env_steps_at(log: pd.DataFrame, update: int, total: int) -> int:
    """A member's env steps when its iteration at ``update`` updates began: the ``env_step`` of its first
    episode from then on (``total``, its final count, if it finished none)."""
    later = log.loc[log["update"] >= update, "env_step"]
    return int(later.iloc[0]) if len(later) else total


def _probe_unit(args: tuple[tuple[RunSpec, ...], int, int]) -> Probe:
    """One unit's probe: a planner's evaluation (:func:`_probe_planner`) or a learned unit's training."""
    unit, episodes, threads = args
    return _probe_planner(unit[0]) if unit[0].kind == "plan_eval" else _probe_once(unit, episodes, threads)


def probe_units(units: Sequence[Sequence[RunSpec]], *, episodes: int, copies: int = 1, cores: int | None = None,
                progress: bool = False) -> list[Probe]:
    """Probe each of ``units`` (a run alone, or runs that train as one population; a planner's
    evaluation): learned units for ``episodes`` episodes, ``copies`` units side by side on
    ``cores`` cores (default: ``os.cpu_count()``), each evaluating on its share of them.

    Side by side, the units run in forked processes once this process has built the learned units'
    worlds, so they start on warm caches. Where the last round has fewer units than ``copies``, the
    first units run again beside them (those second probes are dropped), so every probe shares the
    cores as the grid does.
    """
    threads = worker_threads(copies, cores)
    units = [tuple(u) for u in units]
    padded = units + units[:-len(units) % copies]  # (-n) % copies units more make the last round whole
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(tqdm(total=len(units), desc="probes", disable=not progress))
        if copies == 1:
            probe_map = map
        else:
            for unit in units:  # builds the world once, in the study's cache the forks inherit
                if unit[0].kind != "plan_eval":
                    training_env(unit[0], run_configs(unit[0]))
            probe_map = stack.enter_context(multiprocessing.get_context("fork").Pool(copies)).imap
        probes = []
        for probe in probe_map(_probe_unit, [(u, episodes, threads) for u in padded]):
            probes.append(probe)
            bar.update(int(len(probes) <= len(units)))
    return probes[:len(units)]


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
                f"held-out evaluation and planners {g['eval_worker_s'].sum() / 3600:.2f} worker-hours of it; world "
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
    """Estimate the training and evaluation time of the runs among ``specs`` (a planner's: its evaluation).

    Parameters
    ----------
    specs
        The runs, e.g. :func:`~unav_core.study.runs.kinds.study_specs` plus
        :func:`~unav_core.study.runs.kinds.generalization_specs` of a study; or per notebook, in the
        order the notebooks run (:func:`~unav_core.study.experiments.profile_estimate.notebook_runs`).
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
    groups: dict[tuple[str, str, str, str, str], list[RunSpec]] = {}
    counted: set[RunSpec] = set()
    for notebook, runs in by_notebook.items():
        for spec in dict.fromkeys(runs):
            if spec not in counted:  # trained (or evaluated) by the first notebook listing it
                counted.add(spec)
                groups.setdefault((notebook, spec.kind, spec.method, cost_switches(spec), spec.city), []).append(spec)
    # the grid's units of work still to do per group; one probe per (kind, method, switches, city) and unit size
    group_units = {}
    for key, runs in groups.items():
        to_run = {run_key(s): s for s in runs if not result_path(run_key(s)).exists()}
        units = units_of(to_run, run_spec.populations)
        group_units[key] = (to_run, [tuple(spec for _, spec in unit) for unit in units])
    needed: dict[tuple[str, str, str, str, int], tuple[RunSpec, ...]] = {}  # (kind, method, switches, city, size)
    for (_, *probe_key), (_, units) in group_units.items():
        for unit in units:
            needed.setdefault((*probe_key, len(unit)), unit)
    probes = dict(zip(needed, probe_units(list(needed.values()), episodes=probe_episodes, copies=copies,
                                          cores=cores, progress=progress), strict=True))
    durations = {notebook: ([], []) for notebook in by_notebook}  # per unit: expected, every episode at the limit
    rows = []
    for (notebook, kind, method, switches, city), runs in groups.items():
        to_run, units = group_units[notebook, kind, method, switches, city]
        unit_s, limit_s, eval_counts, eval_s = [], [], [], 0.0
        for unit in units:
            probe = probes[kind, method, switches, city, len(unit)]
            episodes, eval_episodes = [own_training_episodes(s) for s in unit], [evaluation_episodes(s) for s in unit]
            for steps, out in ((probe.steps_per_episode, unit_s), (_limit_steps(probe), limit_s)):
                out.append(unit_seconds(probe.s_per_env_step, steps, episodes, eval_episodes,
                                        probe.s_per_eval_episode, extra_env_steps=probe.extra_env_steps))
            eval_counts += eval_episodes
            eval_s += sum(eval_episodes) * probe.s_per_eval_episode
        durations[notebook][0].extend(unit_s)
        durations[notebook][1].extend(limit_s)
        members = max(map(len, units), default=0)
        probe = probes[kind, method, switches, city, members] if units else Probe(*[math.nan] * 5)
        rows.append(dict(zip(GROUP_COLUMNS, (
            notebook, kind, method, switches, city, len(runs), len(to_run), len(units), members,
            own_training_episodes(runs[0]), probe_episodes if kind != "plan_eval" else 0, probe.s_per_env_step,
            probe.steps_per_episode, probe.extra_env_steps, _limit_steps(probe),
            probe.s_per_env_step * probe.steps_per_episode,
            float(np.mean(eval_counts)) if eval_counts else math.nan, probe.s_per_eval_episode, eval_s,
            sum(unit_s), sum(limit_s)), strict=True)))
    table = pd.DataFrame(rows, columns=list(GROUP_COLUMNS))
    return TrainingEstimate(table, workers, copies,
                            {nb: schedule_seconds(d[0], workers) for nb, d in durations.items()},
                            {nb: schedule_seconds(d[1], workers) for nb, d in durations.items()})


def _limit_steps(probe: Probe) -> float:
    """Steps per episode if every episode ran to its step limit (at least the steps measured)."""
    return max(probe.limit_steps_per_episode, probe.steps_per_episode)
