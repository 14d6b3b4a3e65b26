"""PPO math against hand-computed values, masking, the recurrent replay against a per-step reference, Adam."""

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
    masked_entropy,
    masked_logits,
    sample_actions,
)
from unav_core.agents.optim import MemberAdam, optimizer_step
from unav_core.agents.ppo import PPOConfig, gae, make_ppo, ppo_loss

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


def _reference_minibatch(net, obs, prev_a, prev_r, keep, h0):
    """Slow reference: ``nn.LSTMCell``'s kernel (the LSTM's weights) step by step over ``(L, B)``, the
    state zeroed where ``keep`` is 0, then the heads; returns logits and values, ``(L, B, ...)``."""
    L, B = keep.shape
    weights = (net.lstm.weight_ih[0], net.lstm.weight_hh[0], net.lstm.bias_ih[0], net.lstm.bias_hh[0])
    h, c = h0
    logits, values = [], []
    for t in range(L):
        step_obs = {k: v[t].unsqueeze(0) for k, v in obs.items()}  # the network's one member
        x = net.lstm_input(step_obs, prev_a[t].unsqueeze(0), prev_r[t].unsqueeze(0))[0]
        h, c = torch.lstm_cell(x, (h * keep[t, :, None], c * keep[t, :, None]), *weights)
        lg, v = net.heads(h.unsqueeze(0), step_obs["action_mask"])
        logits.append(lg[0])
        values.append(v[0])
    return torch.stack(logits), torch.stack(values)


def _minibatch(L=7, B=5, seed=1):
    gen = torch.Generator().manual_seed(seed)
    obs = {k: v.view(L, B, *v.shape[1:]) for k, v in _obs(L * B, gen).items()}
    prev_a = torch.randint(-1, SHAPES.n_actions, (L, B), generator=gen)
    prev_r = torch.randn(L, B, generator=gen)
    keep = torch.ones(L, B)
    keep[3, 0] = keep[1, 2] = keep[5, 2] = keep[6, 4] = 0.0  # episode starts inside sequences
    h0 = (torch.randn(B, SMALL.core_dim, generator=gen), torch.randn(B, SMALL.core_dim, generator=gen))
    return obs, prev_a, prev_r, keep, h0


def _loss(logits, values, action, gen):
    n = action.numel()
    old_logp = torch.log(torch.rand(n, generator=gen) * 0.5 + 0.2)
    adv, ret = torch.randn(n, generator=gen), torch.randn(n, generator=gen)
    new_logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
    return ppo_loss(new_logp, old_logp, (adv - adv.mean()) / (adv.std() + 1e-8), values, ret,
                    masked_entropy(logits), clip_coef=0.2, vf_coef=0.5, ent_coef=0.01).total


def test_fast_replay_loss_and_gradients_equal_a_per_step_lstm_cell_loop():
    torch.manual_seed(1)
    net = ActorCritic(SHAPES, SMALL, use_lstm=True)
    with torch.no_grad():  # away from the zero-bias initialisation, so every gate matters
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    obs, prev_a, prev_r, keep, h0 = _minibatch()
    L, B = keep.shape
    valid = obs["action_mask"] > 0.5
    action = torch.multinomial(valid.view(L * B, -1).float(), 1, generator=torch.Generator().manual_seed(2))[:, 0]

    ref_logits, ref_values = _reference_minibatch(net, obs, prev_a, prev_r, keep, h0)
    ref_loss = _loss(ref_logits.view(L * B, -1), ref_values.view(-1), action, torch.Generator().manual_seed(3))
    ref_grads = torch.autograd.grad(ref_loss, list(net.parameters()))

    flat = {k: v.reshape(1, L * B, *v.shape[2:]) for k, v in obs.items()}  # one member, time-major rows l·B + b
    logits, values = net.replay(flat, prev_a.reshape(1, -1), prev_r.reshape(1, -1), keep.unsqueeze(0),
                                tuple(h.unsqueeze(0) for h in h0))
    logits, values = logits[0], values[0]
    loss = _loss(logits, values, action, torch.Generator().manual_seed(3))
    grads = torch.autograd.grad(loss, list(net.parameters()))

    torch.testing.assert_close(values, ref_values.view(-1), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(loss, ref_loss, atol=1e-5, rtol=1e-5)
    for (name, _), g, g_ref in zip(net.named_parameters(), grads, ref_grads):
        torch.testing.assert_close(g, g_ref, atol=1e-5, rtol=1e-5, msg=f"gradient of {name}")
    assert all(float(g.abs().max()) > 0 for g in grads)  # every parameter takes part


def test_flat_adam_matches_torch_adam_and_clips_like_clip_grad_norm():
    torch.manual_seed(0)
    nets = [torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.Tanh(), torch.nn.Linear(3, 2)) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    ours = MemberAdam(nets[0].parameters(), lr=0.01, eps=1e-5)
    theirs = torch.optim.Adam(nets[1].parameters(), lr=0.01, eps=1e-5)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        x = torch.randn(8, 4, generator=gen) * 10
        optimizer_step(nets[0](x).pow(2).mean(), ours, max_grad_norm=0.5, what="loss")
        theirs.zero_grad()
        nets[1](x).pow(2).mean().backward()
        torch.nn.utils.clip_grad_norm_(nets[1].parameters(), 0.5)
        theirs.step()
    for p, q in zip(nets[0].parameters(), nets[1].parameters()):
        torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5)
    restored = MemberAdam(nets[1].parameters(), lr=0.01, eps=1e-5)
    restored.load_state_dict(ours.state_dict())
    assert restored.steps == 5 and torch.equal(restored.exp_avg_sq, ours.exp_avg_sq)
    with pytest.raises(ValueError, match="another network size"):
        MemberAdam([torch.nn.Parameter(torch.zeros(3))], lr=0.1).load_state_dict(ours.state_dict())


