"""One SUMO run of the closed loop (a :class:`BatchJob`): background traffic, events and a batch of ego episodes.

Runs in a fresh interpreter (:func:`unav_core.traffic.isolation.run_isolated` calls :func:`main`;
libsumo allows one simulation per process). Every ego episode of the batch, of every policy,
drives in the same simulation, each starting at its own start time (see
:attr:`ClosedLoopConfig.ego_spacing_s`). Each finished episode is appended to the batch's
JSON-lines log at once (flushed and fsynced), and the start of each episode is logged before it
runs, so a crash loses nothing that finished and tells the parent which episodes were under way.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..env import EnvConfig, RewardConfig
from ..env.observation import ObservationBuilder
from ..maps.graph import RoadGraph
from ..tasks.tasksets import GoalPool
from .config import ClosedLoopConfig
from .ego import Ego
from .episode import EGO_TYPE, Outcome, PolicyFactory, StepEvents, Task, World
from .live import EGO_PREFIX, OBSTACLE_PREFIX, EventRealiser, LiveNetwork


@dataclass(frozen=True, eq=False)
class BatchJob:
    """Everything one closed-loop SUMO run needs (built by the parent, :mod:`unav_core.sumo_eval.closed_loop`)."""

    key: str
    """Content key of the run (network, demand, events, tasks, settings, policies): its log's name."""
    city: str
    graph: RoadGraph
    net_file: str
    """The SUMO network file."""
    graph_to_sumo: list[list[str]]
    """SUMO edges of each graph edge (:attr:`unav_core.traffic.SumoNetwork.graph_to_sumo`)."""
    sumo_length: dict[str, float]
    """Length of each SUMO edge."""
    routes: str
    """The background demand's route file ("" for an empty network)."""
    seed: int
    """SUMO's random seed (the traffic series' own)."""
    event_seed: int
    """Seed of the events' realisation in SUMO and of the egos' sensor misses."""
    begin_s: float
    """SUMO time the run starts at (just before the first ego's start)."""
    t_offset_s: float
    """SUMO time of the traffic series' time 0 (its warm-up)."""
    interval_s: float
    obstacle: np.ndarray
    """``(T, m)`` obstacle codes of the drawn event realisation."""
    closed: np.ndarray
    """``(T, m)`` closures of the drawn event realisation."""
    tasks: tuple[Task, ...]
    """The episodes to drive, every policy's copies."""
    goals: GoalPool
    """The goals of the tasks (distances and next roads, for shaping and route closures)."""
    config: ClosedLoopConfig
    env_config: EnvConfig
    reward: RewardConfig
    n_levels: int
    factories: Mapping[str, PolicyFactory]
    """Policy factory by name (called in the child)."""


OURS = (EGO_PREFIX, OBSTACLE_PREFIX)
EXIT_CRASH, EXIT_ERROR = 2, 3
"""Child exit codes: the simulation crashed (the parent may restart it) / an error in the policy
or the evaluator itself (the parent raises it)."""


class _Log:
    """Append-only JSON-lines file (an open text file), each line durable once written."""

    def __init__(self, fh) -> None:
        self.fh = fh

    def write(self, record: dict) -> None:
        self.fh.write(json.dumps(record) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())


