"""Training loop: vectorised rollouts, per-episode log, atomic checkpoints, exact resume.

``train(env, learner_config, config=TrainConfig(...), out_dir=...)`` trains a PPO (LSTM or
MLP) or discrete-SAC learner on a batched env the caller built (world, task sampler —
curriculum or uniform — and reward settings are the caller's choice, see
:mod:`unav_core.agents.ppo` for the configurations of the paper). One iteration is one
``learner.collect(env)`` (a rollout of ``rollout_steps`` vector steps; under PPO's episode
schedule, vector steps until an episode ends) followed by ``learner.update()`` (one update; under
the episode schedule one per finished episode, and ``updates`` counts them). Training stops at the
first update boundary at which at least
``total_episodes`` episodes have finished (the paper: 10,000); the training progress that
drives the env's sparse-to-dense shaping schedule is ``finished episodes / total_episodes``.

Outputs in ``out_dir``
----------------------
``episodes.parquet``
    One row per finished episode, in the order they finished (within one vector step, by
    env index): ``episode`` (0-based), ``update`` (updates made before it ended), ``env_step``
    (vector steps × N before the iteration it ended in),
    the env's ``info["episode"]`` fields (``success``, ``collision``, ``truncated``,
    ``return`` (env reward units), ``steps``, ``path_length_m``, ``shortest_length_m``,
    ``travel_time_s``, ``task_index``, ``level`` (the task's difficulty level), ``scenario``,
    ``episode_id``) and ``curriculum_level`` (the sampler's current level after the
    episode was recorded; -1 for samplers without levels).
``evaluations.csv``
    The greedy evaluations on the run's fixed yardstick, one row every ``eval_every_episodes``
    episodes (:mod:`unav_core.agents.train_evals`; with ``train(..., evaluations=...)`` only),
    rewritten atomically after each.
``checkpoint.pt``
    Written atomically every ``checkpoint_every`` updates and at the end: learner state
    (networks, optimisers, RNG states, the rollout state and replay buffer), the env's
    mutable state (vehicles, RNG, task sampler), the log, the evaluations and the counters.

Determinism and resume
----------------------
All randomness flows from ``TrainConfig.seed`` through explicit generators (env RNG via
``env.reset(seed)``, torch generators for action sampling, numpy generators for minibatch
order and replay sampling). ``train`` runs with deterministic algorithms on (the eager flag
of ``torch.use_deterministic_algorithms(True)``) and ``torch.set_num_threads(torch_threads)``
(both restored afterwards): CPU kernels reduce in a thread-count-dependent order, so results
are bit-identical for the same seed *and* thread count. A run killed at any point resumes
(``resume=True``) from its last checkpoint, an update boundary where everything above was
saved, and reproduces the uninterrupted run bit for bit (tested).

Non-finite values
-----------------
A NaN/inf reward from the env, loss or gradient norm raises :class:`TrainingDivergedError`
naming the update; the parameters are not stepped and the last checkpoint on disk (the
last good state) is kept.

Convergence episodes and collapse
---------------------------------
Read off the log by :mod:`unav_core.study.run_health` (one fixed, absolute definition for every run).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from ..cache import atomic_path, config_key
from ..validation import check_fields
from .nets import NonFiniteError
from .ppo import PPO, PPOConfig
from .sac import SAC, SACConfig
from .train_evals import Evaluations, TrainingEvaluations

Learner = PPO | SAC
LearnerConfig = PPOConfig | SACConfig


@dataclass(frozen=True)
class TrainConfig:
    """How long and how a run goes (the learner's own knobs are in its config).

    Parameters
    ----------
    total_episodes
        Training episodes (paper: 10,000); the run ends at the first update boundary past it.
    seed
        Seed of the env reset and the learner.
    checkpoint_every
        Updates between checkpoints (a checkpoint is written at the first iteration boundary at or
        past each multiple, and at the end).
    torch_threads
        ``torch.set_num_threads`` during training. 1 by default: the networks are small,
        a second thread speeds an update up by well under 2× on this 2-core machine, and
        results are reproducible only for a fixed thread count.
    progress
        Show a tqdm progress bar (success rate over the last 100 episodes, env steps/s).
    snapshot_episodes
        Episode counts at which the learner's state is also kept as ``snapshot_<n>.pt`` (at the
        first update boundary at or past ``n``): one long run gives checkpoints of every budget
        (the training-budget curve), evaluated afterwards with :func:`load_snapshot`.
    eval_every_episodes
        Training episodes between two greedy evaluations on the run's fixed yardstick
        (``evaluations.csv``, :mod:`unav_core.agents.train_evals`; also before training and at its
        end): 500, twenty points of a learning curve over the paper's 10,000 episodes; 0 = off. Needs ``train(...,
        evaluations=...)`` with a yardstick (the study passes one; a bare call evaluates nothing).
    eval_tasks
        Tasks in the yardstick: 100, the six scenarios in turn.
    """

    total_episodes: int = 10_000
    seed: int = 0
    checkpoint_every: int = 25
    torch_threads: int = 1
    progress: bool = False
    snapshot_episodes: tuple[int, ...] = ()
    eval_every_episodes: int = 500
    eval_tasks: int = 100

    def __post_init__(self):
        check_fields(self, at_least={"total_episodes": 1, "checkpoint_every": 1, "torch_threads": 1,
                                     "eval_every_episodes": 0, "eval_tasks": 1})


class TrainingDivergedError(RuntimeError):
    """A loss or gradient became NaN/inf; the last good checkpoint is kept."""


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    learner: Learner
    log: pd.DataFrame
    """The per-episode log (see the module docstring)."""
    updates: int
    env_steps: int
    wall_s: float
    """Seconds spent in this call (a resumed run counts only the resumed part)."""
    log_path: Path | None
    checkpoint_path: Path | None

    @property
    def episodes(self) -> int:
        return len(self.log)


def make_learner(config: LearnerConfig, env: gym.vector.VectorEnv, *, seed: int) -> Learner:
    """Build the learner a config describes for ``env``'s spaces and number of envs."""
    if isinstance(config, PPOConfig):
        return PPO(env.single_observation_space, env.num_envs, config=config, seed=seed)
    if isinstance(config, SACConfig):
        return SAC(env.single_observation_space, env.num_envs, config=config, seed=seed)
    raise TypeError(f"learner config must be a PPOConfig or SACConfig, got {type(config).__name__}")


