"""Training throughput per learner, the same under sb3-contrib RecurrentPPO, and A* vs networkx.

Prints end-to-end env-steps/s (rollout + update, as ``train`` runs them) for Curriculum
LSTM-PPO (defaults: 8-step BPTT sequences, 64 per minibatch; and with 32-step sequences, the
minibatch of 2,048 transitions RecurrentPPO gets below), PPO (MLP) and discrete SAC on one
city world; beside each rate the achieved GFLOP/s (matrix-product FLOPs of one rollout and
update, counted by ``torch.utils.flop_counter``), its fraction of a matmul probe measured in
the same run, and the peak RSS of the process. Then the same env and network size under
sb3-contrib's RecurrentPPO (a benchmark-only dependency, 4 epochs of 4 minibatches per 32-step
rollout); two worker processes training side by side against one (aggregate env-steps/s);
population training against solo runs, the measurement ``bench_population.py`` owns, run as that
script runs it (its world and sizes, ``--population-members`` members; ``--no-populations`` skips it); the wall
time of one 10,000-episode LSTM-PPO run (``--full``); and A* queries/s on the compiled arrays against
networkx ``astar_path`` with identical costs and heuristic.

Targets: Curriculum LSTM-PPO >= 25k env-steps/s on one core, >= 3.5x RecurrentPPO,
PPO (MLP) >= 60k, discrete SAC >= 20k, two workers >= 1.8x one, populations >= 1.4x solo
runs at the engineered minibatch and >= 1.7x at 64-transition minibatches. The machine is shared:
compare the ratios measured within one run (the load average is recorded). All figures go
to ``benchmarks/results/bench_train.json`` (with the machine record of ``machine.py``: commit, date,
CPU model, cores, load, torch).

Usage::

    .venv/bin/python benchmarks/bench_train.py [--city erbil] [--radius-m 1500] [--num-envs 256] [--full]
        [--no-workers] [--no-populations] [--population-members 5]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import resource
import time
from pathlib import Path

import numpy as np
import torch
from bench_population import population_figures
from machine import REPO, describe, machine, results_path, write_results
from torch.utils.flop_counter import FlopCounterMode

from unav_core.agents.astar import GraphSearch
from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.agents.train import TrainConfig, make_learner, train
from unav_core.env import NavVectorEnv
from unav_core.maps.graph import load_city_graph
from unav_core.tasks.curriculum import CurriculumSampler, UniformSampler
from unav_core.world_building import load_world


def _env(world, n, *, curriculum):
    idx = world.tasks.indices(split="train")
    sampler = CurriculumSampler(world.tasks, idx) if curriculum else UniformSampler(idx)
    return NavVectorEnv(n, world=world, sampler=sampler)


RESULTS = results_path("bench_train")
LEARNERS = (("Curriculum LSTM-PPO", PPOConfig(), True), ("LSTM-PPO, 32-step seq", PPOConfig(bptt_steps=32), True),
            ("PPO (MLP)", PPOConfig(use_lstm=False), False), ("discrete SAC", SACConfig(), False))


def seconds_per_call(fn, *args, repeats: int) -> float:
    """Mean wall time of ``fn(*args)`` over ``repeats`` calls, after one warm-up call."""
    fn(*args)
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn(*args)
    return (time.perf_counter() - t0) / repeats


def matmul_probe_gflops(repeats: int = 30) -> float:
    """Best fp32 GFLOP/s of one thread on matrix products of the learners' sizes (512–4,096 rows)."""
    shapes = ((512, 256, 512), (4096, 128, 512), (4096, 256, 256))
    return max(2 * rows * k * n / seconds_per_call(torch.mm, torch.randn(rows, k), torch.randn(k, n),
                                                   repeats=repeats) / 1e9 for rows, k, n in shapes)


def elementwise_probe_gelems(repeats: int = 200) -> dict[str, float]:
    """G elements/s of one thread for the elementwise ops the learners are full of, on LSTM-gate-sized
    tensors: ``tanh``, ``sigmoid`` and a product of two tensors, at one step's (64 x 512) and one minibatch's
    (512 x 512) size. With the matmul probe this is the two-line roofline of this machine."""
    out = {}
    for rows in (64, 512):
        a, b = torch.randn(rows, 512), torch.randn(rows, 512)
        ops = (("tanh", torch.tanh, (a,)), ("sigmoid", torch.sigmoid, (a,)), ("mul", torch.mul, (a, b)))
        for name, fn, args in ops:
            out[f"{name}_{rows}x512"] = rows * 512 / seconds_per_call(fn, *args, repeats=repeats) / 1e9
    return out


PHASES = {  # phase of one rollout + update -> the (file, function) pairs whose cumulative time it is
    "rollout inference": (("agents/nets.py", "step"), ("agents/nets.py", "sample_actions")),
    "env step": (("env/gym_api.py", "step"),),
    "GAE": (("agents/ppo/loss.py", "gae"),),
    "replay forward": (("agents/nets.py", "replay"),),
    "loss terms": (("agents/ppo/loss.py", "ppo_loss"), ("agents/nets.py", "masked_entropy")),
    "backward": (("torch/_tensor.py", "backward"),),
    "clip + Adam": (("agents/optim.py", "optimizer_step"),),  # less its backward, below
}


