"""Algorithm 1's update schedule (one PPO update per finished episode) and whole-episode memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from one_vehicle_envs import one_vehicle_worlds

from unav_core.agents.ppo import EpisodePPO, PPOConfig, episode_gae, gae, make_ppo
from unav_core.agents.ppo.storage import Episode, EpisodeStore, member_replay, observation, unpack
from unav_core.agents.train import TrainConfig, train


def _env(world, n=16):
    return one_vehicle_worlds(world, n)


class _Spy:
    """Records what each episode update and each gradient step saw (wrapping the learner's own methods)."""

    def __init__(self, monkeypatch):
        self.updates: list[dict] = []
        update, step = EpisodePPO._update_members, EpisodePPO._gradient_step

        def spy_update(learner, episodes):
            (episode,) = episodes  # a learner alone: one member
            col = unpack(episode.rows, learner._layout, learner.shapes)
            self.updates.append({"steps": len(episode), "reward": float(col["reward"].sum()),
                                 "prev_action": col["prev_action"].long().tolist(), "minibatches": []})
            return update(learner, episodes)

        def spy_step(learner, logits, values, col, adv, **kwargs):
            self.updates[-1]["minibatches"].append(int(kwargs["weights"][0].sum()))  # the member's transitions
            return step(learner, logits, values, col, adv, **kwargs)

        monkeypatch.setattr(EpisodePPO, "_update_members", spy_update)
        monkeypatch.setattr(EpisodePPO, "_gradient_step", spy_step)


@pytest.mark.parametrize("minibatch", [64, 16])
def test_one_update_per_finished_episode_on_its_own_transitions(nav_world, monkeypatch, minibatch):
    spy = _Spy(monkeypatch)
    cfg = PPOConfig(schedule="episode", episode_minibatch=minibatch)
    result = train(_env(nav_world), cfg, config=TrainConfig(total_episodes=40, seed=1))
    log = result.log
    assert result.updates == len(log) == len(spy.updates) == 40  # #updates = #finished episodes, none past the budget
    # update i is on episode i (finish order, env order within a step) and on its transitions only
    np.testing.assert_array_equal([u["steps"] for u in spy.updates], log["steps"].to_numpy())
    np.testing.assert_allclose([u["reward"] / cfg.reward_scale for u in spy.updates], log["return"].to_numpy(),
                               rtol=1e-4, atol=1e-3)
    for u in spy.updates:
        assert u["prev_action"][0] == -1 and min(u["prev_action"][1:], default=0) >= 0  # one episode start
        T = u["steps"]
        full, rest = divmod(T, minibatch)
        assert u["minibatches"] == ([minibatch] * full + [rest] * (rest > 0)) * cfg.update_epochs
    gradient_steps = sum(cfg.update_epochs * math.ceil(T / minibatch) for T in log["steps"])
    assert result.learner.optimizer.steps == gradient_steps
    if minibatch == 16:
        assert (log["steps"] > 16).any()  # the split into several minibatches was exercised


def test_a_round_waits_for_every_row_and_its_lag_is_the_earlier_updates_gradient_steps(nav_world):
    """Several rows per member: every row drives one episode, then the member learns them in the order they
    ended; the k-th waited for the gradient steps of the k − 1 before it (hand-computed from the log)."""
    cfg = PPOConfig(schedule="episode")
    result = train(_env(nav_world, 4), cfg, config=TrainConfig(total_episodes=24, seed=3))
    log = result.log
    assert result.updates == 24 and (log.groupby("update").size() == 4).all()  # rounds of 4 episodes
    for _, round_ in log.groupby("update"):
        steps = round_["steps"].to_numpy()
        grads = cfg.update_epochs * np.ceil(steps / cfg.episode_minibatch)
        waited = np.concatenate([[0.0], np.cumsum(grads)[:-1]])
        assert round_["policy_lag"].iloc[0] == pytest.approx(np.average(waited, weights=steps))


def test_episode_schedule_resumes_bit_for_bit(nav_world, tmp_path):
    cfg, run = PPOConfig(schedule="episode", bptt_steps=0), TrainConfig(total_episodes=30, checkpoint_every=5, seed=2)
    full = train(_env(nav_world, 2), cfg, config=run)

    def kill(update, metrics):
        if update >= 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(_env(nav_world, 2), cfg, config=run, out_dir=tmp_path, callback=kill)
    resumed = train(_env(nav_world, 2), cfg, config=run, out_dir=tmp_path, resume=True)
    assert resumed.log.equals(full.log) and resumed.updates == full.updates
    a, b = full.learner.net.state_dict(), resumed.learner.net.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_store_keeps_each_envs_episode_and_its_entering_states():
    store = EpisodeStore(2, 3, 2, capacity=2)
    active = np.array([True, True])
    for t in range(5):  # grows past its capacity
        rows = torch.tensor([[t, 0.0, 0.0], [t, 1.0, 0.0]])
        state = (torch.full((2, 2), float(t)), torch.full((2, 2), -float(t)))
        store.add(rows, state, np.array([10.0 * t, 0.0]), active)
        if t == 2:
            (ep,) = store.pop(np.array([False, True]))  # env 1's episode ends after 3 steps
            np.testing.assert_array_equal(ep.rows[:, 0].numpy(), [0, 1, 2])
            np.testing.assert_array_equal(ep.states[:, 1, 0].numpy(), [0, -1, -2])
            assert ep.row == 1
            active = np.array([True, False])  # env 1 waits: nothing of it is stored
    (a, b) = store.pop(np.array([True, True]))
    np.testing.assert_array_equal(a.rows[:, 0].numpy(), [0, 1, 2, 3, 4])
    assert a.acted_at == pytest.approx(20.0) and (a.row, b.row) == (0, 1)  # mean of 0, 10, .., 40
    assert len(b) == 0


def test_replay_layout_cuts_each_members_episode_into_sequences_from_their_stored_states():
    T, L = 11, 4
    states = torch.arange(T, dtype=torch.float32).view(T, 1, 1).expand(T, 2, 1).clone()
    ep = Episode(torch.arange(T, dtype=torch.float32).unsqueeze(1), states)
    short = Episode(100 + torch.arange(5, dtype=torch.float32).unsqueeze(1), states[:5] + 100)
    r = member_replay([ep, short, None], L, 1, 1)
    assert r.rows.shape == (3, 4 * 3, 1) and r.h0[0].shape == (3, 3, 1)
    np.testing.assert_array_equal(r.rows[0, r.position, 0].numpy(), np.arange(T))  # position[t] is step t's row
    np.testing.assert_array_equal(r.rows[1, r.position[:5], 0].numpy(), 100 + np.arange(5))
    np.testing.assert_array_equal(r.h0[0][0, :, 0].numpy(), [0, 4, 8])  # each sequence from the state at its start
    np.testing.assert_array_equal(r.h0[0][1, :, 0].numpy(), [100, 104, 0])  # past the short episode: zeros
    np.testing.assert_array_equal(r.rows[0, :, 0].view(L, 3).T.numpy(), [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 0]])
    assert not r.rows[2].any()  # a member without an episode: zero rows
    whole = member_replay([Episode(ep.rows, torch.zeros(T, 2, 0))], 0, 1, 3)  # whole-episode memory keeps no states
    assert whole.rows.shape == (1, T, 1) and torch.equal(whole.h0[0], torch.zeros(1, 1, 3))


