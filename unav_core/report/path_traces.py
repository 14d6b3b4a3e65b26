"""Figure 4: one held-out task driven by A*, replanning A* and the trained Proposed Method, route by route.

:func:`figure4_policies` builds the three drivers from a study (the Proposed Method's trained run of the
city's first seed, from the run cache); :func:`trace_policies` drives each through the same task with the
same seed (:func:`~unav_core.study.runs.evaluate.trace_episode`); :func:`trace_lines` and
:func:`traces_figure` say and draw what happened.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt

from ..agents.policy import Policy
from ..env import EnvConfig, NavWorld
from ..study.runs import kinds
from ..study.runs.evaluate import trace_episode
from ..study.runs.worlds import Study
from .figures import path_comparison_figure

PROPOSED_LABEL = "Proposed (Curriculum LSTM-PPO)"
"""How Figure 4 names the trained Proposed Method's route."""


def figure4_policies(study: Study, city: str, *, overrides: Mapping[str, Any] | None = None
                     ) -> tuple[dict[str, Policy], EnvConfig]:
    """The drivers of Figure 4 on ``city``: A* (the paper's), replanning A* and the Proposed Method's greedy
    policy (its first run in ``study``, trained or read from the run cache), and that run's env config.

    Raises
    ------
    ValueError
        If ``study`` plans no Proposed-Method run on ``city``.
    """
    specs = [s for s in kinds.study_specs(study, methods=("proposed",), overrides=overrides) if s.city == city]
    if not specs:
        raise ValueError(f"figure4_policies: the {study.name!r} study plans no Proposed-Method run on {city!r}")
    spec, world = specs[0], study.world(city)
    policies = {"A* (paper)": kinds.planner("astar", world), "Replanning A*": kinds.planner("astar_replan", world),
                PROPOSED_LABEL: kinds.train_method(spec).learner.policy(greedy=True, seed=0)}
    return policies, kinds.run_configs(spec).env


def trace_policies(world: NavWorld, policies: Mapping[str, Policy], task: int, *, config: EnvConfig | None = None,
                   seed: int = 0) -> dict[str, dict]:
    """Each policy's :func:`~unav_core.study.runs.evaluate.trace_episode` of ``task`` (the same seed, so the
    same events), by name."""
    return {name: trace_episode(world, policy, task, seed=seed, config=config) for name, policy in policies.items()}


def trace_lines(traces: Mapping[str, dict]) -> list[str]:
    """One line per route: outcome, path length and travel time."""
    return [f"{name:32s} success={tr['success']} collision={tr['collision']} path={tr['path_length_m']:.0f} m "
            f"time={tr['travel_time_s']:.0f} s" for name, tr in traces.items()]


def traces_figure(world: NavWorld, traces: Mapping[str, dict], task: int, *, title: str) -> plt.Figure:
    """Figure 4 of ``traces`` (:func:`~unav_core.report.figures.path_comparison_figure`), with the events on
    the map at departure (the same for every route: one seed)."""
    first = next(iter(traces.values()))
    return path_comparison_figure(world.graph, {k: v["nodes"] for k, v in traces.items()},
                                  start=int(world.tasks.start[task]), goal=int(world.tasks.goal[task]),
                                  obstacle_edges=first["obstacle_edges"], closed_edges=first["closed_edges"],
                                  title=title)
