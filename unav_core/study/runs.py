"""The paper's study as runs of the experiment grid: what each method is, how it is trained and evaluated.

Every method of :data:`unav_core.study.grid.METHODS` is one :class:`MethodSetup` here —
one learner with switches, not copies:

=================  ========  ======  ==========  ==============  =======
method             learner   memory  goals       difficulty      shaping
=================  ========  ======  ==========  ==============  =======
proposed           PPO       LSTM    curriculum  Eq. 7, 4 terms  yes
ppo                PPO       MLP     uniform     —               yes
ppo_lstm           PPO       LSTM    uniform     —               yes
sac                SAC       MLP     uniform     —               yes
no_lstm            PPO       MLP     curriculum  Eq. 7, 4 terms  yes
no_curriculum      = ppo_lstm (the same configuration; trained once, reported under both names)
distance_only      PPO       LSTM    curriculum  distance only   yes
no_shaping         PPO       LSTM    curriculum  Eq. 7, 4 terms  no (τ = 0)
astar              plan once on free-flow travel times, blind to events (paper's A*)
astar_replan       replan at every node with what the vehicle senses (added reference)
oracle             time-dependent shortest path with full knowledge (upper bound, added)
=================  ========  ======  ==========  ==============  =======

A run (:func:`run_spec`) trains on one city's training tasks with ``spec.seed`` and evaluates
on the held-out tasks of every scenario; the proposed method is also evaluated on every
other available city (cross-city generalization: models trained on one city, tested on
cities they never saw). The world of a city (SUMO traffic, events, tasks) is built once
with :data:`WORLD_SEED`; seeds vary the learner and the episodes, not the city.
Evaluation drives the stochastic policy (actions sampled, as during training).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pandas as pd

from ..cache import cache_dir
from ..config import get_profile
from ..env import NavVectorEnv, NavWorld, RewardConfig, load_world
from ..maps.dataset import load_study_graphs
from ..tasks.curriculum import CurriculumSampler, UniformSampler
from ..tasks.difficulty import DISTANCE_ONLY
from ..tasks.scenarios import SCENARIOS
from .evaluate import evaluate_scenarios
from .grid import RunSpec, run_key

WORLD_SEED = 0
"""Seed of every city's SUMO demand, events and task set (shared by all runs)."""


@dataclass(frozen=True)
class MethodSetup:
    """How a method is built (see the module table)."""

    learner: str
    use_lstm: bool = False
    curriculum: bool = False
    distance_only: bool = False
    shaping: bool = True


SETUPS: dict[str, MethodSetup] = {
    "proposed": MethodSetup("ppo", use_lstm=True, curriculum=True),
    "ppo": MethodSetup("ppo"),
    "ppo_lstm": MethodSetup("ppo", use_lstm=True),
    "sac": MethodSetup("sac"),
    "no_lstm": MethodSetup("ppo", curriculum=True),
    "distance_only": MethodSetup("ppo", use_lstm=True, curriculum=True, distance_only=True),
    "no_shaping": MethodSetup("ppo", use_lstm=True, curriculum=True, shaping=False),
    "astar": MethodSetup("astar"),
    "astar_replan": MethodSetup("astar_replan"),
    "oracle": MethodSetup("oracle"),
}
ALIASES = {"no_curriculum": "ppo_lstm"}
"""Methods that are the same configuration as another: trained once, reported under both names."""

TRAINED = ("proposed", "ppo", "ppo_lstm", "sac", "no_lstm", "distance_only", "no_shaping")
PLANNERS = ("astar", "astar_replan", "oracle")


def available_cities(profile: str) -> list[str]:
    """Keys of the profile's cities that have road data here (others are "no data" rows)."""
    prof = get_profile(profile)
    return [c.city.key for c in load_study_graphs(prof.cities, radius_m=prof.radius_m) if c.available]


@lru_cache(maxsize=8)
def world(city: str, profile: str) -> NavWorld:
    """The city's world for ``profile`` (cached in memory per process and on disk)."""
    return load_world(city, profile=profile, seed=WORLD_SEED)


def prepare_worlds(profile: str) -> list[str]:
    """Build (or load) every available city's world once, in this process, before workers start:
    workers then only read the caches instead of racing to build the same SUMO network."""
    cities = available_cities(profile)
    for city in cities:
        world(city, profile)
    return cities


def study_specs(profile: str, *, methods: tuple[str, ...] = TRAINED + PLANNERS) -> list[RunSpec]:
    """All runs of the study for ``profile``: methods × available cities × seeds."""
    prof = get_profile(profile)
    scen = tuple(s.key for s in SCENARIOS)
    specs = []
    for city in available_cities(profile):
        for method in methods:
            method = ALIASES.get(method, method)
            kind = "plan_eval" if method in PLANNERS else "train_eval"
            seeds = prof.seeds if method not in ("oracle",) else prof.seeds[:1]
            specs += [RunSpec(kind, method, city, int(s), scen, profile) for s in seeds]
    return list(dict.fromkeys(specs))