def train(env: gym.vector.VectorEnv, learner_config: LearnerConfig, *, config: TrainConfig = TrainConfig(),
          out_dir: str | Path | None = None, resume: bool = False,
          callback: Callable[[int, dict[str, float]], None] | None = None,
          evaluations: Evaluations | None = None) -> TrainResult:
    """Train a learner on ``env`` until ``config.total_episodes`` episodes have finished.

    Parameters
    ----------
    env
        A batched navigation env (:class:`~unav_core.env.NavVectorEnv`), built by the caller
        with its task sampler and reward settings; ``train`` resets it with ``config.seed``.
    learner_config
        :class:`~unav_core.agents.ppo.PPOConfig` or :class:`~unav_core.agents.sac.SACConfig`.
    config
        Run length, seed, checkpointing, threads, progress bar.
    out_dir
        Folder for ``episodes.parquet`` and ``checkpoint.pt``; ``None`` keeps everything in memory.
    resume
        Continue from ``out_dir/checkpoint.pt`` if it exists (a finished run returns at once).
    callback
        Called as ``callback(update, metrics)`` after every update (and checkpoint).
    evaluations
        Episode runners (one per world of ``env``) and the yardstick for the greedy evaluations
        during training (:mod:`unav_core.agents.train_evals`); needed by an evaluation-signal curriculum.

    Raises
    ------
    TrainingDivergedError
        On a NaN/inf loss or gradient.
    ValueError
        If the checkpoint to resume was written for another configuration or env size, or a
        curriculum needs evaluation episodes and ``evaluations`` has no runner for its world.
    """
    out = Path(out_dir) if out_dir is not None else None
    ckpt = out / "checkpoint.pt" if out is not None else None
    log_path = out / "episodes.parquet" if out is not None else None
    evals_path = out / "evaluations.csv" if out is not None else None
    prev_threads, prev_det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(config.torch_threads)
    _set_deterministic_algorithms(True)
    try:
        learner = make_learner(learner_config, env, seed=config.seed)
        run_key = config_key(type(learner_config).__name__, asdict(learner_config), config.seed,
                             config.total_episodes, env.num_envs)
        log = _EpisodeLog()
        evals = TrainingEvaluations(evaluations, [part.sampler for part in getattr(env, "envs", [env])],
                                    every=config.eval_every_episodes, seed=config.seed)
        updates = env_steps = 0
        if resume and ckpt is not None and ckpt.exists():
            state = load_checkpoint(ckpt)
            if state["run_key"] != run_key:
                raise ValueError(f"{ckpt}: checkpoint belongs to another run (learner config, seed, episodes or "
                                 "number of envs differ); use another out_dir or resume=False")
            learner.load_state_dict(state["learner"])
            env.load_state_dict(state["env"])
            log.load(state["log"])
            evals.load_state_dict(state["evaluations"])
            updates, env_steps = state["updates"], state["env_steps"]
        else:
            obs, _ = env.reset(seed=config.seed)
            learner.start(obs)
            if evals.after_iteration(learner, episodes=0, env_steps=0, updates=0, seed=config.seed) and evals_path:
                evals.write(evals_path)  # the policy before training
        t0 = time.perf_counter()
        steps0 = env_steps
        bar = tqdm(total=config.total_episodes, initial=min(len(log), config.total_episodes), unit="ep",
                   disable=not config.progress, desc=type(learner).__name__)
        while len(log) < config.total_episodes:
            if hasattr(env, "set_progress"):
                env.set_progress(min(len(log) / config.total_episodes, 1.0))
            before, updates_before = len(log), updates
            try:
                for info in learner.collect(env):
                    log.add(info, update=updates, env_step=env_steps, sampler=getattr(env, "sampler", None))
                env_steps += _collected_steps(learner) * env.num_envs
                metrics = learner.update()
            except NonFiniteError as err:
                kept = f"the last good checkpoint is {ckpt}" if ckpt is not None and ckpt.exists() else \
                    "no checkpoint was written yet"
                raise TrainingDivergedError(f"update {updates + 1}: {err}; {kept}") from err
            updates += int(metrics.pop("updates", 1))
            bar.update(min(len(log), config.total_episodes) - min(before, config.total_episodes))
            bar.set_postfix(success=f"{log.recent_success():.2f}",
                            steps_s=f"{(env_steps - steps0) / max(time.perf_counter() - t0, 1e-9):.0f}")
            done = len(log) >= config.total_episodes
            if evals.after_iteration(learner, episodes=len(log), env_steps=env_steps, updates=updates,
                                     seed=config.seed, final=done) and evals_path:
                evals.write(evals_path)
            for n in config.snapshot_episodes:
                if out is not None and before < n <= len(log):
                    _save_snapshot(out / f"snapshot_{n}.pt", learner, n)
            if ckpt is not None and (updates // config.checkpoint_every > updates_before // config.checkpoint_every
                                     or done):
                _save(ckpt, log_path, learner, env, log, evals, updates, env_steps, run_key)
            if callback is not None:
                callback(updates, metrics)
        bar.close()
        return TrainResult(learner, log.frame(), updates, env_steps, time.perf_counter() - t0, log_path, ckpt)
    finally:
        torch.set_num_threads(prev_threads)
        _set_deterministic_algorithms(prev_det)


