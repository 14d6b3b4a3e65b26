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
Read off the log by :mod:`unav_core.study.runs.health` (one fixed, absolute definition for every run).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from ..cache import config_key
from ..env.multi import MultiWorldVectorEnv
from ..validation import check_fields
from .nets import NonFiniteError
from .population import member_seeds
from .ppo import PPO, PPOConfig, make_ppo
from .sac import SAC, SACConfig
from .train_evals import Evaluations, TrainingEvaluations
from .train_state import EpisodeLog, load_checkpoint, save_checkpoint, save_snapshot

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
        a second thread speeds an update up by well under 2× on the 2-core machines measured
        (``benchmarks/README.md``), and results are reproducible only for a fixed thread count.
    progress
        Show a tqdm progress bar (success rate over the last 100 episodes, env steps/s).
    snapshot_episodes
        Episode counts at which the learner's state is also kept as ``snapshot_<n>.pt`` (at the
        first update boundary at or past ``n``): one long run gives checkpoints of every budget
        (the training-budget curve), evaluated afterwards with :func:`load_snapshot`.
    schedule_episodes
        Episodes over which the training progress of the shaping schedule runs (``None``:
        ``total_episodes``). A run continued past another run's end (``train(start_from=...)``)
        sets it to that run's ``total_episodes`` and so keeps its schedule.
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
    schedule_episodes: int | None = None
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


def make_learner(config: LearnerConfig, env: gym.vector.VectorEnv, *, seed: int | Sequence[int]) -> Learner:
    """Build the learner a config describes for ``env``'s spaces and number of envs (a sequence of
    seeds: a population)."""
    _check_learner_config(config)
    build = make_ppo if isinstance(config, PPOConfig) else SAC
    return build(env.single_observation_space, env.num_envs, config=config, seed=seed)


def _check_learner_config(config: Any) -> None:
    if not isinstance(config, PPOConfig | SACConfig):
        raise TypeError(f"learner config must be a PPOConfig or SACConfig, got {type(config).__name__}")


@dataclass(frozen=True)
class Member:
    """One run of a population: what :func:`train` takes besides the learner config (same meanings)."""

    env: gym.vector.VectorEnv
    config: TrainConfig
    out_dir: str | Path | None = None
    start_from: str | Path | None = None
    evaluations: Evaluations | None = None


def train(env: gym.vector.VectorEnv, learner_config: LearnerConfig, *, config: TrainConfig = TrainConfig(),
          out_dir: str | Path | None = None, resume: bool = False, start_from: str | Path | None = None,
          callback: Callable[[int, dict[str, float]], None] | None = None,
          evaluations: Evaluations | None = None) -> TrainResult:
    """Train a learner on ``env`` until ``config.total_episodes`` episodes have finished: a population
    of one (:func:`train_population`).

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
    start_from
        Without a checkpoint to resume, start from this checkpoint of another run instead of a
        fresh learner: a run of ``config.schedule_episodes`` episodes (same learner config, seed
        and number of envs), continued to ``config.total_episodes`` (its episodes are not trained again).
    callback
        Called as ``callback(update, metrics)`` after every iteration (and its checkpoint).
    evaluations
        Episode runners (one per world of ``env``) and the yardstick for the greedy evaluations
        during training (:mod:`unav_core.agents.train_evals`); needed by an evaluation-signal curriculum.

    Raises
    ------
    TrainingDivergedError
        On a NaN/inf loss or gradient.
    ValueError
        If the checkpoint to resume or start from was written for another configuration or env size,
        or a curriculum needs evaluation episodes and ``evaluations`` has no runner for its world.
    """
    member = Member(env, config, out_dir, start_from, evaluations)
    return train_population([member], learner_config, resume=resume, callback=callback)[0]


