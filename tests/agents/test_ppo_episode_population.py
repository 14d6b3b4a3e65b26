"""Algorithm 1 as an episode-synchronous population: each member is the solo one-env run of its seed."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from one_vehicle_envs import one_vehicle_worlds

from unav_core.agents.ppo import PPOConfig, make_ppo
from unav_core.agents.train import Member, TrainConfig, train, train_population
from unav_core.env import NavVectorEnv
from unav_core.tasks.curriculum import CurriculumSampler

CONFIG = PPOConfig(schedule="episode", bptt_steps=0)


def _env(world, n=1):
    if n == 1:
        return one_vehicle_worlds(world, curriculum=True)
    return NavVectorEnv(n, world=world, sampler=CurriculumSampler(world.tasks, world.tasks.indices(split="train")))


def test_a_member_is_the_solo_one_env_run_of_its_seed(nav_world):
    """Parameters after the first update to 1e-5; the same episodes (tasks, actions' outcomes, curriculum
    level) over the first 20; policy lag 0."""
    run = TrainConfig(total_episodes=20)
    members = [Member(_env(nav_world), TrainConfig(total_episodes=20, seed=s)) for s in (3, 4, 5)]
    together = train_population(members, CONFIG)
    solo = train(_env(nav_world), CONFIG, config=TrainConfig(total_episodes=20, seed=4))
    fields = ["task_index", "steps", "success", "collision", "return", "curriculum_level", "update"]
    pd_a, pd_b = together[1].log[fields], solo.log[fields]
    assert len(pd_a) == len(pd_b) == run.total_episodes
    np.testing.assert_allclose(pd_a.to_numpy(float), pd_b.to_numpy(float), rtol=1e-5, atol=1e-5)
    assert (together[1].log["policy_lag"] == 0).all() and (solo.log["policy_lag"] == 0).all()
    for a, b in zip(together[1].learner.net.parameters(), solo.learner.net.parameters()):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    assert together[1].learner.optimizer.row_steps == solo.learner.optimizer.row_steps
    assert len({tuple(r.log["steps"]) for r in together}) == 3  # the members drove episodes of their own


def test_first_update_equals_the_solo_learners(nav_world):
    seeds = (0, 1)
    env = one_vehicle_worlds(nav_world, len(seeds), curriculum=True)
    pop = make_ppo(env.single_observation_space, 2, config=CONFIG, seed=seeds)
    pop.start(env.reset(seed=list(seeds))[0])
    pop.collect(env)
    pop.update()
    for m, s in enumerate(seeds):
        solo_env = _env(nav_world)
        solo = make_ppo(solo_env.single_observation_space, 1, config=CONFIG, seed=s)
        solo.start(solo_env.reset(seed=s)[0])
        solo.collect(solo_env)
        solo.update()
        for a, b in zip(pop.member(m).net.parameters(), solo.net.parameters()):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_the_episode_schedule_refuses_worlds_of_several_vehicles(nav_world):
    env = _env(nav_world, n=4)
    ppo = make_ppo(env.single_observation_space, 4, config=CONFIG)
    ppo.start(env.reset(seed=0)[0])
    with pytest.raises(ValueError, match="one vehicle per world"):
        ppo.collect(env)