def _collected_steps(learner: Learner) -> int:
    """Vector steps the learner's last ``collect`` took (PPO's episode schedule: until an episode ended)."""
    return learner.collected_steps if isinstance(learner, PPO) else learner.config.rollout_steps


def _set_deterministic_algorithms(mode: bool) -> None:
    """The flag ``torch.use_deterministic_algorithms`` sets for eager kernels, without that
    function's import of ``torch._inductor`` (about 1–2 s per process; its setting there
    concerns ``torch.compile`` only, which training does not use)."""
    torch._C._set_deterministic_algorithms(mode)


class _EpisodeLog:
    """Columns of finished episodes, appended per vector step."""

    def __init__(self):
        self.cols: dict[str, list[np.ndarray]] = {}
        self.n = 0
        self._recent: list[float] = []

    def add(self, info: dict[str, np.ndarray], *, update: int, env_step: int, sampler: Any) -> None:
        done = np.asarray(info["done"], dtype=bool)
        k = int(done.sum())
        row = {"episode": np.arange(self.n, self.n + k), "update": np.full(k, update),
               "env_step": np.full(k, env_step)}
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


def _save_snapshot(path: Path, learner: Learner, episodes: int) -> None:
    with atomic_path(path) as tmp:
        torch.save({"learner": learner.state_dict(), "episodes": episodes}, tmp)


def load_snapshot(path: Path, learner_config: LearnerConfig, env: gym.vector.VectorEnv, *, seed: int = 0) -> Learner:
    """The learner kept by ``TrainConfig.snapshot_episodes`` at ``path`` (loaded with ``weights_only``)."""
    learner = make_learner(learner_config, env, seed=seed)
    learner.load_state_dict(load_checkpoint(path)["learner"])
    return learner


def _save(ckpt: Path, log_path: Path, learner: Learner, env, log: _EpisodeLog, evals: TrainingEvaluations,
          updates: int, env_steps: int, run_key: str) -> None:
    state = {"run_key": run_key, "learner": learner.state_dict(), "env": env.state_dict(), "log": log.state(),
             "evaluations": evals.state_dict(), "updates": updates, "env_steps": env_steps}
    with atomic_path(log_path) as tmp:
        log.frame().to_parquet(tmp, index=False)
    with atomic_path(ckpt) as tmp:
        torch.save(state, tmp)