def train_population(members: Sequence[Member], learner_config: LearnerConfig, *, resume: bool = False,
                     callback: Callable[[int, dict[str, float]], None] | None = None) -> list[TrainResult]:
    """Train several runs that differ only by seed in one process, as one learner with a member
    per run (:mod:`unav_core.agents.population`), stepping one env of all their envs.

    Every member is the run :func:`train` would make of it alone: its own env (seed, sampler,
    curriculum, world), shaping progress, ``out_dir`` (log, ``checkpoint.pt`` in the solo format,
    snapshots, ``evaluations.csv``) and its own stop at the first update boundary at or past its
    ``total_episodes``. A finished member's outputs are frozen there and it leaves the population:
    the others continue as a population of one member fewer (restacked from their states), so no
    compute is spent on it afterwards. Members resumed from checkpoints at different points of
    training (e.g. killed between two members' checkpoint writes) train as separate populations,
    one after the other.

    Parameters
    ----------
    members
        The runs, with equal ``TrainConfig`` apart from ``seed`` (distinct) and equal ``num_envs``.
    learner_config
        One learner config for all.
    resume, callback
        As in :func:`train`; ``callback(update, metrics)`` gets the members' update count (equal
        within a population) and the learner's metrics (means over the members).

    Returns
    -------
    list of TrainResult
        One per member, in order, each with the member as a learner of its own.

    Raises
    ------
    ValueError
        If the members differ in more than their seeds; and as :func:`train`.
    """
    _check_learner_config(learner_config)
    if not members:
        raise ValueError("train_population needs at least one member")
    member_seeds([m.config.seed for m in members])  # distinct seeds
    if len({replace(m.config, seed=0) for m in members}) > 1 or len({m.env.num_envs for m in members}) > 1:
        raise ValueError("population members must differ only by seed (TrainConfig and num_envs equal)")
    prev_threads, prev_det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(members[0].config.torch_threads)
    _set_deterministic_algorithms(True)
    try:
        runs = [_Run(member, learner_config, resume=resume) for member in members]
        groups: dict[Any, list[_Run]] = {}
        for run in runs:
            if not run.finished:
                groups.setdefault(run.start_point, []).append(run)
        for group in groups.values():
            _train_together(group, learner_config, callback)
        return [run.result() for run in runs]
    finally:
        torch.set_num_threads(prev_threads)
        _set_deterministic_algorithms(prev_det)


