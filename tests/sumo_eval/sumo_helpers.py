"""Shared by the closed-loop SUMO tests (the Erbil crop is ``sumo_crop`` in tests/conftest.py): its
world, the env's observation to compare with, and the scripted policies. The policies run in the SUMO
child process, which imports them from this module by name, and report what they saw through files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from unav_core.agents.astar import AStarPlanner
from unav_core.env import EnvConfig, NavEnv, NavWorld, no_events
from unav_core.env.config import ROAD_FEATURES

F = {name: i for i, name in enumerate(ROAD_FEATURES)}
GEOMETRY = ("rel_cos", "rel_sin", "length", "highway", "major", "minor", "next_degree", "u_turn", "valid",
            "end_goal_dist")
NO_MISS = EnvConfig(sensor_miss_rate=0.0)


class Recorder(AStarPlanner):
    """A* that logs every observation, its action, the chosen road and the SUMO route to ``out``."""

    def __init__(self, graph, *, out: str):
        super().__init__(graph)
        self.out = Path(out)

    def act(self, obs, env):
        import libsumo

        a = int(super().act(obs, env)[0])
        node = int(env.planner_state()["node"][0])
        vid = env.vehicle_id
        running = vid in libsumo.vehicle.getIDList()
        k = obs["action_mask"].shape[1] - 1
        rec = {"vid": vid, "node": node, "action": a, "edge": int(self.graph.out_edges[node, a]) if a < k else -1,
               "route": list(libsumo.vehicle.getRoute(vid)) if running else [],
               "obs": {k: v[0].tolist() for k, v in obs.items()}}
        with open(self.out / f"{vid}.jsonl", "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")
        return np.array([a])


class Waits(AStarPlanner):
    """A* that waits at its first decision (before the vehicle is on the road) and at its first
    decision on the road from the fourth on, and logs whether SUMO holds the vehicle stopped when
    the decision after that second wait comes."""

    def __init__(self, graph, *, out: str):
        super().__init__(graph)
        self.out, self.calls, self.second = Path(out), 0, None

    def act(self, obs, env):
        import libsumo

        self.calls += 1
        wait = obs["action_mask"].shape[1] - 1
        self.times = getattr(self, "times", []) + [float(env.planner_state()["time_s"][0])]
        if self.second is not None and self.calls == self.second + 1:
            (self.out / f"{env.vehicle_id}.json").write_text(json.dumps(
                {"stopped": bool(libsumo.vehicle.isStopped(env.vehicle_id)), "last_wait": float(obs["ego"][0, 4]),
                 "times": self.times, "second": self.second}))
        if self.second is None and self.calls >= 4 and env.vehicle_id in libsumo.vehicle.getIDList():
            self.second = self.calls
        return np.array([wait]) if self.calls == 1 or self.calls == self.second else super().act(obs, env)


class RemovesItself(AStarPlanner):
    """A* whose vehicle is taken out of SUMO (``vehicle.remove``) from its third decision on, once on the road."""

    def act(self, obs, env):
        import libsumo

        self.calls = getattr(self, "calls", 0) + 1
        if self.calls >= 3 and env.vehicle_id in libsumo.vehicle.getIDList():
            libsumo.vehicle.remove(env.vehicle_id)
        return super().act(obs, env)


class KillsSumo(AStarPlanner):
    """A* that makes the whole SUMO process die at the second decision of task ``task``."""

    def __init__(self, graph, *, task: int):
        super().__init__(graph)
        self.task, self.calls = task, 0

    def act(self, obs, env):
        self.calls += 1
        if self.calls == 2 and env.vehicle_id.endswith(f"_{self.task}"):
            os._exit(7)
        return super().act(obs, env)


class Illegal(AStarPlanner):
    """Returns a masked action (a policy bug, not a SUMO fault)."""

    def act(self, obs, env):
        return np.array([int(np.flatnonzero(obs["action_mask"][0] == 0)[0])])


def records(folder: Path, task: int) -> list[dict]:
    """The :class:`Recorder` log of ``task``'s episode, one record per decision."""
    (path,) = folder.glob(f"*_{task}.jsonl")
    return [json.loads(line) for line in path.read_text().splitlines()]


def world_of(crop, events=None) -> NavWorld:
    """The crop's world; no events unless given."""
    graph, traffic, tasks = crop
    return NavWorld(graph, tasks, traffic=traffic, events=events if events is not None else no_events(traffic))


def env_obs(world: NavWorld, task: int, config: EnvConfig) -> dict[str, np.ndarray]:
    """The graph env's first observation of ``task``."""
    env = NavEnv(world=world, config=config)
    obs, _ = env.reset(seed=0, options={"task": task})
    return obs
