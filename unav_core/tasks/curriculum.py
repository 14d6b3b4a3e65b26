"""Task samplers: uniform, fixed (evaluation) and the curriculum of paper Eq. 10, 27–28.

The env asks its sampler for tasks whenever episodes start (``sample(rng, n)``) and reports
finished episodes back (``record(task_indices, successes)``). A curriculum whose success rate is
measured on evaluation episodes (``CurriculumConfig.signal = "evaluation"``) also asks the
training loop for them: when :meth:`CurriculumSampler.evaluation_due`, the loop drives the
greedy policy through :meth:`CurriculumSampler.evaluation_tasks` and reports the outcomes with
:meth:`CurriculumSampler.record_evaluation`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..validation import check_fields
from .tasksets import TaskSet


class TaskSampler(Protocol):
    """What the env needs from a task sampler."""

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Return ``n`` task indices."""
        ...

    def record(self, task_indices: np.ndarray, successes: np.ndarray) -> None:
        """Learn from finished episodes (task index and 0/1 success of each)."""
        ...


def _as_indices(indices, what: str) -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) or np.any(idx < 0):
        raise ValueError(f"{what}: task indices must be a non-empty 1-D array of non-negative integers")
    return idx.astype(np.int64)


class UniformSampler:
    """Each episode draws a task uniformly from ``indices`` (the no-curriculum baseline)."""

    def __init__(self, indices) -> None:
        self.indices = _as_indices(indices, "UniformSampler")

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.choice(self.indices, size=int(n))

    def record(self, task_indices: np.ndarray, successes: np.ndarray) -> None:
        """Uniform sampling does not adapt."""


class FixedSampler:
    """Hands out ``indices`` in order, each exactly once (evaluation).

    Once every index has been handed out, :attr:`exhausted` is set and further requests
    start again from the beginning; evaluators keep the first ``len(indices)`` episodes
    (``info["episode"]["episode_id"] < len(indices)`` in the env).
    """

    def __init__(self, indices) -> None:
        self.indices = _as_indices(indices, "FixedSampler")
        self._next = 0
        self.exhausted = False

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        pos = (self._next + np.arange(int(n))) % len(self.indices)
        self._next += int(n)
        self.exhausted = self._next >= len(self.indices)
        return self.indices[pos]

    def record(self, task_indices: np.ndarray, successes: np.ndarray) -> None:
        """Evaluation does not adapt."""


@dataclass(frozen=True)
class CurriculumConfig:
    """Knobs of the curriculum (the paper names them but gives no values).

    Parameters
    ----------
    sample_tau
        ``τ`` of Eq. 10: ``P(g|k) ∝ exp(−τ·|D(g) − μ_k|)``. D lies in ``[0, 1]`` and a level
        spans about ``1/K`` of it, so ``τ = 10`` weights the level's centre about e times
        more than its edges.
    window
        ``N`` of Eq. 27: success rate over the most recent N episodes played at the
        current level.
    threshold
        ``τ`` of Eq. 28: advance when ``SR_k >= threshold`` (and the window is full).
    start_level
        Level ``k`` the curriculum starts at (0-based; the paper's ``k = 1``).
    signal
        Which episodes Eq. 27's window holds. ``"training"`` (default): the training episodes
        played at the current level (their actions sampled). ``"evaluation"`` (the paper's text
        under Eq. 27: "the most recent N evaluation episodes"): greedy episodes, not trained on,
        on tasks of the current level drawn by Eq. 10 from the curriculum's own (training) tasks
        — so no held-out task decides the curriculum — every ``eval_every_episodes`` training
        episodes, ``eval_episodes`` at a time (driven together, batched).
    eval_every_episodes
        Training episodes between two evaluation rounds (``signal = "evaluation"``): 100, so the
        window of N = 100 is refilled after four rounds (400 training episodes).
    eval_episodes
        Evaluation episodes per round: 25 (a quarter more episodes than training alone, driven
        greedily without learning).
    """

    sample_tau: float = 10.0
    window: int = 100
    threshold: float = 0.7
    start_level: int = 0
    signal: str = "training"
    eval_every_episodes: int = 100
    eval_episodes: int = 25

    def __post_init__(self) -> None:
        check_fields(self, non_negative=("sample_tau",), unit=("threshold",),
                     at_least={"window": 1, "start_level": 0, "eval_every_episodes": 1, "eval_episodes": 1},
                     choices={"signal": ("training", "evaluation")})


def level_probabilities(D: np.ndarray, tau: float) -> np.ndarray:
    """Eq. 10 within one level: ``exp(−τ·|D − μ_k|) / Σ_j exp(−τ·|D_j − μ_k|)``, ``μ_k = mean(D)``."""
    D = np.asarray(D, dtype=float)
    if D.size == 0 or not np.all(np.isfinite(D)):
        raise ValueError("level_probabilities: D must be a non-empty array of finite numbers")
    logits = -float(tau) * np.abs(D - D.mean())
    w = np.exp(logits - logits.max())
    return w / w.sum()