def training_env(w: NavWorld, method: str, *, num_envs: int) -> NavVectorEnv:
    """The batched env a method trains in: its task sampler and reward."""
    setup = SETUPS[method]
    if setup.distance_only:
        w = w.with_tasks(w.tasks.reweighted(DISTANCE_ONLY))
    tasks = w.tasks
    train_idx = tasks.indices(split="train")
    sampler = CurriculumSampler(tasks, train_idx) if setup.curriculum else UniformSampler(train_idx)
    reward = RewardConfig() if setup.shaping else RewardConfig(shaping_tau=0.0)
    return NavVectorEnv(num_envs, world=w, sampler=sampler, reward=reward)


def learner_config(method: str):
    """The learner config of a trained method (paper hyperparameters as defaults)."""
    from ..agents.ppo import PPOConfig
    from ..agents.sac import SACConfig

    setup = SETUPS[method]
    return SACConfig() if setup.learner == "sac" else PPOConfig(use_lstm=setup.use_lstm)


def planner(method: str, w: NavWorld):
    """The planner policy of ``method`` for ``w``'s graph."""
    from ..agents.astar import AStarPlanner, OraclePlanner, ReplanningAStar

    cls = {"astar": AStarPlanner, "astar_replan": ReplanningAStar, "oracle": OraclePlanner}[method]
    return cls(w.graph)


def train_dir(spec: RunSpec) -> Path:
    """Folder of a run's training log (``episodes.parquet``) and checkpoint (``checkpoint.pt``)."""
    return cache_dir("train", run_key(spec))


def train_method(spec: RunSpec, *, progress: bool = False):
    """Train ``spec.method`` on ``spec.city`` (resuming a killed run from its checkpoint)."""
    from ..agents.train import TrainConfig, train

    prof = get_profile(spec.profile)
    w = world(spec.city, spec.profile)
    env = training_env(w, spec.method, num_envs=prof.num_envs)
    cfg = TrainConfig(total_episodes=prof.train_episodes, seed=spec.seed, progress=progress)
    return train(env, learner_config(spec.method), config=cfg, out_dir=train_dir(spec), resume=True)


def run_spec(spec: RunSpec) -> pd.DataFrame:
    """Run function of the grid: train (if learned) and evaluate; one row per evaluation episode."""
    prof = get_profile(spec.profile)
    n_eval = prof.n_eval_tasks
    extra: dict[str, float] = {}
    if spec.kind == "train_eval":
        result = train_method(spec)
        policy = result.learner.policy(seed=spec.seed)
        extra = {"convergence_episodes": result.convergence_episode(), "train_episodes": result.episodes,
                 "train_env_steps": result.env_steps, "train_wall_s": result.wall_s,
                 "final_train_success": float(result.log["success"].tail(100).mean())}
        eval_cities = [spec.city] + ([c for c in available_cities(spec.profile) if c != spec.city]
                                     if spec.method == "proposed" else [])
    elif spec.kind == "plan_eval":
        eval_cities = [spec.city]
    else:
        raise ValueError(f"unknown run kind {spec.kind!r}: expected 'train_eval' or 'plan_eval'")
    frames = []
    for city in eval_cities:
        w = world(city, spec.profile)
        pol = policy if spec.kind == "train_eval" else planner(spec.method, w)
        df = evaluate_scenarios(w, pol, scenarios=spec.scenarios or None, max_tasks=n_eval, seed=spec.seed)
        frames.append(df.assign(eval_city=city))
    out = pd.concat(frames, ignore_index=True)
    for k, v in extra.items():
        out[k] = v
    return out


def training_logs(profile: str, *, methods: tuple[str, ...] = TRAINED) -> pd.DataFrame:
    """Per-episode training logs of the profile's finished training runs (``method``, ``city``,
    ``seed`` columns added); runs not trained yet are left out."""
    frames = []
    for spec in study_specs(profile, methods=methods):
        path = train_dir(spec) / "episodes.parquet"
        if spec.kind == "train_eval" and path.exists():
            frames.append(pd.read_parquet(path).assign(method=spec.method, city=spec.city, seed=spec.seed))
    return with_aliases(pd.concat(frames, ignore_index=True)) if frames else pd.DataFrame()


def estimate_seconds(profile: str, *, probe_episodes: int = 200) -> float:
    """Measured estimate of the grid's training time: a short probe run of the proposed method,
    scaled to the profile's episodes, runs and workers (planners and evaluation not counted)."""
    from ..agents.train import TrainConfig, train

    prof = get_profile(profile)
    specs = [s for s in study_specs(profile) if s.kind == "train_eval"]
    if not specs:
        return 0.0
    w = world(specs[0].city, profile)
    env = training_env(w, "proposed", num_envs=prof.num_envs)
    probe = train(env, learner_config("proposed"), config=TrainConfig(total_episodes=probe_episodes))
    per_episode = probe.wall_s / max(probe.episodes, 1)
    return per_episode * prof.train_episodes * len(specs) / max(1, min(prof.workers, len(specs)))


def with_aliases(results: pd.DataFrame) -> pd.DataFrame:
    """Add the rows of aliased methods (e.g. ``no_curriculum`` = ``ppo_lstm``) to a results frame."""
    extra = [results[results["method"] == src].assign(method=alias) for alias, src in ALIASES.items()]
    return pd.concat([results, *extra], ignore_index=True)