def test_episode_gae_is_gae_over_each_episode():
    """Hand-computed: rewards (1, 0, 2), values (0.5, 0.2, 0.1), γ = 0.9, λ = 0.5, terminal at the end."""
    rewards, values = torch.tensor([[1.0, 0.0, 2.0, 0.0]]), torch.tensor([[0.5, 0.2, 0.1, 9.0]])
    valid = torch.tensor([[True, True, True, False]])  # the 4th step is padding
    adv, ret = episode_gae(rewards, values, valid, gamma=0.9, lam=0.5)
    d = [1 + 0.9 * 0.2 - 0.5, 0 + 0.9 * 0.1 - 0.2, 2 - 0.1]  # δ_t
    a2 = d[2]
    a1 = d[1] + 0.45 * a2
    a0 = d[0] + 0.45 * a1
    torch.testing.assert_close(adv, torch.tensor([[a0, a1, a2, 0.0]]))
    torch.testing.assert_close(ret, torch.tensor([[a0 + 0.5, a1 + 0.2, a2 + 0.1, 0.0]]))
    dones = torch.tensor([[0.0], [0.0], [1.0]])
    ref, _ = gae(rewards[0, :3, None], values[0, :3, None], dones, torch.zeros(1), gamma=0.9, lam=0.5)
    torch.testing.assert_close(adv[0, :3], ref[:, 0])


# ---------------------------------------------------------------------------------------------
# Whole-episode memory: the gradient of a late step's loss reaches the episode's first step.
# ---------------------------------------------------------------------------------------------

def _late_step_gradient_at_step_0(nav_world, bptt_steps: int) -> tuple[float, int]:
    env = _env(nav_world, 4)
    ppo = make_ppo(env.single_observation_space, 4, config=PPOConfig(schedule="episode", bptt_steps=bptt_steps), seed=0)
    ppo.start(env.reset(seed=0)[0])
    episode = None
    while episode is None:  # the first finished episode longer than two BPTT windows
        ppo.collect(env)
        episode = next((e for e in ppo._finished if len(e) > 17), None)
        ppo._finished = []
    replay = member_replay([episode], bptt_steps, ppo._width, ppo._state_size)
    rows = replay.rows.clone().requires_grad_(True)
    col = unpack(rows, ppo._layout, ppo.shapes)  # the learner's one member
    logits, _ = ppo.net.replay(observation(col), col["prev_action"].long(), col["prev_reward"], None, replay.h0)
    last = replay.position[len(episode) - 1]
    torch.log_softmax(logits[0, last], -1).max().backward()  # a loss at the episode's last step
    first = replay.position[0]
    return float(rows.grad[0, first].abs().sum()), len(episode)


