"""Other RL libraries on the env: sb3-contrib MaskablePPO on ``gymnasium.make`` with no wrapper,
and the SB3 ``VecEnv`` adapter over the batched env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO

from unav_core.env import NavVectorEnv
from unav_core.env.sb3 import SB3VecEnv
from unav_core.world_building import ENV_ID


@pytest.fixture(autouse=True)
def sb3_logs_in_tmp_path(tmp_path, monkeypatch):
    """SB3 makes a log folder on every ``learn``, by default ``SB3-<date>`` in the system temp folder:
    ``SB3_LOGDIR`` puts it in the test's own."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))
    return tmp_path / "sb3"


def _success_rate(world, choose) -> float:
    """Success over every held-out task of ``world``, one episode each, with ``choose(obs, env) -> action``."""
    env = gym.make(ENV_ID, world=world)
    successes = []
    for k, task in enumerate(world.tasks.indices(split="eval")):
        obs, _ = env.reset(seed=1000 + k, options={"task": int(task)})
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(choose(obs, env))
            done = terminated or truncated
        successes.append(info["episode"]["success"])
    return float(np.mean(successes))


@pytest.mark.slow
def test_maskable_ppo_on_gymnasium_make_beats_a_random_masked_policy(nav_world):
    # Measured on the 800 m Erbil crop (180 held-out tasks, seed 0): random masked policy 0.02
    # success; MaskablePPO (ent_coef 0.01) 0.38 after 8,192 steps (16 s on one thread), 0.62 after
    # 16,384. Without the entropy bonus it stayed at 0.06 after 8,192 steps.
    torch.set_num_threads(1)
    env = gym.make(ENV_ID, world=nav_world)  # no ActionMasker: the env has action_masks()
    model = MaskablePPO("MultiInputPolicy", env, n_steps=512, batch_size=128, n_epochs=4, ent_coef=0.01,
                        seed=0, device="cpu")
    model.learn(8192)
    rng = np.random.default_rng(0)
    random = _success_rate(nav_world, lambda obs, e: int(rng.choice(np.flatnonzero(e.unwrapped.action_masks()))))
    trained = _success_rate(nav_world, lambda obs, e: int(
        model.predict(obs, action_masks=e.unwrapped.action_masks(), deterministic=True)[0]))
    assert trained >= random + 0.15, (trained, random)


def test_adapter_masks_autoreset_and_terminal_observation(nav_world):
    vec = SB3VecEnv(NavVectorEnv(6, world=nav_world), seed=3)
    obs = vec.reset()
    assert obs["roads"].shape[0] == 6
    masks = vec.action_masks()
    np.testing.assert_array_equal(masks, obs["action_mask"].astype(bool))
    rows = vec.env_method("action_masks", indices=[1, 4])
    np.testing.assert_array_equal(np.stack(rows), masks[[1, 4]])
    assert vec.get_attr("num_envs", indices=[0, 2]) == [6, 6]
    finished = 0
    rng = np.random.default_rng(0)
    for _ in range(300):
        masks = vec.action_masks()
        obs, reward, done, infos = vec.step((rng.random(masks.shape) * masks).argmax(axis=1))
        assert reward.dtype == np.float32 and done.shape == (6,)
        for i in np.flatnonzero(done):
            finished += 1
            term = infos[i]["terminal_observation"]
            assert term["ego"][3] > 0 and obs["ego"][i, 3] == 0  # the next episode started
            assert {"r", "l"} <= set(infos[i]["episode"]) and "is_success" in infos[i]
    assert finished > 0


def test_adapter_replaces_a_masked_action_by_wait(nav_world):
    twin = [SB3VecEnv(NavVectorEnv(4, world=nav_world), seed=5) for _ in range(2)]
    for vec in twin:
        vec.reset()
    masks = twin[0].action_masks()
    wait = masks.shape[1] - 1
    masked = np.array([np.flatnonzero(~row)[0] if not row.all() else wait for row in masks])
    assert (masked != wait).any()
    a, b = twin[0].step(masked), twin[1].step(np.full(4, wait))
    for k in a[0]:
        np.testing.assert_array_equal(a[0][k], b[0][k])
    np.testing.assert_array_equal(a[1], b[1])


def test_sb3_learners_run_through_the_adapter(nav_world, sb3_logs_in_tmp_path):
    torch.set_num_threads(1)
    for algo in (PPO, MaskablePPO):
        vec = SB3VecEnv(NavVectorEnv(8, world=nav_world), seed=0)
        model = algo("MultiInputPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(512)
        assert model.num_timesteps >= 512
        assert model.logger.dir == str(sb3_logs_in_tmp_path)  # not a SB3-<date> folder in the system temp


def test_adapter_rejects_other_envs(nav_world):
    with pytest.raises(TypeError, match="NavVectorEnv"):
        SB3VecEnv(gym.make(ENV_ID, world=nav_world))
