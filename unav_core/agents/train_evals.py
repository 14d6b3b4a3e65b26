"""Greedy evaluations inside the training loop: one fixed yardstick for every method, and Eq. 27's rounds.

Yardstick (``evaluations.csv``)
-------------------------------
Every ``TrainConfig.eval_every_episodes`` training episodes (at the first iteration boundary at
or past each multiple, once before training and at its end), the current policy drives, greedily, once
through a fixed held-out task set — :func:`yardstick_tasks`: ``TrainConfig.eval_tasks`` tasks of
the held-out split, the six scenarios in turn, the same set for every method of a city — and a
row is appended to ``evaluations.csv``: ``episodes`` (training episodes finished), ``env_steps``,
``updates``, ``success_rate`` and ``collision_rate`` (in [0, 1]) and ``n_tasks``. Convergence and
the learning curves are read off these rows, so every method is measured on the same tasks
whatever its training distribution (a curriculum's current level, or the uniform mix).

Curriculum rounds
-----------------
A :class:`~unav_core.tasks.curriculum.CurriculumSampler` with ``signal = "evaluation"`` asks for
greedy episodes on tasks of its current level (``evaluation_due``); the loop drives them with the
runner of that sampler's world and records the outcomes in the sampler (Eq. 27–28).

Neither changes training: the policy is a frozen copy acting greedily (no random draw), driven in
an env of its own (the runner's), so a run's training log is the same with evaluations on or off
(tested) — except that an evaluation-signal curriculum advances on them, by design.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..cache import atomic_path
from ..tasks.curriculum import CurriculumSampler
from ..tasks.scenario_types import SCENARIOS
from ..tasks.tasksets import TaskSet
from .policy import Policy

EpisodeRunner = Callable[[Policy, np.ndarray], pd.DataFrame]
"""Drives a policy once through each of some task indices of one world; one row per episode with at
least ``success`` and ``collision`` (e.g. :func:`unav_core.study.runs.evaluate.run_episodes` bound to a world)."""

EVALUATION_COLUMNS = ("episodes", "env_steps", "updates", "success_rate", "collision_rate", "n_tasks")
"""Columns of ``evaluations.csv``."""


@dataclass(frozen=True)
class Evaluations:
    """What the training loop needs to evaluate on its own (built by the caller, who knows the worlds).

    Parameters
    ----------
    runners
        One :data:`EpisodeRunner` per world of the training env, in its order (one for a
        :class:`~unav_core.env.NavVectorEnv`, one per part of a multi-world env).
    yardstick
        Task indices of the first world's yardstick (:func:`yardstick_tasks`); ``None``: no
        ``evaluations.csv`` (e.g. runs trained on several worlds).
    """

    runners: tuple[EpisodeRunner, ...]
    yardstick: np.ndarray | None = None


def yardstick_tasks(tasks: TaskSet, n: int) -> np.ndarray:
    """The fixed yardstick: ``n`` held-out tasks, one of each scenario in turn (each scenario's in task order).

    Raises
    ------
    ValueError
        If the task set has no held-out task.
    """
    per_scenario = [tasks.indices(split="eval", scenario=s.key) for s in SCENARIOS]
    rounds = max(len(p) for p in per_scenario)
    picks = [p[i] for i in range(rounds) for p in per_scenario if i < len(p)][:n]
    if not picks:
        raise ValueError("yardstick_tasks: the task set has no held-out ('eval' split) task")
    return np.asarray(picks, dtype=np.int64)


class TrainingEvaluations:
    """The yardstick rows and the curriculum rounds of one run (state kept in its checkpoint).

    Parameters
    ----------
    evaluations
        Runners and yardstick, or ``None`` (then nothing is evaluated; an evaluation-signal
        curriculum is an error).
    samplers
        The task sampler of each world of the training env.
    every
        ``TrainConfig.eval_every_episodes`` (0: no yardstick rows).
    seed
        Seeds the curriculum rounds' task draws.

    Raises
    ------
    ValueError
        If a curriculum needs evaluation rounds and no runner for its world was given.
    """

    def __init__(self, evaluations: Evaluations | None, samplers: Sequence[Any], *, every: int, seed: int):
        self.evaluations, self.samplers, self.every = evaluations, list(samplers), int(every)
        wanting = [i for i, s in enumerate(self.samplers)
                   if isinstance(s, CurriculumSampler) and s.config.signal == "evaluation"]
        if wanting and (evaluations is None or len(evaluations.runners) != len(self.samplers)):
            raise ValueError("curriculum.signal='evaluation' needs evaluation episodes: pass "
                             "train(..., evaluations=Evaluations(runners=...)) with one episode runner per world "
                             f"of the env ({len(self.samplers)}); got "
                             f"{0 if evaluations is None else len(evaluations.runners)}")
        self.rows: list[dict[str, float]] = []
        self.rng = np.random.default_rng([int(seed), 27])  # Eq. 27's rounds draw their tasks from here
        self._done = -1  # index k of the last yardstick evaluation (at k × every episodes)

    @property
    def yardstick_on(self) -> bool:
        return self.every > 0 and self.evaluations is not None and self.evaluations.yardstick is not None

    def after_iteration(self, learner: Any, *, episodes: int, env_steps: int, updates: int, seed: int,
                        final: bool = False) -> bool:
        """Run the curriculum rounds and the yardstick evaluation that are due (also at the ``final``
        iteration, if its episodes have no row yet); returns whether a row was added."""
        for sampler, runner in zip(self.samplers, self.evaluations.runners if self.evaluations else ()):
            if isinstance(sampler, CurriculumSampler) and sampler.evaluation_due():
                tasks = sampler.evaluation_tasks(self.rng)
                driven = runner(learner.policy(greedy=True, seed=seed), tasks)
                sampler.record_evaluation(tasks, driven["success"].to_numpy())
        at_end = final and (not self.rows or self.rows[-1]["episodes"] != episodes)
        if not self.yardstick_on or (episodes // self.every <= self._done and not at_end):
            return False
        self._done = episodes // self.every
        tasks = self.evaluations.yardstick
        driven = self.evaluations.runners[0](learner.policy(greedy=True, seed=seed), tasks)
        self.rows.append({"episodes": int(episodes), "env_steps": int(env_steps), "updates": int(updates),
                          "success_rate": float(driven["success"].mean()),
                          "collision_rate": float(driven["collision"].mean()), "n_tasks": len(tasks)})
        return True

    def write(self, path: Path) -> None:
        """Write ``evaluations.csv`` atomically (all rows so far)."""
        with atomic_path(path) as tmp:
            pd.DataFrame(self.rows, columns=list(EVALUATION_COLUMNS)).to_csv(tmp, index=False)

    def state_dict(self) -> dict[str, Any]:
        return {"rows": [dict(r) for r in self.rows], "rng": self.rng.bit_generator.state, "done": self._done}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rows = [dict(r) for r in state["rows"]]
        self.rng.bit_generator.state = state["rng"]
        self._done = int(state["done"])
