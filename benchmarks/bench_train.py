"""Training throughput per learner, the same under sb3-contrib RecurrentPPO, and A* vs networkx.

Prints end-to-end env-steps/s (rollout + update, as ``train`` runs them) for Curriculum
LSTM-PPO (defaults: 8-step BPTT sequences, 64 per minibatch; and with 32-step sequences, the
minibatch of 2,048 transitions RecurrentPPO gets below), PPO (MLP) and discrete SAC on one
city world; the same env and network size under sb3-contrib's RecurrentPPO (a
benchmark-only dependency, 4 epochs of 4 minibatches per 32-step rollout); the wall time of one
10,000-episode LSTM-PPO run (``--full``); and A* queries/s on the compiled arrays against
networkx ``astar_path`` with identical costs and heuristic on the city's full graph.

Targets (issue 5): LSTM-PPO >= 15k env-steps/s (aim 30k), >= 10x RecurrentPPO, A* >= 5x
networkx, a 10,000-episode run <= 3 minutes. The machine is shared: compare the ratios
measured within one run.

Usage::

    .venv/bin/python benchmarks/bench_train.py [--city erbil] [--radius-m 1500] [--num-envs 256] [--full]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from unav_core.agents.astar import GraphSearch
from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.agents.train import TrainConfig, train
from unav_core.env import NavVectorEnv, load_world
from unav_core.maps.graph import load_city_graph
from unav_core.tasks.curriculum import CurriculumSampler, UniformSampler


def _env(world, n, *, curriculum):
    idx = world.tasks.indices(split="train")
    sampler = CurriculumSampler(world.tasks, idx) if curriculum else UniformSampler(idx)
    return NavVectorEnv(n, world=world, sampler=sampler)


def bench_learners(world, n_envs: int, episodes: int) -> dict[str, float]:
    """End-to-end env-steps/s of each learner over ``episodes`` training episodes."""
    rates = {}
    for name, cfg, curriculum in (("Curriculum LSTM-PPO", PPOConfig(), True),
                                  ("LSTM-PPO, 32-step seq", PPOConfig(bptt_steps=32), True),
                                  ("PPO (MLP)", PPOConfig(use_lstm=False), False),
                                  ("discrete SAC", SACConfig(), False)):
        r = train(_env(world, n_envs, curriculum=curriculum), cfg, config=TrainConfig(total_episodes=episodes))
        rates[name] = r.env_steps / r.wall_s
        print(f"{name:22s} {rates[name]:9.0f} env-steps/s  ({r.env_steps} steps, {r.episodes} episodes, "
              f"{r.wall_s:.1f} s, last-500 success {r.log['success'].tail(500).mean():.2f})", flush=True)
    return rates


def _sb3_vec_env(env: NavVectorEnv, seed: int = 0):
    """The batched env behind stable-baselines3's ``VecEnv`` interface (SB3 has no action masks:
    a masked action is replaced by wait, which is always valid)."""
    from stable_baselines3.common.vec_env import VecEnv

    class Adapter(VecEnv):
        def __init__(self):
            super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

        def reset(self):
            obs, info = env.reset(seed=seed)
            self.mask = info["action_mask"]
            return obs

        def step_async(self, actions):
            self.actions = np.asarray(actions, dtype=np.int64)

        def step_wait(self):
            a = self.actions
            a = np.where(self.mask[np.arange(len(a)), a], a, self.mask.shape[1] - 1)
            obs, reward, term, trunc, info = env.step(a)
            self.mask = info["action_mask"]
            done = term | trunc
            infos = [{} for _ in range(len(a))]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = {k: v[i] for k, v in info["final_obs"].items()}
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            return obs, reward, done, infos

        def close(self):
            pass

        def get_attr(self, name, indices=None):
            return [getattr(env, name)] * self.num_envs

        def set_attr(self, name, value, indices=None):
            setattr(env, name, value)

        def env_method(self, name, *args, indices=None, **kwargs):
            return [getattr(env, name)(*args, **kwargs)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    return Adapter()


def bench_recurrent_ppo(world, n_envs: int, steps: int) -> float | None:
    """env-steps/s of sb3-contrib RecurrentPPO on the same env, LSTM-128, T = 32, 4 epochs."""
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError as err:
        print(f"RecurrentPPO: not measured ({err}); install sb3-contrib and stable-baselines3 from environment.lock")
        return None
    vec = _sb3_vec_env(_env(world, n_envs, curriculum=False))
    model = RecurrentPPO("MultiInputLstmPolicy", vec, n_steps=32, batch_size=64 * 32, n_epochs=4,
                         learning_rate=3e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.01,
                         policy_kwargs=dict(lstm_hidden_size=128, n_lstm_layers=1, shared_lstm=True,
                                            enable_critic_lstm=False, net_arch=[]),
                         seed=0, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    rate = model.num_timesteps / (time.perf_counter() - t0)
    print(f"{'sb3 RecurrentPPO':22s} {rate:9.0f} env-steps/s  ({model.num_timesteps} steps)", flush=True)
    return rate


def bench_astar(city: str, n_queries: int) -> tuple[float, float]:
    """A* queries/s on the compiled arrays and with networkx, same free-flow costs and heuristic."""
    import networkx as nx

    graph, _ = load_city_graph(city)
    cost = graph.free_flow_time()
    search = GraphSearch(graph)
    scale = search.heuristic_scale(cost)
    G = graph.to_networkx(cost)
    x, y = graph.x, graph.y
    queries = np.random.default_rng(0).integers(0, graph.n_nodes, size=(n_queries, 2)).tolist()

    def h(a, b):
        return scale * math.hypot(x[a] - x[b], y[a] - y[b])

    search.shortest_path(0, 1, cost, scale=scale)  # compile once
    t0 = time.perf_counter()
    ours = [search.shortest_path(s, t, cost, scale=scale)[0] for s, t in queries]
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    theirs = [nx.path_weight(G, nx.astar_path(G, s, t, heuristic=h, weight="weight"), "weight") for s, t in queries]
    t_nx = time.perf_counter() - t0
    assert np.allclose(ours, theirs, rtol=1e-12), "A* and networkx disagree on a path cost"
    print(f"A* ({city}, {graph.n_nodes} nodes): {n_queries / t_ours:.0f} queries/s; networkx astar_path "
          f"{n_queries / t_nx:.0f} queries/s; ratio {t_nx / t_ours:.1f}x (costs identical)", flush=True)
    return n_queries / t_ours, n_queries / t_nx


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--city", default="erbil")
    ap.add_argument("--radius-m", type=float, default=1500.0)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--episodes", type=int, default=3000, help="training episodes per learner measurement")
    ap.add_argument("--sb3-steps", type=int, default=16384)
    ap.add_argument("--queries", type=int, default=300)
    ap.add_argument("--full", action="store_true", help="also time one 10,000-episode LSTM-PPO run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    world = load_world(args.city, radius_m=args.radius_m, profile=args.profile)
    print(f"world: {args.city} r={args.radius_m:.0f} m, {world.graph.n_nodes} nodes, {len(world.tasks)} tasks; "
          f"N = {args.num_envs} envs, 1 torch thread", flush=True)
    rates = bench_learners(world, args.num_envs, args.episodes)
    sb3 = bench_recurrent_ppo(world, args.num_envs, args.sb3_steps)
    if sb3:
        print(f"LSTM-PPO / RecurrentPPO: {rates['Curriculum LSTM-PPO'] / sb3:.1f}x (defaults), "
              f"{rates['LSTM-PPO, 32-step seq'] / sb3:.1f}x (same minibatch size)")
    bench_astar(args.city, args.queries)
    if args.full:
        r = train(_env(world, args.num_envs, curriculum=True), PPOConfig(), config=TrainConfig(total_episodes=10_000))
        print(f"one 10,000-episode Curriculum LSTM-PPO run: {r.wall_s:.1f} s ({r.env_steps} env steps, "
              f"{r.env_steps / r.wall_s:.0f}/s, final curriculum level {r.log['curriculum_level'].iloc[-1]})")


if __name__ == "__main__":
    main()