def run_batch(job: BatchJob, log: _Log) -> dict:
    """Simulate ``job``; returns run statistics:
    simulated and wall seconds, the wall seconds inside ``simulationStep`` (``sumo_s``) and outside it
    (``ego_s``: reading SUMO, realising events, the egos' observations and decisions), collisions of all
    vehicles by type, the share of background vehicles that were in a collision (SUMO's own baseline
    for the egos' collision rate), events realised."""
    import libsumo as ts

    cfg, env_cfg, graph = job.config, job.env_config, job.graph
    args = ["sumo", "-n", job.net_file, "--begin", f"{job.begin_s:g}", "--seed", str(job.seed), *cfg.sumo_options()]
    if job.routes:
        args += ["-r", job.routes]
    t0 = time.perf_counter()
    ts.start(args)
    ts.vehicletype.copy("DEFAULT_VEHTYPE", EGO_TYPE)
    live = LiveNetwork(ts, graph, job.graph_to_sumo, job.sumo_length, min_speed_mps=env_cfg.min_speed_mps)
    events = EventRealiser(ts, live, job.obstacle, job.closed, interval_s=job.interval_s, t_offset_s=job.t_offset_s,
                           config=cfg, seed=job.event_seed)
    world = World(ts=ts, graph=graph, live=live, events=events, builder=ObservationBuilder(graph, env_cfg),
                  goals=job.goals, env=env_cfg, reward=job.reward, config=cfg, interval_s=job.interval_s,
                  t_offset_s=job.t_offset_s, n_levels=job.n_levels, seed=job.event_seed)
    factories = job.factories
    pending: list[Task] = sorted(job.tasks, key=lambda k: (k.start_s, k.policy, k.index))
    active: list[Ego] = []
    steps = 0
    collisions: dict[str, int] = {}  # by 'collider type->victim type'
    uid = 0
    sumo_s = ego_s = 0.0
    background, crashed = 0, set()  # background vehicles inserted / in a collision
    while pending or active:
        t1 = time.perf_counter()
        ts.simulationStep()
        t2 = time.perf_counter()
        sumo_s += t2 - t1
        steps += 1
        t = ts.simulation.getTime()
        live.new_step()
        departed = set(ts.simulation.getDepartedIDList())
        events.departed(departed)
        background += sum(not v.startswith(OURS) for v in departed)
        collided: dict[str, str] = {}
        for c in ts.simulation.getCollisions():
            pair = f"{c.colliderType}->{c.victimType}"
            collisions[pair] = collisions.get(pair, 0) + 1
            collided[c.collider] = f"{c.victimType} ({c.type})"
            collided[c.victim] = f"{c.colliderType} ({c.type})"
            crashed.update(v for v in (c.collider, c.victim) if not v.startswith(OURS))
        waiting = any(e.added_at is not None and not e.inserted for e in active)
        step = StepEvents(pending=set(ts.simulation.getPendingVehicles()) if waiting else set(), departed=departed,
                          arrived=set(ts.simulation.getArrivedIDList()),
                          teleported=set(ts.simulation.getStartingTeleportIDList()), collided=collided,
                          newly_closed=events.update(t), egos=len(active))
        while pending and pending[0].start_s <= t + 1e-9:
            task = pending.pop(0)
            log.write({"kind": "start", "policy": task.policy, "task_index": task.index})
            active.append(Ego(world, task, factories[task.policy](graph), uid))
            uid += 1
        for ego in active:
            try:
                ego.after_step(t, step)
                if ego.outcome is None and t - ego.task.start_s > cfg.max_episode_s:
                    ego.abort(t, Outcome(truncated=True, reason="time limit"))
                ego.drive(t)
            except ts.TraCIException as exc:
                gone = ego.inserted and ego.vid not in ts.vehicle.getIDList()
                ego.abort(t, Outcome(failed=True, reason="ego removed" if gone else f"sumo error: {exc}"))
        for ego in [e for e in active if e.outcome is not None]:
            log.write({"kind": "episode", **ego.record()})
            active.remove(ego)
        ego_s += time.perf_counter() - t2
    wall = time.perf_counter() - t0
    sim_s = ts.simulation.getTime() - job.begin_s
    ts.close()
    return {"kind": "done", "sim_s": sim_s, "wall_s": wall, "sumo_s": sumo_s, "ego_s": ego_s, "steps": steps,
            "episodes": uid, "collisions": collisions, "background_vehicles": background,
            "background_collision_pct": 100.0 * len(crashed) / max(background, 1), **events.stats}


def main(job: BatchJob, out_file: str) -> int:
    """The child's call (in a fresh interpreter, with :func:`unav_core.traffic.libsumo_env`): run
    ``job``, log episodes to ``out_file``; the exit code tells the parent how it ended."""
    import libsumo

    with open(out_file, "a", encoding="utf-8") as out:
        log = _Log(out)
        try:
            if "torch" in sys.modules:  # a learned policy: one process is one core (small nets, batch of one)
                sys.modules["torch"].set_num_threads(1)
            log.write(run_batch(job, log))
            return 0
        except (libsumo.FatalTraCIError, libsumo.TraCIException) as exc:
            # outside an ego's episode (starting SUMO, realising events) or SUMO itself gone
            log.write({"kind": "crash", "message": f"{type(exc).__name__}: {exc}"})
            return EXIT_CRASH
        except Exception:
            log.write({"kind": "error", "message": traceback.format_exc()})
            return EXIT_ERROR
