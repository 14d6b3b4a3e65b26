"""Several cities as one batched env (leave-one-city-out training)."""

from __future__ import annotations

import numpy as np
import pytest

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.train import TrainConfig, train
from unav_core.env import NavVectorEnv
from unav_core.env.multi import MultiWorldVectorEnv


def _env(worlds, n=4):
    return MultiWorldVectorEnv([NavVectorEnv(n, world=worlds[c]) for c in ("baghdad", "mosul")])


def _rollout(env, seed, steps=120):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rewards, worlds = [], []
    for _ in range(steps):
        mask = obs["action_mask"]
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        obs, r, term, trunc, info = env.step(actions)
        rewards.append(r)
        if "episode" in info:
            ep = info["episode"]
            worlds += ep["world"][ep["done"]].tolist()
    return np.array(rewards), worlds


def test_every_world_gets_episodes_and_the_same_seed_repeats(small_worlds):
    env = _env(small_worlds)
    assert env.num_envs == 8 and env.cities == ("baghdad", "mosul")
    r1, w1 = _rollout(env, seed=3)
    r2, w2 = _rollout(_env(small_worlds), seed=3)
    np.testing.assert_array_equal(r1, r2)
    assert w1 == w2 and set(w1) == {0, 1}
    r3, _ = _rollout(_env(small_worlds), seed=4)
    assert not np.array_equal(r1, r3)


def test_rejects_bad_actions_and_trains_and_resumes(small_worlds, tmp_path):
    env = _env(small_worlds)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape \\(8,\\)"):
        env.step(np.zeros(3, dtype=np.int64))
    cfg = TrainConfig(total_episodes=40, seed=1, checkpoint_every=1)
    full = train(_env(small_worlds), PPOConfig(rollout_steps=16), config=cfg)
    part = train(_env(small_worlds), PPOConfig(rollout_steps=16), config=TrainConfig(total_episodes=40, seed=1,
                 checkpoint_every=1), out_dir=tmp_path)
    again = train(_env(small_worlds), PPOConfig(rollout_steps=16), config=cfg, out_dir=tmp_path, resume=True)
    assert len(full.log) == len(part.log) == len(again.log)
    np.testing.assert_array_equal(full.log["return"].to_numpy(), part.log["return"].to_numpy())


def test_a_waiting_part_is_not_stepped_and_parts_wait_whole(small_worlds):
    """``step_rows``: the stepped part moves as it would under ``step``; the waiting one is untouched (its
    vehicles, clock and RNG), comes back with zero rows and no episode ending, and resumes where it was."""
    env, same = _env(small_worlds, n=1), _env(small_worlds, n=1)
    obs, _ = env.reset(seed=5)
    same.reset(seed=5)
    waiting = env.envs[1].state_dict()["core"]
    rng_before = waiting["rng"].bit_generator.state
    actions = np.array([int(np.flatnonzero(m)[0]) for m in obs["action_mask"]])
    o, r, term, trunc, _ = env.step_rows(actions, np.array([True, False]))
    o_ref, r_ref, *_ = same.step(actions)
    assert r[0] == r_ref[0] and (o["roads"][0] == o_ref["roads"][0]).all()
    assert r[1] == 0.0 and not term[1] and not trunc[1] and not o["roads"][1].any()
    after = env.envs[1].state_dict()["core"]
    assert after["vehicles"].keys() == waiting["vehicles"].keys()
    assert all(np.array_equal(after["vehicles"][k], waiting["vehicles"][k]) for k in waiting["vehicles"])
    assert after["rng"].bit_generator.state == rng_before
    with pytest.raises(ValueError, match="a part's vehicles step together"):
        _env(small_worlds, n=2).step_rows(np.zeros(4, dtype=int), np.array([True, False, True, True]))
