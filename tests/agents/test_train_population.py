"""Population training: each member of ``train_population`` is the run ``train`` makes of its seed alone."""

from __future__ import annotations

from functools import partial

import pandas as pd
import pytest
import torch

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.agents.train import Member, TrainConfig, load_checkpoint, train, train_population
from unav_core.agents.train_evals import Evaluations, yardstick_tasks
from unav_core.env import NavVectorEnv
from unav_core.study.runs.evaluate import run_episodes
from unav_core.tasks.curriculum import CurriculumSampler

SEEDS = (3, 5, 8)
LEARNER = SACConfig(learning_starts=128, gradient_steps=2, batch_size=32)
LEARNERS = {"sac": LEARNER, "ppo_lstm": PPOConfig(rollout_steps=16, batch_size=4)}


def _config(seed: int) -> TrainConfig:
    return TrainConfig(total_episodes=60, checkpoint_every=10, eval_every_episodes=20, eval_tasks=6,
                       snapshot_episodes=(30,), seed=seed)


def _env(world) -> NavVectorEnv:  # each member its own curriculum
    return NavVectorEnv(8, world=world, sampler=CurriculumSampler(world.tasks, world.tasks.indices(split="train")))


def _member(world, seed: int, out) -> Member:
    evaluations = Evaluations((partial(run_episodes, world, seed=0),), yardstick_tasks(world.tasks, 6))
    return Member(_env(world), _config(seed), out / f"seed{seed}", evaluations=evaluations)


def _assert_same_run(a, b, out_a, out_b, *, exact: bool):
    pd.testing.assert_frame_equal(a.log, b.log, check_exact=True)
    assert (a.updates, a.env_steps) == (b.updates, b.env_steps)
    pd.testing.assert_frame_equal(pd.read_csv(out_a / "evaluations.csv"), pd.read_csv(out_b / "evaluations.csv"),
                                  check_exact=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out_a / "episodes.parquet"), a.log, check_exact=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out_b / "episodes.parquet"), b.log, check_exact=True)
    for net in ("actor", "q", "q_target") if isinstance(a.learner.config, SACConfig) else ("net",):
        for k, v in a.learner.state_dict()[net].items():
            w = b.learner.state_dict()[net][k]
            assert torch.equal(v, w) if exact else torch.allclose(v, w, atol=1e-5, rtol=0), (net, k)
    assert load_checkpoint(out_a / "checkpoint.pt")["run_key"] == load_checkpoint(out_b / "checkpoint.pt")["run_key"]
    assert (out_a / "snapshot_30.pt").exists() and (out_b / "snapshot_30.pt").exists()


@pytest.mark.parametrize("learner", list(LEARNERS))
def test_members_equal_their_seeds_trained_alone_and_a_killed_population_resumes(nav_world, tmp_path, learner):
    LEARNER = LEARNERS[learner]  # noqa: N806 (the module's name for the learner under test)
    alone = {s: train(_env(nav_world), LEARNER, config=_config(s), out_dir=tmp_path / "solo" / f"seed{s}",
                      evaluations=_member(nav_world, s, tmp_path).evaluations) for s in SEEDS}
    together = train_population([_member(nav_world, s, tmp_path / "pop") for s in SEEDS], LEARNER)
    assert len({r.updates for r in together}) > 1  # members stopped at their own boundaries (the population shrank)
    for s, result in zip(SEEDS, together):
        assert len(result.log) >= 60 and len(result.log.groupby("update")) > 1
        _assert_same_run(result, alone[s], tmp_path / "pop" / f"seed{s}", tmp_path / "solo" / f"seed{s}",
                         exact=False)

    def kill(update, metrics):
        if update == min(r.updates for r in together) - 5:
            raise KeyboardInterrupt  # killed a few updates after a checkpoint, before any member finished

    with pytest.raises(KeyboardInterrupt):
        train_population([_member(nav_world, s, tmp_path / "cut") for s in SEEDS], LEARNER, callback=kill)
    # member 0's checkpoint is the solo format: it resumes alone, ...
    first = _member(nav_world, SEEDS[0], tmp_path / "cut")
    alone_again = train(first.env, LEARNER, config=first.config, out_dir=first.out_dir, resume=True,
                        evaluations=first.evaluations)
    _assert_same_run(alone_again, alone[SEEDS[0]], first.out_dir, tmp_path / "solo" / f"seed{SEEDS[0]}", exact=False)
    # ... and the population resumes the others (the finished member is not trained again)
    resumed = train_population([_member(nav_world, s, tmp_path / "cut") for s in SEEDS], LEARNER, resume=True)
    assert resumed[0].wall_s == 0.0
    for s, a, b in zip(SEEDS[1:], resumed[1:], together[1:]):
        _assert_same_run(a, b, tmp_path / "cut" / f"seed{s}", tmp_path / "pop" / f"seed{s}", exact=True)


def test_bad_populations_are_clear_errors(nav_world, tmp_path):
    members = [_member(nav_world, s, tmp_path) for s in SEEDS[:2]]
    with pytest.raises(ValueError, match="one vehicle per world"):  # Algorithm 1's schedule: one env per member
        train_population(members, PPOConfig(schedule="episode"))
    with pytest.raises(ValueError, match="seeds must differ"):
        train_population([members[0], members[0]], LEARNER)
    other = Member(members[1].env, TrainConfig(total_episodes=10, seed=SEEDS[1]))
    with pytest.raises(ValueError, match="differ only by seed"):
        train_population([members[0], other], LEARNER)
    with pytest.raises(ValueError, match="at least one member"):
        train_population([], LEARNER)