def test_lstm_input_is_eq_11():
    torch.manual_seed(0)
    net = ActorCritic(SHAPES, SMALL, use_lstm=True)
    obs = {k: v.unsqueeze(0) for k, v in _obs(2, torch.Generator().manual_seed(0)).items()}  # one member
    x = net.lstm_input(obs, torch.tensor([[2, -1]]), torch.tensor([[0.5, 0.0]]))[0]
    n_feat = SMALL.state_dim + SMALL.goal_dim
    assert x.shape == (2, n_feat + SHAPES.n_actions + 1)
    np.testing.assert_array_equal(x[0, n_feat:].detach().numpy(), [0, 0, 1, 0, 0, 0.5])  # onehot(a=2), r=0.5
    np.testing.assert_array_equal(x[1, n_feat:].detach().numpy(), [0, 0, 0, 0, 0, 0])  # episode start: none, 0


def test_optimizer_step_refuses_non_finite_loss_and_gradient():
    w = torch.nn.Parameter(torch.tensor([1.0]))
    opt = MemberAdam([w], lr=0.1)
    with pytest.raises(NonFiniteError, match="loss is nan"):
        optimizer_step(w.sum() * float("nan"), opt, max_grad_norm=0.5, what="loss")
    with pytest.raises(NonFiniteError, match="gradient norm"):
        optimizer_step(torch.sqrt(w - 1.0).sum(), opt, max_grad_norm=0.5, what="loss")  # d/dw sqrt(0) = inf
    assert float(w.detach()) == 1.0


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
    from unav_core.env import NavVectorEnv

    env = NavVectorEnv(n, world=world)
    obs, _ = env.reset(seed=0)
    ppo = make_ppo(env.single_observation_space, n, config=PPOConfig(**cfg), seed=0)
    with torch.no_grad():  # a non-uniform policy, so that a replay mismatch would show
        for p in ppo.net.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    ppo.start(obs)
    return env, ppo


def test_rollout_masks_actions_and_resets_state_where_episodes_end(nav_world):
    env, ppo = _perturbed_ppo(nav_world, 16)
    for _ in range(3):
        ppo.collect(env)  # the env raises on any masked action
        mask = ppo.storage.obs["action_mask"]
        assert bool(mask.gather(-1, ppo.storage.actions.unsqueeze(-1)).all())
        h, c = ppo._state
        ended = torch.from_numpy(ppo._starts)
        assert ended.any() and (~ended).any()
        assert torch.all(h[0, ended] == 0) and torch.all(c[0, ended] == 0)
        assert torch.all(h[0, ~ended].abs().sum(-1) > 0)  # carried where the episode goes on
        np.testing.assert_array_equal(ppo.storage.prev_action[1:][torch.from_numpy(ppo.storage.starts[1:])].numpy(), -1)


def test_replayed_sequences_reproduce_the_rollout_log_probs(nav_world):
    env, ppo = _perturbed_ppo(nav_world, 16, learning_rate=1e-12, update_epochs=1)
    for _ in range(2):
        ppo.collect(env)
        assert ppo.storage.starts[1:].any()  # episodes start inside the replayed sequences
        metrics = ppo.update()
        assert metrics["approx_kl"] < 1e-7 and metrics["clip_fraction"] == 0.0
