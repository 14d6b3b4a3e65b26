"""PPO math against hand-computed values, masking, and the recurrent replay's hidden-state resets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from unav_core.agents.nets import (
    ActorCritic,
    NetConfig,
    NonFiniteError,
    ObsShapes,
    episode_segments,
    masked_entropy,
    masked_logits,
    optimizer_step,
    sample_actions,
)
from unav_core.agents.ppo import PPOConfig, gae, ppo_loss

SHAPES = ObsShapes(n_slots=4, road_features=5, ego_features=3, goal_features=2)
SMALL = NetConfig(road_hidden=8, state_dim=16, goal_dim=4, core_dim=12)


def _obs(n: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    mask = (torch.rand(n, SHAPES.n_actions, generator=gen) > 0.4).float()
    mask[:, -1] = 1.0  # wait is always valid
    return {"roads": torch.randn(n, SHAPES.n_slots, SHAPES.road_features, generator=gen),
            "ego": torch.randn(n, SHAPES.ego_features, generator=gen),
            "goal": torch.randn(n, SHAPES.goal_features, generator=gen), "action_mask": mask}


def test_gae_matches_hand_computed_values():
    # γ = 0.9, λ = 0.8; episode ends at t = 1.
    # t=2: δ = 2 + 0.9·0.3 − 0.1 = 2.17, A = 2.17
    # t=1: δ = 0 − 0.2 = −0.2 (terminal: no bootstrap, no carry), A = −0.2
    # t=0: δ = 1 + 0.9·0.2 − 0.5 = 0.68, A = 0.68 + 0.9·0.8·(−0.2) = 0.536
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [0.2], [0.1]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    adv, ret = gae(rewards, values, dones, torch.tensor([0.3]), gamma=0.9, lam=0.8)
    torch.testing.assert_close(adv[:, 0], torch.tensor([0.536, -0.2, 2.17]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([1.036, 0.0, 2.27]))


def test_gae_with_lambda_one_is_discounted_return_minus_value():
    rewards = torch.tensor([[1.0], [1.0], [1.0]])
    values = torch.zeros(3, 1)
    adv, _ = gae(rewards, values, torch.zeros(3, 1), torch.tensor([10.0]), gamma=0.5, lam=1.0)
    torch.testing.assert_close(adv[:, 0], torch.tensor([1 + 0.5 + 0.25 + 1.25, 1 + 0.5 + 2.5, 1 + 5.0]))


def test_ppo_loss_matches_hand_computed_values():
    # ratios 1.5, 0.5, 1.1; A = 1, −1, 2; ε = 0.2:
    # min(1.5, 1.2) = 1.2; min(−0.5, −0.8) = −0.8; min(2.2, 2.2) = 2.2 → L_policy = 2.6 / 3
    old = torch.log(torch.tensor([0.2, 0.4, 0.5]))
    new = old + torch.log(torch.tensor([1.5, 0.5, 1.1]))
    loss = ppo_loss(new, old, torch.tensor([1.0, -1.0, 2.0]), torch.tensor([1.0, 2.0, 3.0]),
                    torch.tensor([1.5, 2.0, 1.0]), torch.tensor([0.5, 1.0, 1.5]),
                    clip_coef=0.2, vf_coef=0.5, ent_coef=0.01)
    torch.testing.assert_close(loss.policy, torch.tensor(2.6 / 3))
    torch.testing.assert_close(loss.value, torch.tensor(4.25 / 3))  # (0.25 + 0 + 4) / 3
    torch.testing.assert_close(loss.entropy, torch.tensor(-1.0))
    torch.testing.assert_close(loss.total, torch.tensor(-2.6 / 3 + 0.5 * 4.25 / 3 - 0.01))
    torch.testing.assert_close(loss.clip_fraction, torch.tensor(2 / 3))


def test_masked_softmax_entropy_and_sampling_never_pick_invalid_actions():
    logits = masked_logits(torch.tensor([[0.0, 0.0, 50.0]]), torch.tensor([[1.0, 1.0, 0.0]]))
    torch.testing.assert_close(torch.softmax(logits, -1), torch.tensor([[0.5, 0.5, 0.0]]))
    torch.testing.assert_close(masked_entropy(logits), torch.tensor([np.log(2.0)], dtype=torch.float32))
    gen = torch.Generator().manual_seed(0)
    mask = (torch.rand(4000, 9, generator=gen) > 0.6).float()
    mask[:, 8] = 1.0
    raw = torch.randn(4000, 9, generator=gen) * 5 + 20 * (1 - mask)  # invalid actions get the largest logits
    actions = sample_actions(masked_logits(raw, mask), gen)
    assert bool(mask[torch.arange(4000), actions].all())
    with pytest.raises(ValueError, match="no valid action"):
        masked_logits(torch.zeros(1, 3), torch.zeros(1, 3))


def test_episode_segments_cut_at_episode_starts():
    starts = np.zeros((4, 2), dtype=bool)
    starts[0, 0] = starts[2, 0] = True  # env 0: episode starts at t=0 and t=2; env 1 continues
    seg = episode_segments(starts, np.array([0, 1]))
    np.testing.assert_array_equal(seg.index, [[0, 2, 4], [1, 3, 5], [-1, -1, 6], [-1, -1, 7]])
    np.testing.assert_array_equal(seg.lengths, [2, 2, 4])
    np.testing.assert_array_equal(seg.env, [0, 0, 1])
    np.testing.assert_array_equal(seg.carries_state, [True, False, True])
    sub = episode_segments(starts, np.array([1]))
    np.testing.assert_array_equal(sub.index[:, 0], [4, 5, 6, 7])


def _stepwise(net, obs, prev_a, prev_r, starts, h0):
    """Reference: a Python loop over time steps, zeroing the state where an episode starts."""
    T, N = starts.shape
    state, out = h0, []
    for t in range(T):
        keep = torch.from_numpy(~starts[t]).float().view(1, -1, 1) if t > 0 else torch.ones(1, N, 1)
        state = tuple(s * keep for s in state)
        logits, value, state = net.step({k: v[t] for k, v in obs.items()}, prev_a[t], prev_r[t], state)
        out.append((logits, value))
    return torch.stack([o[0] for o in out]), torch.stack([o[1] for o in out])


def test_lstm_replay_resets_hidden_at_episode_starts_and_carries_it_otherwise():
    gen = torch.Generator().manual_seed(1)
    torch.manual_seed(1)
    net = ActorCritic(SHAPES, SMALL, use_lstm=True)
    T, N = 7, 3
    flat = _obs(T * N, gen)
    obs = {k: v.view(T, N, *v.shape[1:]) for k, v in flat.items()}
    prev_a = torch.randint(-1, SHAPES.n_actions, (T, N), generator=gen)
    prev_r = torch.randn(T, N, generator=gen)
    starts = np.zeros((T, N), dtype=bool)
    starts[3, 0] = starts[1, 2] = starts[5, 2] = True
    h0 = (torch.randn(1, N, SMALL.core_dim, generator=gen), torch.randn(1, N, SMALL.core_dim, generator=gen))
    ref_logits, ref_values = _stepwise(net, obs, prev_a, prev_r, starts, h0)

    envs = np.array([0, 2])  # a minibatch of two whole env sequences
    idx = (envs[:, None] * T + np.arange(T)).ravel()

    def env_major(x):
        return x.transpose(0, 1).reshape(T * N, *x.shape[2:])[torch.from_numpy(idx)]

    with torch.no_grad():
        logits, values = net.replay({k: env_major(v) for k, v in obs.items()}, env_major(prev_a),
                                    env_major(prev_r), episode_segments(starts, envs), idx, h0)
    torch.testing.assert_close(values, env_major(ref_values), atol=1e-5, rtol=1e-5)
    finite = env_major(ref_logits) > -1e30
    torch.testing.assert_close(logits[finite], env_major(ref_logits)[finite], atol=1e-5, rtol=1e-5)

    # The stored state reaches exactly the steps before each env's first reset.
    h0_other = (h0[0] + 1.0, h0[1] - 1.0)
    with torch.no_grad():
        _, values2 = net.replay({k: env_major(v) for k, v in obs.items()}, env_major(prev_a),
                                env_major(prev_r), episode_segments(starts, envs), idx, h0_other)
    changed = (values2 - values).abs().view(2, T) > 1e-6
    np.testing.assert_array_equal(changed[0].numpy(), [True] * 3 + [False] * 4)  # env 0 resets at t=3
    np.testing.assert_array_equal(changed[1].numpy(), [True] + [False] * 6)  # env 2 resets at t=1


def test_lstm_input_is_eq_11():
    torch.manual_seed(0)
    net = ActorCritic(SHAPES, SMALL, use_lstm=True)
    obs = _obs(2, torch.Generator().manual_seed(0))
    x = net.lstm_input(obs, torch.tensor([2, -1]), torch.tensor([0.5, 0.0]))
    n_feat = SMALL.state_dim + SMALL.goal_dim
    assert x.shape == (2, n_feat + SHAPES.n_actions + 1)
    np.testing.assert_array_equal(x[0, n_feat:].detach().numpy(), [0, 0, 1, 0, 0, 0.5])  # onehot(a=2), r=0.5
    np.testing.assert_array_equal(x[1, n_feat:].detach().numpy(), [0, 0, 0, 0, 0, 0])  # episode start: none, 0


def test_optimizer_step_refuses_non_finite_loss_and_gradient():
    w = torch.nn.Parameter(torch.tensor([1.0]))
    opt = torch.optim.Adam([w], lr=0.1)
    with pytest.raises(NonFiniteError, match="loss is nan"):
        optimizer_step(w.sum() * float("nan"), opt, max_grad_norm=0.5, what="loss")
    with pytest.raises(NonFiniteError, match="gradient norm"):
        optimizer_step(torch.sqrt(w - 1.0).sum(), opt, max_grad_norm=0.5, what="loss")  # d/dw sqrt(0) = inf
    assert float(w) == 1.0


def test_config_and_space_errors_are_clear():
    with pytest.raises(ValueError, match="PPOConfig.gamma"):
        PPOConfig(gamma=1.5)
    space = gym.spaces.Dict({"roads": gym.spaces.Box(0, 1, (4, 5)), "ego": gym.spaces.Box(0, 1, (3,)),
                             "goal": gym.spaces.Box(0, 1, (2,)), "action_mask": gym.spaces.Box(0, 1, (4,))})
    with pytest.raises(ValueError, match="action_mask has shape"):
        ObsShapes.from_space(space)


# ---------------------------------------------------------------------------------------------
# Rollouts on the real crop (fixture ``nav_world``)
# ---------------------------------------------------------------------------------------------

def _perturbed_ppo(world, n, **cfg):
    from unav_core.agents.ppo import PPO
    from unav_core.env import NavVectorEnv

    env = NavVectorEnv(n, world=world)
    obs, _ = env.reset(seed=0)
    ppo = PPO(env.single_observation_space, n, config=PPOConfig(**cfg), seed=0)
    with torch.no_grad():  # a non-uniform policy, so that a replay mismatch would show
        for p in ppo.net.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    ppo.start(obs)
    return env, ppo


def test_rollout_masks_actions_and_resets_state_where_episodes_end(nav_world):
    env, ppo = _perturbed_ppo(nav_world, 16)
    for _ in range(3):
        ppo.collect(env)  # the env raises on any masked action
        mask = ppo.buf_obs["action_mask"]
        assert bool(mask.gather(-1, ppo.buf_actions.unsqueeze(-1)).all())
        h, c = ppo._state
        ended = torch.from_numpy(ppo._starts)
        assert ended.any() and (~ended).any()
        assert torch.all(h[0, ended] == 0) and torch.all(c[0, ended] == 0)
        assert torch.all(h[0, ~ended].abs().sum(-1) > 0)  # carried where the episode goes on
        np.testing.assert_array_equal(ppo.buf_prev_action[1:][torch.from_numpy(ppo.buf_starts[1:])].numpy(), -1)


def test_replayed_sequences_reproduce_the_rollout_log_probs(nav_world):
    env, ppo = _perturbed_ppo(nav_world, 16, learning_rate=1e-12, update_epochs=1)
    for _ in range(2):
        ppo.collect(env)
        assert ppo.buf_starts[1:].any()  # episodes start inside the replayed sequences
        metrics = ppo.update()
        assert metrics["approx_kl"] < 1e-7 and metrics["clip_fraction"] == 0.0
