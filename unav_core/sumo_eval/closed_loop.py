"""The parent side of the closed loop: batches, background demand, child processes, results.

Tasks are grouped into batches by the traffic series and event timeline their scenario uses
(one SUMO run each; every episode of a batch drives in the same simulation, from its own start
time, under the same event realisation, drawn per batch from ``seed``). Several policies passed
together share the runs: each drives every task of the batch in the same simulation, the copies
of one task spread in time by :attr:`ClosedLoopConfig.ego_spacing_s` (so a study of ``P``
methods costs one SUMO run per batch, not ``P``). Each batch (a
:class:`~unav_core.sumo_eval.batch.BatchJob`) runs in a fresh interpreter
(:func:`unav_core.traffic.isolation.run_isolated`; libsumo allows one simulation per process);
``workers`` batches run at a time.

Faults: an episode that SUMO ends (teleport, removal, insertion impossible, TraCI error) is a
failed row with the reason, written by the child as soon as it ends. If the simulation itself
crashes, the episodes under way become failed rows (``"simulation crashed: ..."``) and the
tasks not yet started run again in a fresh process (up to ``max_restarts`` times). An error in
the policy or in this evaluator is raised, not recorded. With ``progress_dir`` every batch's
episodes stay in a JSON-lines file there, and a rerun with the same arguments only runs the
tasks that have no row yet.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import shutil
import tempfile
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..cache import atomic_path, cache_dir, config_key
from ..env import EnvConfig, NavWorld, RewardConfig
from ..tasks.scenario_types import SCENARIOS
from ..tasks.tasksets import GoalPool
from ..traffic import (
    LEVELS,
    SumoNetwork,
    TrafficConfig,
    TrafficSeries,
    libsumo_env,
    sumo_network,
    write_demand,
)
from ..traffic.isolation import run_isolated
from .batch import BatchJob, main
from .config import EPISODE_COLUMNS, ClosedLoopConfig
from .episode import PolicyFactory, Task

Policies = PolicyFactory | Mapping[str, PolicyFactory]
"""One policy factory, or several by name (they share the SUMO runs)."""


class ClosedLoopError(RuntimeError):
    """The policy or the evaluator failed inside the SUMO child process (not a SUMO fault)."""


def evaluate_closed_loop(world: NavWorld, policy_factory: Policies, tasks, *, seed: int,
                         config: ClosedLoopConfig | None = None, env_config: EnvConfig | None = None,
                         reward: RewardConfig | None = None, traffic_config: TrafficConfig | None = None,
                         workers: int = 1, progress_dir: Path | None = None) -> pd.DataFrame:
    """Drive a policy once through each task inside a running SUMO simulation of the city.

    Parameters
    ----------
    world
        The graph env's world (graph, tasks, traffic series and event timelines per scenario):
        the background demand is regenerated with the seed and length its traffic series was
        recorded with, and the events are its timelines.
    policy_factory
        One factory, or ``{name: factory}`` for several policies sharing the SUMO runs (each
        drives every task; see :attr:`ClosedLoopConfig.ego_spacing_s` for how their copies of a
        task are spread). A factory is ``policy_factory(graph) -> policy`` with ``act(obs, env)``
        (and optionally ``reset(n)``, ``observe(reward, terminated, truncated)``), called once per episode in the child
        process; it must pickle (a module-level function or class, or a ``functools.partial``).
        The policy sees a batch of one env: ``obs`` arrays of shape ``(1, ...)`` and a planner
        view with ``planner_state()``, ``sensed_edge_cost(0)``, ``free_flow_cost()``.
    tasks
        Task indices into ``world.tasks`` (each run once).
    seed
        Seed of the event realisation per batch, obstacle placement and sensor misses.
    config, env_config, reward, traffic_config
        SUMO settings, the env's settings (observation, sensor, step limit, turn-back) and reward
        the policy was trained with, and the traffic settings the world's series were recorded with
        (defaults: each class's defaults).
    workers
        Batches (SUMO processes) run at the same time.
    progress_dir
        Folder keeping each batch's episodes (resumable); a temporary folder if omitted.

    Returns
    -------
    pandas.DataFrame
        One row per policy and task (policies in the given order, then tasks in the order of
        ``tasks``): :data:`~unav_core.sumo_eval.EPISODE_COLUMNS`,
        ``graph_edges`` (roads entered), ``trace_lonlat`` (SUMO positions every 5 s) and
        ``background_collision_pct`` (share of the batch's background vehicles in a collision). Run
        statistics per batch (simulated and wall seconds, steps, obstacles placed, closures, all
        collisions) are in ``frame.attrs["batches"]``.

    Raises
    ------
    ValueError
        If a task index is invalid, no policy is given, or the traffic series do not match
        ``traffic_config``.
    TypeError
        If a policy factory does not pickle.
    ClosedLoopError
        If the policy (or the evaluator) raises inside the simulation.
    """
    config, env_config = config or ClosedLoopConfig(), env_config or EnvConfig()
    reward, traffic_config = reward or RewardConfig(), traffic_config or TrafficConfig()
    idx = _task_indices(world, tasks)
    factories = _factories(policy_factory)
    net = sumo_network(world.graph, config=traffic_config)
    jobs = _batches(world, net, idx, factories, seed=seed, config=config, env_config=env_config,
                    reward=reward, traffic_config=traffic_config)
    with tempfile.TemporaryDirectory(dir=cache_dir("sumo_eval", "runs")) as tmp:
        folder = Path(progress_dir) if progress_dir is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(max_workers=max(1, int(workers))) as pool:
            results = list(pool.map(lambda job: _run_job(job, folder, config.max_restarts), jobs))
    rows = {(r["policy"], r["task_index"]): {**r, "background_collision_pct": stats.get("background_collision_pct",
                                                                                         float("nan"))}
            for recs, stats in results for r in recs}
    frame = pd.DataFrame([rows[(name, int(i))] for name in factories for i in idx])
    frame.insert(0, "city", world.graph.city)
    frame.attrs["batches"] = [stats for _, stats in results]
    return frame


def _factories(policies: Policies) -> dict[str, PolicyFactory]:
    """``{name: factory}`` of ``policies`` (one factory: name ``""``), each checked to pickle."""
    factories = dict(policies) if isinstance(policies, Mapping) else {"": policies}
    if not factories:
        raise ValueError("policy_factory: an empty mapping; pass a policy factory or {name: factory}")
    for name, factory in factories.items():
        try:
            pickle.dumps(factory)
        except Exception as exc:
            raise TypeError(f"policy_factory {name + ': ' if name else ''}{factory!r} cannot be pickled ({exc}); it "
                            "runs in a SUMO child process: pass a module-level function or class, or a "
                            "functools.partial of one") from None
    return factories


def _task_indices(world: NavWorld, tasks) -> np.ndarray:
    idx = np.asarray(tasks)
    n = len(world.tasks)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"tasks must be a non-empty 1-D array of task indices, got {tasks!r}")
    if np.any((idx < 0) | (idx >= n)) or len(np.unique(idx)) != len(idx):
        raise ValueError(f"tasks must be distinct indices in 0..{n - 1} of {world.graph.city}'s task set, "
                         f"got {idx.tolist()}")
    return idx.astype(np.int64)


def demand_routes(net: SumoNetwork, series: TrafficSeries, *, config: TrafficConfig) -> Path | None:
    """The background routes ``series`` was recorded with (regenerated once with its seed, then cached);
    ``None`` for a series that is not a SUMO run (:meth:`TrafficSeries.free_flow`).

    Raises
    ------
    ValueError
        If the series was recorded with other demand or warm-up settings than ``config``.
    """
    meta = series.meta
    if series.level not in LEVELS or "seed" not in meta:
        return None
    if meta["warmup_s"] != config.warmup_s or meta["demand_veh_h_lane_km"] != config.demand(series.level):
        raise ValueError(f"{net.city}: the {series.level} traffic series was recorded with warm-up "
                         f"{meta['warmup_s']} s and {meta['demand_veh_h_lane_km']} veh/h/lane-km, traffic_config has "
                         f"{config.warmup_s} s and {config.demand(series.level)}: pass the TrafficConfig the world "
                         "was built with")
    key = config_key(net.key, series.level, config, float(meta["sim_seconds"]), int(meta["seed"]))
    target = cache_dir("sumo_eval", "demand") / f"{net.city}-{series.level}-{key}.rou.xml"
    if not target.exists():
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            routes, _ = write_demand(net, series.level, Path(tmp), config=config,
                                     sim_seconds=float(meta["sim_seconds"]), seed=int(meta["seed"]))
            with atomic_path(target) as out:
                shutil.copyfile(routes, out)
    return target


def _batches(world: NavWorld, net: SumoNetwork, idx: np.ndarray, factories: dict[str, PolicyFactory], *,
             seed: int, config: ClosedLoopConfig, env_config: EnvConfig, reward: RewardConfig,
             traffic_config: TrafficConfig) -> list[BatchJob]:
    """One job per (traffic series, event timeline) used by the tasks, keyed by everything it runs
    (network, demand, events, tasks, settings and the pickled policy factories); every policy drives
    every task of the job, policy ``p`` on the ``j``-th task of ``idx`` starting
    ``((p + j) mod P) * ego_spacing_s`` after the task's start time."""
    t = world.tasks
    sc = t.scenario[idx].astype(np.int64)
    groups: dict[tuple[int, int], list[int]] = {}
    for i, s in zip(idx.tolist(), sc.tolist()):
        groups.setdefault((int(world.scenario_traffic[s]), int(world.scenario_events[s])), []).append(i)
    horizon = world.n_intervals * world.interval_s
    position = {i: j for j, i in enumerate(idx.tolist())}
    n_policies = len(factories)
    jobs = []
    for (tl, el), members in sorted(groups.items()):
        series, events = world.traffic[tl], world.events[el]
        routes = demand_routes(net, series, config=traffic_config)
        offset = float(series.meta.get("warmup_s", 0.0)) if routes else 0.0
        r = int(np.random.default_rng([seed, tl, el]).integers(events.n_realisations))
        m = np.asarray(members, dtype=np.int64)
        rows, goal_row = np.unique(t.goal_index[m], return_inverse=True)
        goals = GoalPool(t.goal_pool[rows], np.asarray(t.dist_to_goal[rows]), np.asarray(t.next_edge[rows]))
        tasks = [_task(world, int(i), int(g), offset=offset, horizon=horizon, realisation=r, env_config=env_config,
                       policy=name, delay_s=((p + position[int(i)]) % n_policies) * config.ego_spacing_s)
                 for p, name in enumerate(factories) for i, g in zip(m, goal_row)]
        sumo_seed = int(series.meta.get("seed", seed))
        content = hashlib.sha256(pickle.dumps(sorted(factories.items())))
        for arr in (events.obstacle[r], events.closed[r], t.start[m], t.goal[m], t.traffic_time_s[m]):
            content.update(np.ascontiguousarray(arr).tobytes())
        key = config_key(net.key, str(routes), sumo_seed, r, seed, m, config, env_config, reward, content.hexdigest())
        jobs.append(BatchJob(
            key=key, city=world.graph.city, graph=world.graph, net_file=str(net.net_file),
            graph_to_sumo=net.graph_to_sumo, sumo_length=net.sumo_length, routes=str(routes) if routes else "",
            seed=sumo_seed, event_seed=seed, begin_s=max(0.0, math.floor(min(k.start_s for k in tasks) - offset)),
            t_offset_s=offset, interval_s=world.interval_s, obstacle=np.asarray(events.obstacle[r]),
            closed=np.asarray(events.closed[r]), tasks=tuple(tasks), goals=goals, config=config,
            env_config=env_config, reward=reward, n_levels=t.n_levels, factories=factories))
    return jobs


def _task(world: NavWorld, i: int, goal_row: int, *, offset: float, horizon: float, realisation: int,
          env_config: EnvConfig, policy: str, delay_s: float) -> Task:
    t = world.tasks
    hops = int(t.hops[i])
    scen = int(t.scenario[i])
    closures = ()
    if SCENARIOS[scen].route_closures:
        closures = tuple(max(1, math.ceil(f * hops)) for f in env_config.route_closure_at)
    return Task(index=i, start=int(t.start[i]), goal=int(t.goal[i]), goal_row=goal_row, hops=hops,
                limit=env_config.step_limit(hops), level=int(t.level[i]), scenario=scen,
                shortest_m=float(t.shortest_m[i]),
                start_s=offset + float(np.mod(t.traffic_time_s[i], horizon)) + delay_s,
                closure_steps=closures, realisation=realisation, policy=policy)


def _run_job(job: BatchJob, folder: Path, max_restarts: int) -> tuple[list[dict], dict]:
    """Run one batch (restarting after crashes); returns its episode rows and run statistics."""
    log = folder / f"batch-{job.key}.jsonl"
    tasks = {(k.policy, k.index): k for k in job.tasks}
    records = _read_lines(log)
    done, stats = _episodes(records, tasks), _last_stats(records)
    message, attempts = "", 0
    while len(done) < len(tasks) and attempts <= max_restarts:
        rc, stderr = _run_child(replace(job, tasks=tuple(k for i, k in tasks.items() if i not in done)), log)
        new = _read_lines(log)[len(records):]
        records += new
        error = next((r for r in new if r["kind"] == "error"), None)
        if error is not None:
            raise ClosedLoopError(f"{job.city}: the policy or the closed-loop evaluator failed inside the SUMO "
                                  f"run:\n{error['message']}")
        done.update(_episodes(new, tasks))
        stats = _last_stats(records)
        if len(done) == len(tasks):
            break
        crash = next((r["message"] for r in new if r["kind"] == "crash"), None)
        message = crash or f"SUMO process exited with code {rc}" + (f": {stderr[-1500:]}" if stderr else "")
        under_way = sorted({(r["policy"], r["task_index"]) for r in new if r["kind"] == "start"} - set(done))
        lost = [{"kind": "episode", **_failed_row(tasks[i], f"simulation crashed: {message}")} for i in under_way]
        _append(log, lost)
        records += lost
        done.update(_episodes(lost, tasks))
        attempts += 1
    for i, k in tasks.items():
        if i not in done:
            done[i] = _failed_row(k, f"simulation crashed: not run after {max_restarts} restarts: {message}")
    return [done[i] for i in tasks], stats


def _run_child(job: BatchJob, log: Path) -> tuple[int, str]:
    """Run ``job`` in a fresh interpreter appending to ``log``; returns its exit code and stderr."""
    _append(log, [])
    run = run_isolated(main, job, str(log), folder=log.parent, env=libsumo_env())
    return run.returncode, run.stderr


def _append(log: Path, records: list[dict]) -> None:
    """Append ``records`` to ``log``, first ending a line a crashed child left unfinished."""
    with open(log, "a+b") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell():
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                fh.write(b"\n")
        for r in records:
            fh.write((json.dumps(r) + "\n").encode())
        fh.flush()
        os.fsync(fh.fileno())


def _read_lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut short by a crash
    return out


def _episodes(records: list[dict], tasks: dict[tuple[str, int], Task]) -> dict[tuple[str, int], dict]:
    return {(r["policy"], r["task_index"]): {k: v for k, v in r.items() if k != "kind"}
            for r in records if r["kind"] == "episode" and (r["policy"], r["task_index"]) in tasks}


def _last_stats(records: list[dict]) -> dict:
    stats = [r for r in records if r["kind"] == "done"]
    return {k: v for k, v in stats[-1].items() if k != "kind"} if stats else {}


def _failed_row(task: Task, reason: str) -> dict:
    row = {c: None for c in EPISODE_COLUMNS}
    row.update(policy=task.policy, task_index=task.index, scenario=task.scenario, level=task.level,
               realisation=task.realisation, success=False, collision=False, truncated=False, failed=True,
               reason=reason,
               travel_time_s=float("nan"), path_length_m=float("nan"), graph_path_m=float("nan"),
               shortest_length_m=task.shortest_m, steps=0, waits=0, turnbacks=0, bridged_edges=0, ego_follow_s=0.0,
               start_s=task.start_s, end_s=float("nan"), graph_edges=[], trace_lonlat=[])
    row["return"] = float("nan")
    return row
