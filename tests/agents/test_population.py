"""Populations (SAC, PPO): a member trained with others equals the same seed trained alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unav_core.agents.population import member_seeds, stack_members
from unav_core.agents.ppo import PPOConfig, make_ppo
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


def _alone_and_together(learner_cls, config, drive, world, rounds: int):
    """Each seed trained alone and all of them as one population, by ``drive``: the solo learners,
    their ``drive`` results by seed, the population and its ``drive`` result."""
    solo_learners = {s: learner_cls(_env(world).single_observation_space, PER_MEMBER, config=config, seed=s)
                     for s in SEEDS}
    alone = {s: drive(learner, _env(world), s, rounds) for s, learner in solo_learners.items()}
    pop_env = MultiWorldVectorEnv([_env(world) for _ in SEEDS])
    population = learner_cls(pop_env.single_observation_space, pop_env.num_envs, config=config, seed=SEEDS)
    return solo_learners, alone, population, drive(population, pop_env, list(SEEDS), rounds)


def test_a_member_equals_the_same_seed_trained_alone(nav_world):
    rounds = 40  # 128 transitions per member after 16 steps: updates from the 16th round on, 25 of 2 gradient steps
    solo_learners, alone, population, (pop_infos, pop_params) = _alone_and_together(SAC, CONFIG, _drive, nav_world,
                                                                                   rounds)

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


# ---------------------------------------------------------------------------------------------
# PPO (rollout schedule)
# ---------------------------------------------------------------------------------------------

PPO_CONFIGS = {
    "lstm": PPOConfig(rollout_steps=16, bptt_steps=8, batch_size=4),  # 4 minibatches of 4 sequences per epoch
    "lstm_whole_rollout": PPOConfig(rollout_steps=16, bptt_steps=0, batch_size=4),
    "mlp": PPOConfig(use_lstm=False, rollout_steps=16, batch_size=4),
}


def _drive_ppo(learner, env, seed, rounds: int) -> tuple[list, list[dict[str, torch.Tensor]]]:
    """``rounds`` of one rollout and one update: the finished-episode infos of every rollout and the
    network's parameters after every update."""
    obs, _ = env.reset(seed=seed)
    learner.start(obs)
    infos, params = [], []
    for _ in range(rounds):
        infos.append(learner.collect(env))
        learner.update()
        params.append({k: v.detach().clone() for k, v in learner.net.state_dict().items()})
    return infos, params


@pytest.mark.parametrize("name", list(PPO_CONFIGS))
def test_a_ppo_member_equals_the_same_seed_trained_alone(nav_world, name):
    config, rounds = PPO_CONFIGS[name], 4
    solo_learners, alone, population, (pop_infos, pop_params) = _alone_and_together(make_ppo, config, _drive_ppo,
                                                                                   nav_world, rounds)

    finished = 0
    for m, s in enumerate(SEEDS):
        rows = slice(m * PER_MEMBER, (m + 1) * PER_MEMBER)
        solo_infos, solo_params = alone[s]
        # The episode log is bitwise identical rollout by rollout, step by step: same actions, same envs.
        for solo_rollout, pop_rollout in zip(solo_infos, pop_infos, strict=True):
            pop_steps = [step for step in pop_rollout if step["done"][rows].any()]
            assert len(solo_rollout) == len(pop_steps)
            for solo_step, pop_step in zip(solo_rollout, pop_steps):
                for key, value in solo_step.items():
                    np.testing.assert_array_equal(pop_step[key][rows], value, err_msg=key)
                finished += int(solo_step["done"].sum())
        # Every parameter after the first update to 1e-5, and after the last one too.
        for which in (0, -1):
            for key, solo in solo_params[which].items():
                torch.testing.assert_close(pop_params[which][key][m:m + 1], solo, atol=1e-5, rtol=0, msg=key)
        # The member taken out of the population is the solo learner's whole state (its checkpoint).
        _assert_states_close(population.member(m).state_dict(), solo_learners[s].state_dict())
    assert finished > 0  # the comparison covered finished episodes
    assert not torch.equal(pop_params[-1]["actor.weight"][0], pop_params[-1]["actor.weight"][1])  # two runs


def test_a_ppo_population_restored_from_its_members_continues_as_it_would_have(nav_world):
    config = PPO_CONFIGS["lstm"]
    pop_env = MultiWorldVectorEnv([_env(nav_world) for _ in SEEDS])
    a = make_ppo(pop_env.single_observation_space, pop_env.num_envs, config=config, seed=SEEDS)
    obs, _ = pop_env.reset(seed=list(SEEDS))
    a.start(obs)
    a.collect(pop_env)
    a.update()
    b = make_ppo(pop_env.single_observation_space, pop_env.num_envs, config=config, seed=SEEDS)
    b.load_member_state_dicts([a.member_state_dict(m) for m in range(len(SEEDS))])
    _assert_states_close(b.state_dict(), a.state_dict())


def test_ppo_population_policy_acts_as_its_member_and_bad_populations_are_refused(nav_world):
    env = _env(nav_world)
    space = env.single_observation_space
    population = make_ppo(space, 2 * PER_MEMBER, config=PPO_CONFIGS["lstm"], seed=SEEDS)
    solo = make_ppo(space, PER_MEMBER, config=PPO_CONFIGS["lstm"], seed=SEEDS[1])
    obs, _ = env.reset(seed=0)
    for greedy in (True, False):
        a = population.policy(greedy=greedy, member=1, seed=7).act(obs)
        b = solo.policy(greedy=greedy, seed=7).act(obs)
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="member must be in"):
        population.policy(member=2)
    with pytest.raises(ValueError, match="multiple of the population size"):
        make_ppo(space, 9, config=PPO_CONFIGS["lstm"], seed=SEEDS)
    later = solo.state_dict() | {"optimizer": solo.optimizer.state_dict() | {"steps": [3]}}
    population.load_member_state_dicts([population.member_state_dict(0), later])
    assert population.optimizer.row_steps == [0, 3]  # each member's Adam keeps its own step count
