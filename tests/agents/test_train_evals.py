"""Greedy evaluations inside the training loop: the fixed yardstick and the curriculum's evaluation rounds."""

from __future__ import annotations

from functools import partial

import numpy as np
import pandas as pd
import pytest

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.train import TrainConfig, train
from unav_core.agents.train_evals import EVALUATION_COLUMNS, Evaluations, yardstick_tasks
from unav_core.env import NavVectorEnv
from unav_core.study.runs.evaluate import run_episodes
from unav_core.tasks.curriculum import CurriculumConfig, CurriculumSampler, UniformSampler
from unav_core.tasks.scenario_types import SCENARIOS


def _env(world, sampler=None, n=16):
    return NavVectorEnv(n, world=world, sampler=sampler or UniformSampler(world.tasks.indices(split="train")))


def _evaluations(world, n_tasks=12):
    return Evaluations((partial(run_episodes, world, seed=0),), yardstick_tasks(world.tasks, n_tasks))


def test_yardstick_is_a_fixed_uniform_mix_of_the_scenarios_held_out_tasks(nav_world):
    tasks = nav_world.tasks
    picked = yardstick_tasks(tasks, 100)
    assert len(picked) == len(set(picked.tolist())) == 100
    assert (tasks.split[picked] == "eval").all()
    counts = np.bincount(tasks.scenario[picked], minlength=len(SCENARIOS))
    assert counts.max() - counts.min() <= 1  # 17 of four scenarios, 16 of two
    np.testing.assert_array_equal(yardstick_tasks(tasks, 100), picked)  # the same set every time
    np.testing.assert_array_equal(yardstick_tasks(tasks, 40), picked[:40])


def test_evaluations_csv_rows_resume_and_leave_training_unchanged(nav_world, tmp_path):
    cfg = TrainConfig(total_episodes=100, eval_every_episodes=30, checkpoint_every=2, seed=4)
    plain = train(_env(nav_world), PPOConfig(), config=cfg)
    full = train(_env(nav_world), PPOConfig(), config=cfg, out_dir=tmp_path / "full",
                 evaluations=_evaluations(nav_world))
    pd.testing.assert_frame_equal(full.log, plain.log)  # evaluating does not perturb training
    rows = pd.read_csv(tmp_path / "full" / "evaluations.csv")
    assert tuple(rows.columns) == EVALUATION_COLUMNS
    assert rows["episodes"].iloc[0] == 0 and rows["updates"].iloc[0] == 0  # the policy before training
    # one row at the first update boundary at or past each multiple of 30 episodes, and one at the end
    boundaries = full.log.groupby("update")["episode"].max().to_numpy() + 1
    expected = [0] + sorted({int(boundaries[boundaries >= k][0]) for k in (30, 60, 90)} | {len(full.log)})
    assert rows["episodes"].tolist() == expected
    assert rows["success_rate"].between(0, 1).all() and rows["collision_rate"].between(0, 1).all()
    assert (rows["n_tasks"] == 12).all() and rows["env_steps"].is_monotonic_increasing

    def kill(update, metrics):
        if update == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(_env(nav_world), PPOConfig(), config=cfg, out_dir=tmp_path / "cut", callback=kill,
              evaluations=_evaluations(nav_world))
    train(_env(nav_world), PPOConfig(), config=cfg, out_dir=tmp_path / "cut", resume=True,
          evaluations=_evaluations(nav_world))
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "cut" / "evaluations.csv"), rows)


def test_evaluation_signal_curriculum_advances_on_greedy_rounds_in_training(nav_world):
    cur = CurriculumConfig(signal="evaluation", eval_every_episodes=20, eval_episodes=8, window=8, threshold=0.0)
    sampler = CurriculumSampler(nav_world.tasks, nav_world.tasks.indices(split="train"), config=cur)
    rounds = []

    def runner(policy, tasks):  # the real runner; records what each round drove
        rounds.append((sampler.episodes, sampler.level, tasks.copy()))
        return run_episodes(nav_world, policy, tasks, seed=0)

    train(_env(nav_world, sampler), PPOConfig(), config=TrainConfig(total_episodes=70, seed=0),
          evaluations=Evaluations((runner,)))
    assert len(rounds) >= 2 and rounds[0][0] >= 20
    assert all(len(t) == 8 and (nav_world.tasks.level[t] == level).all() for _, level, t in rounds)
    # threshold 0: each full window of 8 evaluation episodes advances one level, training episodes never do
    assert [h["episode"] for h in sampler.history[1:]] == [r[0] for r in rounds]
    assert (np.diff([h["level"] for h in sampler.history]) > 0).all()
    with pytest.raises(ValueError, match="curriculum.signal='evaluation' needs evaluation episodes"):
        train(_env(nav_world, CurriculumSampler(nav_world.tasks, config=cur)), PPOConfig(),
              config=TrainConfig(total_episodes=10))