def phase_breakdown(world, n_envs: int, updates: int = 8) -> dict[str, float]:
    """Milliseconds per rollout + update of Curriculum LSTM-PPO by phase (cProfile cumulative times,
    so each phase carries cProfile's own overhead; "other" is the rest: buffer writes, minibatch
    gathers, Python)."""
    import cProfile
    import pstats

    env = _env(world, n_envs, curriculum=True)
    learner = make_learner(PPOConfig(), env, seed=0)
    learner.start(env.reset(seed=0)[0])
    learner.collect(env)
    learner.update()
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    for _ in range(updates):
        learner.collect(env)
        learner.update()
    prof.disable()
    total = (time.perf_counter() - t0) / updates * 1e3
    stats = pstats.Stats(prof).stats  # (file, line, function) -> (calls, primitive calls, tottime, cumtime, callers)

    def cumulative(pairs) -> float:
        return sum(v[3] for (file, _, fn), v in stats.items() for suffix, name in pairs
                   if fn == name and file.endswith(suffix)) / updates * 1e3

    out = {phase: cumulative(pairs) for phase, pairs in PHASES.items()}
    out["clip + Adam"] -= out["backward"]
    out["other"] = total - sum(out.values())
    out["total (under cProfile)"] = total
    return out


def flops_per_env_step(world, n_envs: int, cfg, curriculum: bool) -> float:
    """Matrix-product FLOPs (forward and backward) of one rollout + update, per env step.

    SAC is counted once its replay buffer holds ``learning_starts`` transitions (its updates
    do gradient steps from then on).
    """
    env = _env(world, n_envs, curriculum=curriculum)
    learner = make_learner(cfg, env, seed=0)
    learner.start(env.reset(seed=0)[0])
    for _ in range(1 + math.ceil(getattr(cfg, "learning_starts", 0) / (cfg.rollout_steps * n_envs))):
        learner.collect(env)
    counter = FlopCounterMode(display=False)
    with counter:
        learner.collect(env)
        learner.update()
    return counter.get_total_flops() / (cfg.rollout_steps * n_envs)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def bench_learners(world, n_envs: int, episodes: int, probe: float) -> dict[str, dict[str, float]]:
    """End-to-end env-steps/s of each learner over ``episodes`` training episodes, with GFLOP/s."""
    out = {}
    for name, cfg, curriculum in LEARNERS:
        r = train(_env(world, n_envs, curriculum=curriculum), cfg, config=TrainConfig(total_episodes=episodes))
        rate = r.env_steps / r.wall_s
        gflops = rate * flops_per_env_step(world, n_envs, cfg, curriculum) / 1e9
        out[name] = {"env_steps_per_s": rate, "gflops": gflops, "probe_fraction": gflops / probe,
                     "env_steps": r.env_steps, "episodes": r.episodes, "wall_s": r.wall_s,
                     "peak_rss_mb": peak_rss_mb(), "load_average_1min_after": os.getloadavg()[0]}
        print(f"{name:22s} {rate:9.0f} env-steps/s  {gflops:5.1f} GFLOP/s = {gflops / probe:4.0%} of the probe  "
              f"peak RSS {peak_rss_mb():5.0f} MB  ({r.env_steps} steps, {r.episodes} episodes, {r.wall_s:.1f} s, "
              f"last-500 success {r.log['success'].tail(500).mean():.2f}, load {os.getloadavg()[0]:.1f})", flush=True)
    return out


_WORLD = None  # the parent's world, inherited by forked workers


def _worker_rate(args: tuple[int, int]) -> float:
    n_envs, episodes = args
    torch.set_num_threads(1)
    r = train(_env(_WORLD, n_envs, curriculum=True), PPOConfig(), config=TrainConfig(total_episodes=episodes))
    return r.env_steps / r.wall_s


def bench_two_workers(world, n_envs: int, episodes: int) -> dict[str, float]:
    """Curriculum LSTM-PPO in one worker process, then in two side by side (aggregate env-steps/s)."""
    global _WORLD
    _WORLD = world
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        one = pool.map(_worker_rate, [(n_envs, episodes)])[0]
    with ctx.Pool(2) as pool:
        two = sum(pool.map(_worker_rate, [(n_envs, episodes)] * 2))
    print(f"workers: one {one:.0f} env-steps/s, two side by side {two:.0f} in aggregate = {two / one:.2f}x",
          flush=True)
    return {"one_worker": one, "two_workers_aggregate": two, "ratio": two / one}


