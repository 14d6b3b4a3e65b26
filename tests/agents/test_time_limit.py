"""The step limit is part of the MDP (``time_frac`` is observed): PPO and SAC treat it as terminal.

Pardo et al. (2018): with the remaining time in the state, reaching the limit is a true end of
the episode; bootstrapping there would tell the critic that waiting out the clock leads on to
more value. Both learners store the truncation as ``done`` and the env's reward unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unav_core.agents.ppo import PPOConfig, gae, make_ppo
from unav_core.agents.sac import SAC, SACConfig, soft_target
from unav_core.env import EnvConfig, NavVectorEnv


class Recorder:
    """The env, recording what each step returned."""

    def __init__(self, env):
        self.env, self.steps = env, []

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, actions):
        out = self.env.step(actions)
        self.steps.append((out[1].copy(), out[2].copy(), out[3].copy()))
        return out


def _short_limit_env(world, n=8):
    # every episode that does not reach its goal in 2 steps is truncated
    return NavVectorEnv(n, world=world, config=EnvConfig(min_step_limit=2, step_limit_factor=0.01))


def test_ppo_stores_truncation_as_terminal_without_bootstrap(nav_world):
    env = Recorder(_short_limit_env(nav_world))
    cfg = PPOConfig(rollout_steps=16)
    ppo = make_ppo(env.single_observation_space, env.num_envs, config=cfg, seed=0)
    obs, _ = env.reset(seed=0)
    ppo.start(obs)
    ppo.collect(env)
    rewards = np.stack([r for r, _, _ in env.steps])
    trunc = np.stack([t for _, _, t in env.steps])
    term = np.stack([t for _, t, _ in env.steps])
    assert trunc.sum() > 10
    np.testing.assert_array_equal(ppo.storage.dones.numpy(), (term | trunc).astype(np.float32))
    np.testing.assert_allclose(ppo.storage.rewards.numpy(), rewards * cfg.reward_scale, rtol=0, atol=1e-7)


def test_gae_does_not_bootstrap_past_a_done_step():
    # T = 2, one env: done at t = 0, so A_0 = r_0 - V_0 (hand-computed), whatever V_1 and V(s_T) are.
    rewards, values = torch.tensor([[1.0], [0.5]]), torch.tensor([[0.2], [7.0]])
    dones, next_value = torch.tensor([[1.0], [0.0]]), torch.tensor([3.0])
    adv, ret = gae(rewards, values, dones, next_value, gamma=0.99, lam=0.95)
    assert adv[0, 0].item() == pytest.approx(1.0 - 0.2)
    assert adv[1, 0].item() == pytest.approx(0.5 + 0.99 * 3.0 - 7.0)


def test_sac_stores_truncation_as_terminal(nav_world):
    env = Recorder(_short_limit_env(nav_world))
    sac = SAC(env.single_observation_space, env.num_envs, config=SACConfig(rollout_steps=12), seed=0)
    obs, _ = env.reset(seed=0)
    sac.start(obs)
    sac.collect(env)
    done = np.concatenate([(t | u) for _, t, u in env.steps])
    stored = sac.replay.state_dict()["rows"][0, :, -1].numpy()  # member 0; a row's last column is its done flag
    assert done.sum() > 10
    np.testing.assert_array_equal(stored, done.astype(np.float32))
    # and a done transition's target is its reward alone
    logits = torch.zeros((1, 3))
    q = torch.full((1, 3), 5.0)
    target = soft_target(torch.tensor([0.3]), torch.tensor([1.0]), logits, q, q, alpha=0.1, gamma=0.99)
    assert target.item() == pytest.approx(0.3)
