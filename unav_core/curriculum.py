"""Task samplers: uniform, fixed (evaluation) and the curriculum of paper Eq. 10, 27–28.

The env asks its sampler for tasks whenever episodes start (``sample(rng, n)``) and reports
finished episodes back (``record(task_indices, successes)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .difficulty import TaskSet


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