class _Run:
    """One member's run: its files, log, evaluations and counters (restored from its checkpoint)."""

    def __init__(self, member: Member, learner_config: LearnerConfig, *, resume: bool):
        self.env, self.config, self.learner_config = member.env, member.config, learner_config
        self.out = Path(member.out_dir) if member.out_dir is not None else None
        self.ckpt = self.out / "checkpoint.pt" if self.out is not None else None
        self.log_path = self.out / "episodes.parquet" if self.out is not None else None
        self.evals_path = self.out / "evaluations.csv" if self.out is not None else None
        config = self.config
        self.schedule = config.schedule_episodes or config.total_episodes
        self.run_key = self._key(config.total_episodes,
                                 *([self.schedule] if self.schedule != config.total_episodes else []))
        self.log = EpisodeLog()
        self.evals = TrainingEvaluations(member.evaluations, [p.sampler for p in getattr(self.env, "envs", [self.env])],
                                         every=config.eval_every_episodes, seed=config.seed)
        self.updates = self.env_steps = 0
        self.wall_s = 0.0
        self.learner: Learner | None = None  # the member alone, once finished
        self.learner_state: dict[str, Any] | None = None  # where training starts (None: a fresh learner)
        start = (self.ckpt, self.run_key) if resume and self.ckpt is not None and self.ckpt.exists() else \
            (Path(member.start_from), self._key(self.schedule)) if member.start_from is not None else None
        if start is not None:
            state = load_checkpoint(start[0])
            if state["run_key"] != start[1]:
                raise ValueError(f"{start[0]}: checkpoint belongs to another run (learner config, seed, episodes or "
                                 "number of envs differ); use another out_dir or resume=False")
            self.learner_state = state["learner"]
            self.env.load_state_dict(state["env"])
            self.log.load(state["log"])
            self.evals.load_state_dict(state["evaluations"])
            self.updates, self.env_steps = state["updates"], state["env_steps"]
            if self.finished:
                self.learner = make_learner(learner_config, self.env, seed=config.seed)
                self.learner.load_state_dict(self.learner_state)

    def _key(self, episodes: int, *extra: int) -> str:
        cfg = self.learner_config
        return config_key(type(cfg).__name__, asdict(cfg), self.config.seed, episodes, self.env.num_envs, *extra)

    @property
    def finished(self) -> bool:
        return len(self.log) >= self.config.total_episodes

    @property
    def remaining(self) -> int:
        """Training episodes left in the budget."""
        return max(self.config.total_episodes - len(self.log), 0)

    @property
    def start_point(self) -> int | None:
        """Where this run's training starts, its update count (members starting at one point can train together)."""
        return None if self.learner_state is None else self.updates

    def begin(self, member: _MemberOf) -> None:
        """After the env's reset: the policy before training is evaluated."""
        if self.evals.after_iteration(member, episodes=0, env_steps=0, updates=0, seed=self.config.seed) \
                and self.evals_path:
            self.evals.write(self.evals_path)

    def set_progress(self) -> None:
        if hasattr(self.env, "set_progress"):
            self.env.set_progress(min(len(self.log) / self.schedule, 1.0))

    def record(self, infos: list[dict[str, np.ndarray]], env_steps: int, updates: int, member: _MemberOf, *,
               policy_lag: float = float("nan")) -> None:
        """One iteration: its finished episodes (with the ``policy_lag`` of the update that learned from
        them), counters, due evaluation, snapshots and checkpoint."""
        before, updates_before = len(self.log), self.updates
        for info in infos:  # the budget is exact: episodes ending past it in the last step are not recorded
            info = first_episodes(info, self.remaining)
            self.log.add(info, update=self.updates, env_step=self.env_steps, sampler=getattr(self.env, "sampler", None),
                         policy_lag=policy_lag)
        self.env_steps += env_steps
        self.updates += updates
        done = self.finished
        if self.evals.after_iteration(member, episodes=len(self.log), env_steps=self.env_steps,
                                      updates=self.updates, seed=self.config.seed, final=done) and self.evals_path:
            self.evals.write(self.evals_path)
        for n in self.config.snapshot_episodes:
            if self.out is not None and before < n <= len(self.log):
                save_snapshot(self.out / f"snapshot_{n}.pt", member.state(), n)
        every = self.config.checkpoint_every
        if self.ckpt is not None and (self.updates // every > updates_before // every or done):
            save_checkpoint(self.ckpt, self.log_path, member.state(), self.env, self.log, self.evals, self.updates,
                            self.env_steps, self.run_key)

    def result(self) -> TrainResult:
        return TrainResult(self.learner, self.log.frame(), self.updates, self.env_steps, self.wall_s, self.log_path,
                           self.ckpt)


class _MemberOf:
    """Member ``m`` of a learner with ``members`` members: its greedy policy and its solo learner state."""

    def __init__(self, learner: Learner, m: int, members: int):
        self.learner, self.m, self.members = learner, m, members

    def policy(self, *, greedy: bool = False, seed: int = 0):
        member = {} if self.members == 1 else {"member": self.m}
        return self.learner.policy(greedy=greedy, seed=seed, **member)

    def state(self) -> dict[str, Any]:
        return self.learner.state_dict() if self.members == 1 else self.learner.member_state_dict(self.m)


def _train_together(runs: list[_Run], learner_config: LearnerConfig,
                    callback: Callable[[int, dict[str, float]], None] | None) -> None:
    """Train ``runs`` (all at one start point) as one population until each has finished."""
    env, learner = _population(runs, learner_config, [r.learner_state for r in runs])
    if runs[0].learner_state is None:
        obs = [r.env.reset(seed=r.config.seed)[0] for r in runs]
        learner.start(obs[0] if len(runs) == 1 else {k: np.concatenate([o[k] for o in obs]) for k in obs[0]})
        for m, run in enumerate(runs):
            run.begin(_MemberOf(learner, m, len(runs)))
    for run in runs:
        run.learner_state = None  # loaded
    t0 = time.perf_counter()
    bar = tqdm(total=sum(r.config.total_episodes for r in runs), initial=sum(len(r.log) for r in runs),
               unit="ep", disable=not runs[0].config.progress, desc=type(learner).__name__)
    while runs:
        for run in runs:
            run.set_progress()
        before = sum(len(r.log) for r in runs)
        try:
            infos = learner.collect(env)
            metrics = learner.update(**_budget_limit(learner, runs))
        except NonFiniteError as err:
            kept = [str(r.ckpt) for r in runs if r.ckpt is not None and r.ckpt.exists()]
            raise TrainingDivergedError(f"update {runs[0].updates + 1}: {err}; " + (
                f"the last good checkpoint is {', '.join(kept)}" if kept else "no checkpoint was written yet")) from err
        updates, steps = int(metrics.pop("updates", 1)), _collected_env_steps(learner)
        lag = metrics.pop("policy_lag", float("nan"))  # NaN: an off-policy learner (SAC's replay buffer)
        for m, run in enumerate(runs):
            mine = infos if len(runs) == 1 else _member_episodes(infos, runs, m)
            run.record(mine, steps[m], updates, _MemberOf(learner, m, len(runs)), policy_lag=lag)
        bar.update(sum(len(r.log) for r in runs) - before)
        bar.set_postfix(success=f"{np.mean([r.log.recent_success() for r in runs]):.2f}")
        if callback is not None:
            callback(runs[0].updates, metrics)
        if any(r.finished for r in runs):
            states = [_MemberOf(learner, m, len(runs)).state() for m in range(len(runs))]
            for run, state in zip(runs, states):
                if run.finished:
                    run.wall_s = time.perf_counter() - t0
                    run.learner = learner if len(runs) == 1 else _solo(learner_config, run, state)
            states = [s for r, s in zip(runs, states) if not r.finished]
            runs = [r for r in runs if not r.finished]
            if runs:
                env, learner = _population(runs, learner_config, states)
    bar.close()


def _population(runs: list[_Run], learner_config: LearnerConfig,
                states: list[dict[str, Any] | None]) -> tuple[gym.vector.VectorEnv, Learner]:
    """One env of the runs' envs (their worlds side by side) and one learner with a member per run,
    each member loaded from its state (``None``: fresh)."""
    if len(runs) == 1:
        env = runs[0].env
        learner = make_learner(learner_config, env, seed=runs[0].config.seed)
        if states[0] is not None:
            learner.load_state_dict(states[0])
        return env, learner
    env = MultiWorldVectorEnv([part for r in runs for part in getattr(r.env, "envs", [r.env])])
    learner = make_learner(learner_config, env, seed=[r.config.seed for r in runs])
    if states[0] is not None:
        learner.load_member_state_dicts(states)
    return env, learner


def _solo(learner_config: LearnerConfig, run: _Run, state: dict[str, Any]) -> Learner:
    learner = make_learner(learner_config, run.env, seed=run.config.seed)
    learner.load_state_dict(state)
    return learner


def _member_episodes(infos: list[dict[str, np.ndarray]], runs: list[_Run], m: int) -> list[dict[str, np.ndarray]]:
    """Member ``m``'s rows of the population env's ``info["episode"]`` records, as its own env gives
    them: the ``world`` column counts its own worlds (and is absent for a single-world env)."""
    lo = sum(r.env.num_envs for r in runs[:m])
    first_part = sum(len(getattr(r.env, "envs", [r.env])) for r in runs[:m])
    own = []
    for info in infos:
        rows = {k: v[lo:lo + runs[m].env.num_envs] for k, v in info.items()}
        if not rows["done"].any():
            continue
        if hasattr(runs[m].env, "envs"):
            rows["world"] = rows["world"] - first_part
        else:
            del rows["world"]
        own.append(rows)
    return own


def first_episodes(info: dict[str, np.ndarray], k: int) -> dict[str, np.ndarray]:
    """``info["episode"]`` of one vector step with only its first ``k`` finished episodes (env order) marked done."""
    done = np.asarray(info["done"], dtype=bool)
    return info if done.sum() <= k else info | {"done": done & (np.cumsum(done) <= k)}


def _budget_limit(learner: Learner, runs: list[_Run]) -> dict[str, list[int]]:
    """Keyword of ``learner.update`` that keeps an episode-schedule learner's members to their budgets: no
    update on an episode past the last one a member trains (a member with several rows can end several
    in its last round)."""
    if isinstance(learner, PPO) and learner.config.schedule == "episode":
        return {"max_episodes": [r.remaining for r in runs]}
    return {}


def _collected_env_steps(learner: Learner) -> list[int]:
    """Env steps of each member's rows in the learner's last ``collect``."""
    if isinstance(learner, PPO):
        return learner.collected_env_steps
    return [learner.config.rollout_steps * learner.num_envs // learner.members] * learner.members


def _set_deterministic_algorithms(mode: bool) -> None:
    """The flag ``torch.use_deterministic_algorithms`` sets for eager kernels, without that
    function's import of ``torch._inductor`` (about 1–2 s per process; its setting there
    concerns ``torch.compile`` only, which training does not use)."""
    torch._C._set_deterministic_algorithms(mode)


def load_snapshot(path: Path, learner_config: LearnerConfig, env: gym.vector.VectorEnv, *, seed: int = 0) -> Learner:
    """The learner kept by ``TrainConfig.snapshot_episodes`` at ``path`` (loaded with ``weights_only``)."""
    learner = make_learner(learner_config, env, seed=seed)
    learner.load_state_dict(load_checkpoint(path)["learner"])
    return learner


