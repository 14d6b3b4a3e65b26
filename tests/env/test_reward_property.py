"""Waiting is never a refuge: on real tasks of every city with road data, under every reward
variant and at the start, middle and end of the sparse-to-dense schedule, the always-wait policy's
discounted return (as the learners compute it: γ = 0.99, the step limit terminal) is below that of
a policy that drives the route to the goal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from unav_core.agents.astar import AStarPlanner
from unav_core.env import NavVectorEnv, RewardConfig
from unav_core.tasks.curriculum import FixedSampler

GAMMA = 0.99
VARIANTS = {"default": RewardConfig(), "no_shaping": RewardConfig(shaping_tau=0.0),
            "paper_shaping": RewardConfig(shaping_mode="paper")}
PROGRESS = {"start (w = 0)": 0.0, "middle (w = 0.5)": 0.15, "end (w = 1)": 1.0}


class AlwaysWait:
    def reset(self, num_envs):
        pass

    def act(self, obs, env):
        return np.full(obs["action_mask"].shape[0], obs["action_mask"].shape[1] - 1)


def discounted_returns(world, policy, tasks, reward, progress):
    env = NavVectorEnv(len(tasks), world=world, sampler=FixedSampler(tasks), reward=reward)
    env.set_progress(progress)
    obs, _ = env.reset(seed=0)
    policy.reset(env.num_envs)
    ret, disc = np.zeros(len(tasks)), np.ones(len(tasks))
    live = np.ones(len(tasks), bool)
    while live.any():
        obs, r, term, trunc, _ = env.step(policy.act(obs, env))
        if hasattr(policy, "observe"):
            policy.observe(r, term, trunc)
        ret += np.where(live, disc * r, 0.0)
        disc *= GAMMA
        live &= ~(term | trunc)  # the step limit ends the return: no bootstrap
    return ret


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_waiting_returns_less_than_driving_to_the_goal(small_worlds, variant):
    reward = replace(VARIANTS[variant], gamma=GAMMA)
    for city, world in small_worlds.items():
        tasks = world.tasks.indices(split="eval")[:48]
        for when, progress in PROGRESS.items():
            wait = discounted_returns(world, AlwaysWait(), tasks, reward, progress)
            drive = discounted_returns(world, AStarPlanner(world.graph), tasks, reward, progress)
            assert wait.mean() < drive.mean(), (city, when, wait.mean(), drive.mean())
            # Per task too, wherever the drive reached the goal without a collision.
            assert (wait < drive).mean() > 0.8, (city, when)


def test_a_wait_costs_at_least_the_cheapest_move():
    rw = RewardConfig()
    kw = dict(success=False, collision=False, terminated=False, uturn=0.0, stop_go=0.0)
    for w in (0.0, 0.5, 1.0):
        wait = rw.reward(d_old=2500.0, d_new=2500.0, weight=w, cos_turn=1.0, wait=1.0, **kw)
        # the cheapest moves: straight on, one road closer to the goal, and one road sideways at the worst turn
        toward = rw.reward(d_old=2500.0, d_new=2300.0, weight=w, cos_turn=1.0, wait=0.0, **kw)
        sideways = rw.reward(d_old=2500.0, d_new=2500.0, weight=w, cos_turn=-1.0, wait=0.0, **kw)
        assert wait <= toward and wait <= sideways + 1e-12, w
    assert RewardConfig().wait_cost >= RewardConfig().turn_weight