def test_whole_episode_memory_carries_the_gradient_to_the_first_step(nav_world):
    reach, T = _late_step_gradient_at_step_0(nav_world, 0)
    assert T > 17 and reach > 0.0
    truncated, T8 = _late_step_gradient_at_step_0(nav_world, 8)
    assert T8 > 17 and truncated == 0.0  # with 8-step truncation the last step's loss never sees step 0


def test_rollout_schedule_whole_episode_memory_is_one_sequence_per_env(nav_world):
    env = _env(nav_world, 4)
    ppo = make_ppo(env.single_observation_space, 4, config=PPOConfig(bptt_steps=0, rollout_steps=32), seed=0)
    ppo.start(env.reset(seed=0)[0])
    ppo.collect(env)
    assert ppo.config.sequence_steps == 32 and ppo.storage.h[0].shape[0] == 1
    metrics = ppo.update()
    assert metrics["updates"] == 1.0 and ppo.optimizer.steps == ppo.config.update_epochs  # 4 sequences: 1 minibatch


def test_schedule_and_memory_config_errors_are_clear():
    with pytest.raises(ValueError, match="PPOConfig.schedule"):
        PPOConfig(schedule="batch")
    with pytest.raises(ValueError, match="PPOConfig.bptt_steps"):
        PPOConfig(bptt_steps=-1)
    with pytest.raises(ValueError, match="PPOConfig.episode_minibatch"):
        PPOConfig(episode_minibatch=0)
    with pytest.raises(ValueError, match="multiple of bptt_steps"):
        PPOConfig(bptt_steps=5)
    assert PPOConfig().schedule == "rollout" and PPOConfig().bptt_steps == 8 and PPOConfig().episode_minibatch == 64



@pytest.mark.parametrize("bptt_steps", [8, 0])
def test_replayed_episodes_reproduce_the_acting_log_probs(nav_world, bptt_steps):
    env = _env(nav_world, 8)
    cfg = PPOConfig(schedule="episode", bptt_steps=bptt_steps, learning_rate=1e-12, update_epochs=1)
    ppo = make_ppo(env.single_observation_space, 8, config=cfg, seed=0)
    with torch.no_grad():  # a non-uniform policy, so that a replay mismatch would show
        for p in ppo.net.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    ppo.start(env.reset(seed=0)[0])
    lengths = []
    while max(lengths, default=0) <= 2 * 8:  # until an episode longer than two BPTT windows was replayed
        ppo.collect(env)
        lengths += [len(e) for e in ppo._finished]
        metrics = ppo.update()
        assert metrics["approx_kl"] < 1e-7 and metrics["clip_fraction"] == 0.0


def test_replay_without_resets_equals_the_masked_lstm_replay():
    from unav_core.agents.nets import ActorCritic, NetConfig, ObsShapes

    shapes, L, B = ObsShapes(n_slots=3, road_features=4, ego_features=2, goal_features=2), 9, 3
    torch.manual_seed(0)
    net = ActorCritic(shapes, NetConfig(road_hidden=6, state_dim=8, goal_dim=3, core_dim=5), use_lstm=True)
    gen = torch.Generator().manual_seed(1)
    obs = {"roads": torch.randn(1, L * B, 3, 4, generator=gen), "ego": torch.randn(1, L * B, 2, generator=gen),
           "goal": torch.randn(1, L * B, 2, generator=gen), "action_mask": torch.ones(1, L * B, 4)}
    prev_a, prev_r = torch.randint(-1, 4, (1, L * B), generator=gen), torch.randn(1, L * B, generator=gen)
    h0 = (torch.randn(1, B, 5, generator=gen), torch.randn(1, B, 5, generator=gen))
    results = []
    for keep in (torch.ones(1, L, B), None):
        logits, values = net.replay(obs, prev_a, prev_r, keep, h0)
        loss = logits.pow(2).mean() + values.pow(2).mean()
        results.append((logits, values, torch.autograd.grad(loss, list(net.parameters()))))
    (la, va, ga), (lb, vb, gb) = results
    torch.testing.assert_close(lb, la, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(vb, va, atol=1e-5, rtol=1e-5)
    for x, y in zip(ga, gb):
        torch.testing.assert_close(y, x, atol=1e-5, rtol=1e-5)
