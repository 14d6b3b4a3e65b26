"""Run profiles: how much of everything one reproduction does.

Each module keeps the dataclass of its own knobs beside the code it configures
(``EnvConfig`` in :mod:`unav_core.env`, ``PPOConfig`` in :mod:`unav_core.agents.ppo`, ...),
with the paper's values as defaults and a note per field on where the value comes from.
A :class:`Profile` only scales the work: areas, episodes, seeds, simulated time.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

from .maps.cities import CITIES


@dataclass(frozen=True)
class Profile:
    """How much work one reproduction does.

    Parameters
    ----------
    name
        ``smoke`` (CI, minutes: tiny worlds, a few hundred episodes), ``quick`` (README default: the
        paper's 10,000 episodes per run on the 3 cities with data x 3 seeds, a smaller evaluation and
        the breadth that fits two hours on 2 cores) or ``paper`` (the paper's training budget at full
        breadth, the paper-scale evaluation, SUMO recordings and closed-loop study).
    cities
        Cities to attempt; all six by default, those without data become "no data" rows.
    radius_m
        Study radius override in metres; ``None`` keeps the registry's city cores.
    seeds
        Training seeds per configuration.
    train_episodes
        Training episodes per run (paper: 10,000).
    yardstick_every_episodes
        Training episodes between two greedy evaluations on the run's common yardstick
        (``TrainConfig.eval_every_episodes``: convergence and the learning curves of Fig. 3).
    num_envs
        Parallel environments in the batched env during training (PPO's episode schedule: one, as
        Algorithm 1, :func:`~unav_core.study.runs.kinds.envs_per_run`).
    sumo_seconds
        Simulated seconds of SUMO traffic per demand level (recorded after the warm-up). The
        quick profile records half an hour: a 5 km core's peak hour alone takes SUMO 4–7 minutes
        of wall time on a 2-core Intel Xeon (``benchmarks/bench_traffic.py``).
    n_tasks
        Tasks in the navigation-task dataset per city (training and held-out together).
    n_eval_tasks
        Held-out evaluation tasks per city and scenario.
    workers
        Parallel worker processes for the experiment grid (default: one per core).
    budget_city, budget_seeds, budget_episodes, budget_checkpoints
        The training-budget curve (notebook 13): on ``budget_city`` (or the first available city),
        ``budget_seeds`` seeds of one long run of ``budget_episodes`` episodes per method, with
        its held-out success evaluated at each of ``budget_checkpoints`` (episode counts).
    table8_cities
        Cities on which Table 8's ablations (the methods only Table 8 shows) train; ``None``: every
        city with data. The full model and the engineered model train on every city for Tables 5–7.
    generalization_cities
        Cities held out by leave-one-city-out and spatial hold-out runs (``None``: every city with data).
    ladders
        Keys of the mechanism ladders notebook 14 trains (``None``: all of them); the others are
        listed with their size and the profile that trains them.
    ladder_seeds, ladders_on_budget_city, ladder_conditions
        A ladder's scale: its first ``ladder_seeds`` seeds (``None``: every seed), on the budget city
        alone or on every city with data, and the first ``ladder_conditions`` of its conditions
        (``None``: all; the smoke profile runs the reference and the next, to exercise the code).
    min_seeds
        The fewest seeds a ladder's comparison accepts (3; the smoke profile, whose numbers are no
        finding, 1).
    one_switch
        Whether notebook 7 trains the one-switch study (:func:`~unav_core.study.experiments.fidelity.deviation_specs`).
    closed_loop_tasks, closed_loop_window_s, closed_loop_radius_m
        Closed-loop SUMO evaluation (notebook 12): held-out tasks per city and scenario, taken
        from those starting within the first ``closed_loop_window_s`` seconds of the traffic
        series (each SUMO run simulates the whole area from the first start to the last end),
        on the city's world within ``closed_loop_radius_m`` of the centre (``None``: the profile's
        radius). The trained policies (trained on the profile's world) drive there; a smaller
        area keeps SUMO fast (``benchmarks/bench_sumo_eval.py``: Erbil at 1.5 km runs some 600x
        faster than real time, at 3 km about 25x, on a 2-core Intel Xeon). All methods of a city drive in
        the same SUMO runs (:attr:`~unav_core.sumo_eval.ClosedLoopConfig.ego_spacing_s`), so the
        quick profile's 5 tasks per scenario (30 per city and method, enough for a Wilson 95 %
        interval of ±17 points on a success rate of 50 %) cost SUMO time once per city.
    """

    name: str
    cities: tuple[str, ...] = tuple(c.key for c in CITIES)
    radius_m: float | None = None
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    train_episodes: int = 10_000
    yardstick_every_episodes: int = 500
    num_envs: int = 64
    sumo_seconds: float = 3600.0
    n_tasks: int = 10_000
    n_eval_tasks: int = 200
    workers: int = max(1, os.cpu_count() or 1)
    budget_city: str = "baghdad"
    budget_seeds: int = 5
    budget_episodes: int = 30_000
    budget_checkpoints: tuple[int, ...] = (1000, 3000, 10_000, 30_000)
    table8_cities: tuple[str, ...] | None = None
    generalization_cities: tuple[str, ...] | None = None
    ladders: tuple[str, ...] | None = None
    ladder_seeds: int | None = None
    ladders_on_budget_city: bool = False
    ladder_conditions: int | None = None
    min_seeds: int = 3
    one_switch: bool = True
    closed_loop_tasks: int = 2
    closed_loop_window_s: float = 600.0
    closed_loop_radius_m: float | None = 1500.0


PROFILES: dict[str, Profile] = {
    "smoke": Profile("smoke", radius_m=1500.0, seeds=(0,), train_episodes=400, num_envs=32,
                     sumo_seconds=600.0, n_tasks=2000, n_eval_tasks=30, closed_loop_tasks=1,
                     closed_loop_window_s=300.0, closed_loop_radius_m=None, budget_seeds=1,
                     budget_episodes=600, budget_checkpoints=(200, 600), ladder_conditions=2, min_seeds=1),
    # quick: the paper's networks, hyperparameters and training budget (10,000 episodes per run) on the
    # 3 cities with data x 3 seeds, at the breadth that fits 2 hours on 2 cores (register entry
    # `quick_breadth`). Floors kept: Tables 5-7 for every method; the one-switch study on Baghdad; leave-one-
    # city-out and the spatial hold-out with Baghdad held out (about 21 min on 2 workers); closed-loop SUMO
    # (it trains nothing); the budget curve from the main runs' own snapshots (1,000 / 3,000 / 10,000
    # episodes). Moved to the `paper` profile with its estimate on a 2-core AMD EPYC (`unav estimate`, probes
    # of 300 episodes, Algorithm 1's schedule for the as-written model): Table 8's ablations on Baghdad (about
    # 65 min: with them the profile would not fit), the hold-outs of Mosul and Erbil, the mechanism ladders.
    # Every table states its n.
    "quick": Profile("quick", seeds=(0, 1, 2), sumo_seconds=1800.0, n_eval_tasks=100, closed_loop_tasks=5,
                     budget_seeds=3, budget_episodes=10_000, budget_checkpoints=(1000, 3000, 10_000),
                     table8_cities=(), generalization_cities=("baghdad",), ladders=("budget",), ladder_seeds=3,
                     ladders_on_budget_city=True),
    "paper": Profile("paper", n_eval_tasks=500, budget_episodes=100_000,
                     budget_checkpoints=(1000, 3000, 10_000, 30_000, 100_000),
                     closed_loop_tasks=20, closed_loop_window_s=3600.0, closed_loop_radius_m=None),
}


def get_profile(name: str, **overrides) -> Profile:
    """Return the named profile, optionally with fields replaced.

    Raises
    ------
    ValueError
        If ``name`` is not a known profile.
    """
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}: expected one of {', '.join(PROFILES)}")
    return replace(PROFILES[name], **overrides) if overrides else PROFILES[name]