class CurriculumSampler:
    """Difficulty curriculum: tasks of the current level by Eq. 10, advancing by Eq. 27–28.

    Parameters
    ----------
    tasks
        The task set (levels and D of :mod:`unav_core.tasks.difficulty`).
    indices
        Tasks the curriculum may use (default: the training split).
    config
        :class:`CurriculumConfig`.

    Attributes
    ----------
    level
        Current level ``k`` (0-based).
    history
        Level changes: dicts with ``episode`` (episodes recorded so far), ``level`` (new
        level) and ``success_rate`` (the ``SR_k`` that triggered the change); the first
        entry is the start.
    """

    def __init__(self, tasks: TaskSet, indices=None, *, config: CurriculumConfig | None = None) -> None:
        self.config = config or CurriculumConfig()
        idx = tasks.indices(split="train") if indices is None else _as_indices(indices, "CurriculumSampler")
        if np.any(idx >= len(tasks)):
            raise ValueError(f"CurriculumSampler: task index {int(idx.max())} is outside the task set "
                             f"(size {len(tasks)})")
        self.n_levels = tasks.n_levels
        if not 0 <= int(self.config.start_level) < self.n_levels:
            raise ValueError(f"CurriculumConfig.start_level {self.config.start_level!r} is not in "
                             f"0..{self.n_levels - 1}")
        self.task_level = np.asarray(tasks.level)
        self._members: list[np.ndarray] = []
        self._probs: list[np.ndarray | None] = []
        for k in range(self.n_levels):
            members = idx[self.task_level[idx] == k]
            self._members.append(members)
            self._probs.append(level_probabilities(tasks.D[members], self.config.sample_tau)
                               if len(members) else None)
        if not any(len(x) for x in self._members):
            raise ValueError("CurriculumSampler: no tasks to sample from")
        self.level = self._next_nonempty(int(self.config.start_level))
        self.episodes = 0
        self._next_evaluation = int(self.config.eval_every_episodes)
        self._window: deque[float] = deque(maxlen=int(self.config.window))
        self.history: list[dict] = [{"episode": 0, "level": self.level, "success_rate": float("nan")}]

    def __getstate__(self) -> dict:
        """Picklable state with the success window as a list (checkpoints load with ``weights_only``)."""
        return {**self.__dict__, "_window": list(self._window)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._window = deque(state["_window"], maxlen=int(self.config.window))

    def _next_nonempty(self, k: int) -> int:
        while k < self.n_levels - 1 and len(self._members[k]) == 0:
            k += 1
        while len(self._members[k]) == 0:
            k -= 1
        return k

    def probabilities(self, level: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Task indices of a level (default: current) and their Eq. 10 probabilities."""
        k = self.level if level is None else int(level)
        if self._probs[k] is None:
            return self._members[k], np.zeros(0)
        return self._members[k], self._probs[k]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        members, p = self.probabilities()
        return rng.choice(members, size=int(n), p=p)

    def record(self, task_indices: np.ndarray, successes: np.ndarray) -> None:
        """Count finished training episodes; with the training signal, Eq. 27–28 on those played at the
        current level (see :meth:`record_evaluation`)."""
        task_indices = np.asarray(task_indices, dtype=np.int64)
        successes = np.asarray(successes, dtype=float)
        for task, ok in zip(task_indices.tolist(), successes.tolist()):
            self.episodes += 1
            if self.config.signal == "training":
                self._observe(task, ok)

    def evaluation_due(self) -> bool:
        """Whether the training loop should drive an evaluation round now (``signal = "evaluation"``,
        ``eval_every_episodes`` training episodes since the last round, and a level left to reach)."""
        return (self.config.signal == "evaluation" and self.level < self.n_levels - 1
                and self.episodes >= self._next_evaluation)

    def evaluation_tasks(self, rng: np.random.Generator) -> np.ndarray:
        """``eval_episodes`` tasks of the current level drawn by Eq. 10 for an evaluation round;
        the next round is due ``eval_every_episodes`` training episodes from now."""
        self._next_evaluation = self.episodes + int(self.config.eval_every_episodes)
        return self.sample(rng, int(self.config.eval_episodes))

    def record_evaluation(self, task_indices: np.ndarray, successes: np.ndarray) -> None:
        """Eq. 27–28 on evaluation episodes (``signal = "evaluation"``): keep the successes of those
        played at the current level; when the last ``window`` of them reach ``threshold``, advance."""
        if self.config.signal != "evaluation":
            raise ValueError("record_evaluation: this curriculum's signal is 'training' (CurriculumConfig.signal)")
        for task, ok in zip(np.asarray(task_indices, dtype=np.int64).tolist(),
                            np.asarray(successes, dtype=float).tolist()):
            self._observe(task, ok)

    def _observe(self, task: int, ok: float) -> None:
        """Eq. 27: SR_k over the last ``window`` episodes at the current level; Eq. 28: advance (capped at K)."""
        if self.task_level[task] != self.level:
            return
        self._window.append(ok)
        if len(self._window) == self._window.maxlen and self.level < self.n_levels - 1:
            rate = float(np.mean(self._window))  # Eq. 27
            if rate >= self.config.threshold:  # Eq. 28
                self.level = self._next_nonempty(self.level + 1)
                self._window.clear()
                self.history.append({"episode": self.episodes, "level": self.level, "success_rate": rate})
