"""Populations: a member trained with others equals the same seed trained alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unav_core.agents.population import member_seeds, stack_members
from unav_core.agents.sac import SAC, SACConfig
from unav_core.env import NavVectorEnv
from unav_core.env.multi import MultiWorldVectorEnv
from unav_core.tasks.curriculum import UniformSampler

SEEDS = (3, 5)
PER_MEMBER = 8
CONFIG = SACConfig(learning_starts=128, gradient_steps=2, batch_size=32)


def _env(world) -> NavVectorEnv:
    return NavVectorEnv(PER_MEMBER, world=world, sampler=UniformSampler(world.tasks.indices(split="train")))


def _drive(learner: SAC, env, seed, rounds: int) -> tuple[list, list[dict[str, torch.Tensor]]]:
    """``rounds`` of one env step and one update: the finished-episode infos of every step and the
    actor's parameters after every update that took gradient steps."""
    obs, _ = env.reset(seed=seed)
    learner.start(obs)
    infos, params = [], []
    for _ in range(rounds):
        infos.append(learner.collect(env))
        if learner.update():
            params.append({k: v.detach().clone() for k, v in learner.actor.state_dict().items()})
    return infos, params


def test_a_member_equals_the_same_seed_trained_alone(nav_world):
    rounds = 40  # 128 transitions per member after 16 steps: updates from the 16th round on, 25 of 2 gradient steps
    solo_learners = {s: SAC(_env(nav_world).single_observation_space, PER_MEMBER, config=CONFIG, seed=s)
                     for s in SEEDS}
    alone = {s: _drive(learner, _env(nav_world), s, rounds) for s, learner in solo_learners.items()}
    pop_env = MultiWorldVectorEnv([_env(nav_world) for _ in SEEDS])
    population = SAC(pop_env.single_observation_space, pop_env.num_envs, config=CONFIG, seed=SEEDS)
    pop_infos, pop_params = _drive(population, pop_env, list(SEEDS), rounds)

    finished = 0
    for m, s in enumerate(SEEDS):
        rows = slice(m * PER_MEMBER, (m + 1) * PER_MEMBER)
        solo_infos, solo_params = alone[s]
        assert len(solo_params) == len(pop_params) == rounds - 15
        # The episode log is bitwise identical step by step: same actions, same envs.
        for solo_step, pop_step in zip(solo_infos, pop_infos, strict=True):
            member_done = pop_step[0]["done"][rows] if pop_step else np.zeros(PER_MEMBER, bool)
            if not solo_step:
                assert not member_done.any()
                continue
            for key, value in solo_step[0].items():
                np.testing.assert_array_equal(pop_step[0][key][rows], value, err_msg=key)
            finished += int(solo_step[0]["done"].sum())
        # Every parameter after the first update to 1e-5, and after the last one too.
        for which in (0, -1):
            for name, solo in solo_params[which].items():
                torch.testing.assert_close(pop_params[which][name][m:m + 1], solo, atol=1e-5, rtol=0, msg=name)
        # The member taken out of the population is the solo learner's whole state (its checkpoint).
        _assert_states_close(population.member(m).state_dict(), solo_learners[s].state_dict())
    assert finished > 0  # the comparison covered finished episodes
    # and the members are different runs
    assert not torch.equal(pop_params[-1]["out.weight"][0], pop_params[-1]["out.weight"][1])


def _assert_states_close(a, b, path="state"):
    """Nested checkpoint dicts equal: tensors to 1e-5, everything else exactly."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_states_close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_states_close(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0, msg=path)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b, path


def test_population_policy_acts_as_its_member(nav_world):
    env = _env(nav_world)
    population = SAC(env.single_observation_space, 2 * PER_MEMBER, config=CONFIG, seed=SEEDS)
    solo = SAC(env.single_observation_space, PER_MEMBER, config=CONFIG, seed=SEEDS[1])
    obs, _ = env.reset(seed=0)
    for greedy in (True, False):
        a = population.policy(greedy=greedy, member=1, seed=7).act(obs)
        b = solo.policy(greedy=greedy, seed=7).act(obs)
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="member must be in"):
        population.policy(member=2)


def test_bad_populations_are_refused(nav_world):
    space = _env(nav_world).single_observation_space
    with pytest.raises(ValueError, match="multiple of the population size"):
        SAC(space, 9, config=CONFIG, seed=SEEDS)
    with pytest.raises(ValueError, match="seeds must differ"):
        member_seeds([1, 1])
    with pytest.raises(ValueError, match="at least one seed"):
        member_seeds([])
    with pytest.raises(ValueError, match="different parameters"):
        stack_members([torch.nn.Linear(2, 3), torch.nn.Sequential(torch.nn.Linear(2, 3))])
    with pytest.raises(ValueError, match="seeds for 2 parts"):
        MultiWorldVectorEnv([_env(nav_world), _env(nav_world)]).reset(seed=[1, 2, 3])
