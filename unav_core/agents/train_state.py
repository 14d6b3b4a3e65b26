"""What a training run keeps: its per-episode log, checkpoints and snapshots (atomic writes, safe loads)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from ..cache import atomic_path
from .train_evals import TrainingEvaluations


class EpisodeLog:
    """Columns of finished episodes, appended per vector step."""

    def __init__(self):
        self.cols: dict[str, list[np.ndarray]] = {}
        self.n = 0
        self._recent: list[float] = []

    def add(self, info: dict[str, np.ndarray], *, update: int, env_step: int, sampler: Any,
            policy_lag: float = float("nan")) -> None:
        """Append the episodes that ended in one vector step (``info["done"]`` marks them)."""
        done = np.asarray(info["done"], dtype=bool)
        k = int(done.sum())
        row = {"episode": np.arange(self.n, self.n + k), "update": np.full(k, update),
               "env_step": np.full(k, env_step), "policy_lag": np.full(k, float(policy_lag))}
        row |= {key: np.asarray(v)[done] for key, v in info.items() if key != "done"}
        row["curriculum_level"] = np.full(k, int(getattr(sampler, "level", -1)))
        for key, v in row.items():
            self.cols.setdefault(key, []).append(v)
        self.n += k
        self._recent = (self._recent + row["success"].astype(float).tolist())[-100:]

    def recent_success(self) -> float:
        return float(np.mean(self._recent)) if self._recent else 0.0

    def __len__(self) -> int:
        return self.n

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame({k: np.concatenate(v) for k, v in self.cols.items()})

    def state(self) -> dict[str, Any]:
        return {"cols": {k: np.concatenate(v) for k, v in self.cols.items()}, "recent": self._recent}

    def load(self, state: dict[str, Any]) -> None:
        self.cols = {k: [v] for k, v in state["cols"].items()}
        self.n = len(next(iter(state["cols"].values()))) if state["cols"] else 0
        self._recent = list(state["recent"])


def _checkpoint_globals() -> list:
    """The only non-tensor types a checkpoint may hold: numpy arrays and RNG states, and the
    task samplers (their state is part of the run); anything else refuses to load."""
    import numpy.random._pickle as np_pickle
    from numpy.random import PCG64, SeedSequence, bit_generator

    from ..tasks.curriculum import CurriculumConfig, CurriculumSampler, FixedSampler, UniformSampler

    dtypes = [getattr(np.dtypes, n) for n in dir(np.dtypes) if n.endswith("DType")]
    return [np.ndarray, np.dtype, *dtypes, np._core.multiarray._reconstruct, np._core.multiarray.scalar, PCG64,
            SeedSequence, np_pickle.__generator_ctor, np_pickle.__bit_generator_ctor,
            bit_generator.__pyx_unpickle_SeedSequence, CurriculumSampler, CurriculumConfig,
            UniformSampler, FixedSampler]


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`train` with ``weights_only=True`` (no arbitrary code)."""
    with torch.serialization.safe_globals(_checkpoint_globals()):
        return torch.load(path, weights_only=True)


def save_snapshot(path: Path, learner_state: dict[str, Any], episodes: int) -> None:
    with atomic_path(path) as tmp:
        torch.save({"learner": learner_state, "episodes": episodes}, tmp)


def save_checkpoint(ckpt: Path, log_path: Path, learner_state: dict[str, Any], env: Any, log: EpisodeLog,
                    evals: TrainingEvaluations, updates: int, env_steps: int, run_key: str) -> None:
    """Write the log and the checkpoint of one run atomically (the log first)."""
    state = {"run_key": run_key, "learner": learner_state, "env": env.state_dict(), "log": log.state(),
             "evaluations": evals.state_dict(), "updates": updates, "env_steps": env_steps}
    with atomic_path(log_path) as tmp:
        log.frame().to_parquet(tmp, index=False)
    with atomic_path(ckpt) as tmp:
        torch.save(state, tmp)