def bench_recurrent_ppo(world, n_envs: int, steps: int) -> float | None:
    """env-steps/s of sb3-contrib RecurrentPPO on the same env, LSTM-128, T = 32, 4 epochs."""
    try:
        from sb3_contrib import RecurrentPPO
        from stable_baselines3.common.logger import Logger

        from unav_core.env.sb3 import SB3VecEnv
    except ImportError as err:
        print(f"RecurrentPPO: not measured ({err}); install sb3-contrib and stable-baselines3 from environment.lock")
        return None
    vec = SB3VecEnv(_env(world, n_envs, curriculum=False))
    model = RecurrentPPO("MultiInputLstmPolicy", vec, n_steps=32, batch_size=64 * 32, n_epochs=4,
                         learning_rate=3e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.01,
                         policy_kwargs=dict(lstm_hidden_size=128, n_lstm_layers=1, shared_lstm=True,
                                            enable_critic_lstm=False, net_arch=[]),
                         seed=0, device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3-<date> log folder in the system temp
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    rate = model.num_timesteps / (time.perf_counter() - t0)
    print(f"{'sb3 RecurrentPPO':22s} {rate:9.0f} env-steps/s  GFLOP/s not counted (torch's FLOP counter sees "
          f"none in nn.LSTM's oneDNN kernel)  peak RSS {peak_rss_mb():5.0f} MB  ({model.num_timesteps} steps)",
          flush=True)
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


def _portable(value: object) -> str:
    """An argument as recorded in the results: paths inside the repository relative to it."""
    if isinstance(value, Path) and value.resolve().is_relative_to(REPO):
        return str(value.resolve().relative_to(REPO))
    return str(value)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--city", default="erbil")
    ap.add_argument("--radius-m", type=float, default=1500.0)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--episodes", type=int, default=3000, help="training episodes per learner measurement")
    ap.add_argument("--sb3-steps", type=int, default=16384)
    ap.add_argument("--queries", type=int, default=300)
    ap.add_argument("--no-workers", action="store_true", help="skip the two-worker measurement")
    ap.add_argument("--no-populations", action="store_true", help="skip the population measurements")
    ap.add_argument("--population-members", type=int, default=5, help="members of each population measured")
    ap.add_argument("--full", action="store_true", help="also time one 10,000-episode LSTM-PPO run")
    ap.add_argument("--out", type=Path, default=RESULTS, help="JSON file for the figures")
    args = ap.parse_args()
    torch.set_num_threads(1)
    world = load_world(args.city, radius_m=args.radius_m, profile=args.profile)
    info = machine()
    print(f"world: {args.city} r={args.radius_m:.0f} m, {world.graph.n_nodes} nodes, {len(world.tasks)} tasks; "
          f"N = {args.num_envs} envs, 1 torch thread; {describe(info)} at the start", flush=True)
    probe = matmul_probe_gflops()
    elementwise = elementwise_probe_gelems()
    print(f"matmul probe: {probe:.1f} GFLOP/s (fp32, 1 thread); elementwise probe (G elements/s): "
          + ", ".join(f"{k} {v:.2f}" for k, v in elementwise.items()), flush=True)
    breakdown = phase_breakdown(world, args.num_envs)
    print("Curriculum LSTM-PPO, ms per rollout + update: "
          + ", ".join(f"{k} {v:.0f}" for k, v in breakdown.items()), flush=True)
    results = {"machine": info, "args": {k: _portable(v) for k, v in vars(args).items()}, "matmul_probe_gflops": probe,
               "elementwise_probe_gelems": elementwise, "phase_breakdown_ms": breakdown,
               "learners": bench_learners(world, args.num_envs, args.episodes, probe)}
    rates = {name: r["env_steps_per_s"] for name, r in results["learners"].items()}
    sb3 = bench_recurrent_ppo(world, args.num_envs, args.sb3_steps)
    if sb3:
        results["sb3_recurrent_ppo"] = {"env_steps_per_s": sb3,
                                        "ratio_defaults": rates["Curriculum LSTM-PPO"] / sb3,
                                        "ratio_same_minibatch": rates["LSTM-PPO, 32-step seq"] / sb3}
        print(f"LSTM-PPO / RecurrentPPO: {rates['Curriculum LSTM-PPO'] / sb3:.1f}x (defaults), "
              f"{rates['LSTM-PPO, 32-step seq'] / sb3:.1f}x (same minibatch size)")
    if not args.no_workers:
        results["workers"] = bench_two_workers(world, args.num_envs, args.episodes)
    if not args.no_populations:
        results["populations"] = population_figures(members=args.population_members)
    ours, theirs = bench_astar(args.city, args.queries)
    results["astar"] = {"queries_per_s": ours, "networkx_queries_per_s": theirs}
    if args.full:
        r = train(_env(world, args.num_envs, curriculum=True), PPOConfig(), config=TrainConfig(total_episodes=10_000))
        results["full_run"] = {"wall_s": r.wall_s, "env_steps": r.env_steps}
        print(f"one 10,000-episode Curriculum LSTM-PPO run: {r.wall_s:.1f} s ({r.env_steps} env steps, "
              f"{r.env_steps / r.wall_s:.0f}/s, final curriculum level {r.log['curriculum_level'].iloc[-1]})")
    results["peak_rss_mb"] = peak_rss_mb()
    results["load_average_1min_end"] = os.getloadavg()[0]
    write_results(args.out, results)
    print(f"peak RSS {results['peak_rss_mb']:.0f} MB; load average {results['load_average_1min_end']:.1f} at the end; "
          f"figures in {args.out}")


if __name__ == "__main__":
    main()
