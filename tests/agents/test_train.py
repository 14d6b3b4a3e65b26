"""Training loop: log, checkpoints, exact resume, determinism, NaN guard; learning on a real crop."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from one_vehicle_envs import one_vehicle_worlds

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.agents.train import Member, TrainConfig, TrainingDivergedError, load_checkpoint, train, train_population
from unav_core.env import NavVectorEnv
from unav_core.study.runs.evaluate import run_episodes
from unav_core.study.runs.health import run_health
from unav_core.tasks.curriculum import CurriculumSampler, UniformSampler


def _env(world, n=16, *, curriculum=False, one_per_world=False):
    """``n`` vehicles in one world, or (``one_per_world``: Algorithm 1's schedule) one in each of ``n``."""
    if one_per_world:
        return one_vehicle_worlds(world, n, curriculum=curriculum)
    idx = world.tasks.indices(split="train")
    sampler = CurriculumSampler(world.tasks, idx) if curriculum else UniformSampler(idx)
    return NavVectorEnv(n, world=world, sampler=sampler)


class RandomPolicy:
    """Uniform over the valid actions: the baseline the learning tests must beat."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self, num_envs: int) -> None:
        pass

    def act(self, obs, env=None) -> np.ndarray:
        valid = obs["action_mask"] > 0.5
        u = self.rng.random(valid.shape) * valid
        return u.argmax(axis=1)


@pytest.mark.parametrize(("learner", "every", "kill_at"), [
    (PPOConfig(), 2, 5), (PPOConfig(use_lstm=False), 2, 5),
    (SACConfig(learning_starts=256, gradient_steps=1), 40, 90)], ids=["lstm_ppo", "mlp_ppo", "sac"])
def test_killed_run_resumes_to_the_same_result(nav_world, tmp_path, learner, every, kill_at):
    cfg = TrainConfig(total_episodes=120, checkpoint_every=every, seed=3)
    full = train(_env(nav_world, curriculum=True), learner, config=cfg, out_dir=tmp_path / "full")

    def kill(update, metrics):
        if update == kill_at:
            raise KeyboardInterrupt  # killed one update after a checkpoint

    with pytest.raises(KeyboardInterrupt):
        train(_env(nav_world, curriculum=True), learner, config=cfg, out_dir=tmp_path / "cut", callback=kill)
    resumed = train(_env(nav_world, curriculum=True), learner, config=cfg, out_dir=tmp_path / "cut", resume=True)
    pd.testing.assert_frame_equal(resumed.log, full.log)
    a, b = full.learner.state_dict(), resumed.learner.state_dict()
    net = "net" if "net" in a else "actor"
    for k in a[net]:
        assert torch.equal(a[net][k], b[net][k]), k
    assert resumed.env_steps == full.env_steps and resumed.updates == full.updates
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "cut" / "episodes.parquet"), full.log)
    again = train(_env(nav_world, curriculum=True), learner, config=cfg, out_dir=tmp_path / "cut", resume=True)
    assert again.updates == full.updates  # a finished run returns at once


def test_same_seed_same_run_other_seed_other_run(nav_world):
    cfg = TrainConfig(total_episodes=150, seed=5)
    a = train(_env(nav_world), PPOConfig(), config=cfg)
    b = train(_env(nav_world), PPOConfig(), config=cfg)
    c = train(_env(nav_world), PPOConfig(), config=TrainConfig(total_episodes=150, seed=6))
    pd.testing.assert_frame_equal(a.log, b.log)
    assert not a.log["task_index"].equals(c.log["task_index"])
    log = a.log
    assert len(log) == 150 and log["episode"].tolist() == list(range(150))
    assert {"success", "collision", "path_length_m", "steps", "return", "level", "curriculum_level",
            "update", "env_step"} <= set(log.columns)
    assert (log["curriculum_level"] == -1).all()  # uniform sampler has no level


@pytest.mark.parametrize("learner", [PPOConfig(), PPOConfig(schedule="episode", episode_minibatch=64),
                                     SACConfig(learning_starts=256, gradient_steps=1)],
                         ids=["rollout", "episode", "sac"])
def test_a_budget_of_n_episodes_trains_and_records_exactly_n(nav_world, learner):
    alone = isinstance(learner, PPOConfig) and learner.schedule == "episode"
    result = train(_env(nav_world, n=16, one_per_world=alone), learner, config=TrainConfig(total_episodes=37, seed=1))
    assert len(result.log) == 37 and result.log["episode"].tolist() == list(range(37))
    if isinstance(learner, PPOConfig) and learner.schedule == "episode":
        assert result.updates == 37  # one update per trained episode, none past the budget


@pytest.mark.parametrize(("learner", "n_envs", "lagged"), [
    (PPOConfig(schedule="episode", episode_minibatch=64), 1, False),  # Algorithm 1: one env, one policy per episode
    (PPOConfig(schedule="episode", episode_minibatch=64), 8, True),  # 8 rows: a row's episode waits for 7 updates
    (PPOConfig(), 8, False)], ids=["episode-1-env", "episode-8-envs", "rollout"])
def test_the_run_records_its_policy_lag(nav_world, learner, n_envs, lagged):
    env = _env(nav_world, n=n_envs, one_per_world=learner.schedule == "episode")
    result = train(env, learner, config=TrainConfig(total_episodes=24, seed=2))
    lag = result.log["policy_lag"].to_numpy()
    assert np.isfinite(lag).all()
    assert (lag.mean() > 1.0) if lagged else (lag == 0).all()
    health = run_health(result.log)
    assert health["policy_lag"] == pytest.approx(np.average(lag, weights=result.log["steps"]))


def test_non_finite_reward_stops_with_clear_error_and_keeps_last_checkpoint(nav_world, tmp_path):
    env = _env(nav_world)
    step, calls = env.step, [0]

    def bad_step(actions):  # the env's data goes bad after 80 vector steps (update 3 of 32 steps)
        obs, reward, term, trunc, info = step(actions)
        calls[0] += 1
        if calls[0] > 80:
            reward = reward.copy()
            reward[3] = np.nan
        return obs, reward, term, trunc, info

    env.step = bad_step
    with pytest.raises(TrainingDivergedError, match=r"update 3: env 3 returned reward nan.*last good checkpoint"):
        train(env, PPOConfig(), config=TrainConfig(total_episodes=10_000, checkpoint_every=1), out_dir=tmp_path)
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["updates"] == 2
    assert all(torch.isfinite(v).all() for v in state["learner"]["net"].values())


def test_bad_resume_and_config_are_clear_errors(nav_world, tmp_path):
    train(_env(nav_world), PPOConfig(), config=TrainConfig(total_episodes=20), out_dir=tmp_path)
    with pytest.raises(ValueError, match="checkpoint belongs to another run"):
        train(_env(nav_world), PPOConfig(use_lstm=False), config=TrainConfig(total_episodes=20),
              out_dir=tmp_path, resume=True)
    with pytest.raises(ValueError, match="TrainConfig.total_episodes"):
        TrainConfig(total_episodes=0)
    with pytest.raises(TypeError, match="PPOConfig or SACConfig"):
        train(_env(nav_world), object(), config=TrainConfig(total_episodes=20))


# ---------------------------------------------------------------------------------------------
# Learning: held-out tasks of the crop, each driven once, against a random policy on the same tasks.
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def random_success(nav_world) -> float:
    idx = nav_world.tasks.indices(split="eval")
    return float(run_episodes(nav_world, RandomPolicy(0), idx, seed=11)["success"].mean())


@pytest.mark.parametrize(("name", "learner", "curriculum", "episodes", "threshold", "n_envs"), [
    ("curriculum_lstm_ppo", PPOConfig(), True, 2000, 0.35, 64),
    ("ppo", PPOConfig(use_lstm=False), False, 2000, 0.35, 64),
    ("sac", SACConfig(), False, 1500, 0.35, 64),
])
def test_learners_beat_a_random_policy(nav_world, random_success, name, learner, curriculum, episodes, threshold,
                                       n_envs):
    result = train(_env(nav_world, n_envs, curriculum=curriculum), learner,
                   config=TrainConfig(total_episodes=episodes, seed=0))
    idx = nav_world.tasks.indices(split="eval")
    evaluated = run_episodes(nav_world, result.learner.policy(seed=1), idx, seed=11)
    success = float(evaluated["success"].mean())
    print(f"{name}: held-out success {success:.3f} (random {random_success:.3f}), "
          f"train wall {result.wall_s:.1f}s")
    assert random_success < 0.1
    assert success >= threshold


@pytest.mark.slow
def test_algorithm_1_learns_the_small_task_in_one_of_three_seeds(nav_world, random_success):
    """Algorithm 1 exactly (one env per run; the 3 seeds as one episode-synchronous population), 1,500
    episodes. Its outcome on this task is bimodal per seed, measured: seeds 0 / 1 / 2 reach 0.11 / 0.89 /
    0.00 held-out success at 1,500 episodes (at 3,000: seed 0 0.02, seed 2 0.78; the earlier
    single-learner code at one env: 0.79 / 0.83 / 0.00). A member must learn; none lags."""
    members = [Member(_env(nav_world, 1, curriculum=True), TrainConfig(total_episodes=1500, seed=s)) for s in range(3)]
    results = train_population(members, PPOConfig(schedule="episode"))
    idx = nav_world.tasks.indices(split="eval")
    success = [float(run_episodes(nav_world, r.learner.policy(seed=1), idx, seed=11)["success"].mean())
               for r in results]
    assert random_success < 0.1 and max(success) >= 0.35, success
    assert all((r.log["policy_lag"] == 0).all() and len(r.log) == 1500 for r in results)
