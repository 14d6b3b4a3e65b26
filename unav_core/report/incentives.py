"""What each shaping form pays for each outcome before any training: the incentive table (issue 34).

For every curriculum level of a world's task set, the mean episode return of three scripted
outcomes under each reward configuration (literal Eq. 5 ``"paper"``, potential-based, shaping off)
at given training progress of the sparse-to-dense schedule:

``success``    follow the shortest route (the task set's ``next_edge`` tree) to the goal;
``collision``  follow it and collide on entering its ``k``-th road (that road holds an obstacle
               whose collision probability is 1; tasks with fewer than ``k`` roads are left out);
``timeout``    wait at the start until the step limit truncates the episode.

Every return is the env's own (:class:`~unav_core.env.NavVectorEnv` summing
:meth:`~unav_core.env.RewardConfig.reward` over the steps it drives, ``info["episode"]["return"]``):
nothing of Eq. 5–6 is recomputed here. To make each outcome deterministic the episodes run on the
world's graph, tasks and traffic without its events (no obstacles or closures but the scripted
collision's, no route closures placed by the env); traffic only sets a step's seconds, which the
reward charges only with ``time_cost_per_s``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..env import EnvConfig, NavVectorEnv, NavWorld, RewardConfig  # noqa: E402
from ..maps.routes import route_edges  # noqa: E402
from ..tasks.curriculum import FixedSampler  # noqa: E402
from ..tasks.scenario_types import SCENARIOS  # noqa: E402
from ..traffic.events import OBSTACLE_TYPES, EventTimeline  # noqa: E402

OUTCOMES = ("success", "collision", "timeout")
"""The scripted outcomes, in table order."""

TABLE_COLUMNS = ("level", "shaping", "progress", "outcome", "step", "mean_return", "mean_steps", "n_tasks")
"""Columns of :func:`incentive_table`."""

COLLISION_OBSTACLE = 1
"""Obstacle type code (:data:`~unav_core.traffic.events.OBSTACLE_TYPES`) of the scripted collision."""

Policy = Callable[[NavVectorEnv, np.ndarray], np.ndarray]
"""A scripted policy: the env and the task of each of its envs → one action per env."""


def shaping_forms(reward: RewardConfig) -> dict[str, RewardConfig]:
    """The three shaping forms of issue 34 on ``reward``'s other terms and schedule.

    Parameters
    ----------
    reward
        The base reward configuration.

    Returns
    -------
    dict
        ``"paper"`` (literal Eq. 5, ``shaping_mode="paper"``), ``"potential"`` (``shaping_mode=
        "potential"``) and ``"none"`` (``shaping_tau=0``, the no-shaping ablation).
    """
    return {"paper": replace(reward, shaping_mode="paper"), "potential": replace(reward, shaping_mode="potential"),
            "none": replace(reward, shaping_tau=0.0)}


def scripted_world(world: NavWorld, obstacle_edges: np.ndarray | Sequence[int] = ()) -> NavWorld:
    """``world``'s graph, tasks and traffic without its events; an obstacle that always collides on
    ``obstacle_edges`` in every interval.

    Parameters
    ----------
    world
        The world whose tasks are scripted.
    obstacle_edges
        Edge ids holding the scripted obstacle (collision probability 1).

    Returns
    -------
    NavWorld
        A new world (its own lookup-table cache).
    """
    used = np.unique(world.tasks.scenario).tolist()
    traffic = {SCENARIOS[c].traffic_level: world.traffic[world.scenario_traffic[c]] for c in used}
    T, m = world.n_intervals, world.graph.n_edges
    obstacle = np.zeros((1, T, m), np.int8)
    obstacle[:, :, np.asarray(obstacle_edges, dtype=np.int64)] = COLLISION_OBSTACLE
    prob = np.zeros(len(OBSTACLE_TYPES))
    prob[COLLISION_OBSTACLE] = 1.0
    events = EventTimeline(world.interval_s, obstacle, np.zeros((1, T, m), bool), prob)
    return NavWorld(world.graph, world.tasks, traffic=traffic, events=events)


def collision_batches(routes: np.ndarray, k: int) -> list[np.ndarray]:
    """Rows of ``routes`` with a ``k``-th road, in groups whose obstacles do not stop one another early.

    Within a group no row's ``k``-th road is one of another row's first ``k − 1`` roads, so with an
    obstacle on every row's ``k``-th road each row drives ``k − 1`` roads and collides on the ``k``-th.

    Parameters
    ----------
    routes
        ``(n, H)`` shortest-route edges per task, padded with −1 (:func:`~unav_core.maps.routes.route_edges`).
    k
        The collision step (1-based).

    Returns
    -------
    list of numpy.ndarray
        Row indices of ``routes``, one array per group (greedy, in row order).
    """
    if routes.shape[1] < k:
        return []
    groups: list[tuple[list[int], set[int], set[int]]] = []  # rows, their earlier roads, their k-th roads
    for row in np.flatnonzero(routes[:, k - 1] >= 0):
        hit, before = int(routes[row, k - 1]), set(routes[row, :k - 1].tolist())
        for rows, earlier, obstacles in groups:
            if hit not in earlier and not before & obstacles:
                rows.append(int(row))
                earlier |= before
                obstacles.add(hit)
                break
        else:
            groups.append(([int(row)], before, {hit}))
    return [np.array(rows, dtype=np.int64) for rows, _, _ in groups]


def route_policy(env: NavVectorEnv, tasks: np.ndarray) -> np.ndarray:
    """The slot of the next road on each env's shortest route (the task set's ``next_edge`` tree)."""
    node = env.planner_state()["node"]
    edge = env.tasks.next_edge[env.tasks.goal_index[tasks], node]
    return (edge - env.graph.indptr[node]).astype(np.int64)


def wait_policy(env: NavVectorEnv, tasks: np.ndarray) -> np.ndarray:
    """The wait action in every env."""
    return np.full(len(tasks), env.single_action_space.n - 1, dtype=np.int64)


def drive(world: NavWorld, tasks: np.ndarray, policy: Policy, *, config: EnvConfig, reward: RewardConfig,
          progress: float) -> pd.DataFrame:
    """One episode of each task in ``tasks``, driven together by ``policy``, with the env's reward.

    Parameters
    ----------
    world
        The world to drive in.
    tasks
        Task indices, one env each.
    policy
        The scripted policy (:data:`Policy`).
    config, reward
        The env's :class:`~unav_core.env.EnvConfig` and :class:`~unav_core.env.RewardConfig`.
    progress
        Training progress in ``[0, 1]`` of the shaping schedule (:meth:`NavVectorEnv.set_progress`).

    Returns
    -------
    pandas.DataFrame
        One row per task: ``task``, ``return``, ``steps``, ``success``, ``collision``, ``truncated``
        of its first episode.
    """
    tasks = np.asarray(tasks, dtype=np.int64)
    env = NavVectorEnv(len(tasks), world=world, sampler=FixedSampler(tasks), config=config, reward=reward)
    env.set_progress(progress)
    env.reset(seed=0, options={"tasks": tasks})
    keys = ("return", "steps", "success", "collision", "truncated")
    out = {k: np.zeros(len(tasks), dtype=float) for k in keys}
    finished = np.zeros(len(tasks), dtype=bool)
    wait = wait_policy(env, tasks)
    while not finished.all():
        _, _, _, _, info = env.step(np.where(finished, wait, policy(env, tasks)))
        if "episode" in info:
            new = info["episode"]["done"] & ~finished
            for k in keys:
                out[k][new] = info["episode"][k][new]
            finished |= new
    return pd.DataFrame({"task": tasks, **out})


def _realised(episodes: pd.DataFrame, outcome: str, step: int | None) -> None:
    """Raise unless every scripted episode ended as scripted (a scripted world that is not deterministic)."""
    ok = {"success": episodes["success"] > 0, "timeout": episodes["truncated"] > 0,
          "collision": (episodes["collision"] > 0) & (episodes["steps"] == step)}[outcome]
    if not ok.all():
        raise RuntimeError(f"{int((~ok).sum())} of {len(ok)} scripted {outcome} episodes ended otherwise "
                           f"(tasks {episodes['task'][~ok].tolist()[:5]})")


def outcome_episodes(world: NavWorld, tasks: np.ndarray, reward: RewardConfig, *, progress: float,
                     collision_steps: Sequence[int], config: EnvConfig) -> pd.DataFrame:
    """Every scripted outcome of each task under one reward configuration and training progress.

    Parameters
    ----------
    world
        The world whose tasks are driven (its events are left out, :func:`scripted_world`).
    tasks
        Task indices.
    reward
        The reward configuration.
    progress
        Training progress of the shaping schedule.
    collision_steps
        The steps ``k`` at which a collision is scripted.
    config
        The env's configuration (its step limit counts; its route closures are switched off).

    Returns
    -------
    pandas.DataFrame
        One row per (task, outcome, step): the columns of :func:`drive` and ``outcome``, ``step``
        (the collision's step; missing for the other outcomes).
    """
    config = replace(config, route_closure_at=())
    tasks = np.asarray(tasks, dtype=np.int64)
    free = scripted_world(world)
    runs = [("success", None, free, tasks, route_policy), ("timeout", None, free, tasks, wait_policy)]
    routes = route_edges(world.graph, world.tasks.pool, world.tasks.start[tasks], world.tasks.goal_index[tasks])
    for k in collision_steps:
        for rows in collision_batches(routes, int(k)):
            runs.append(("collision", int(k), scripted_world(world, routes[rows, int(k) - 1]), tasks[rows],
                         route_policy))
    parts = []
    for outcome, step, where, which, policy in runs:
        episodes = drive(where, which, policy, config=config, reward=reward, progress=progress)
        _realised(episodes, outcome, step)
        parts.append(episodes.assign(outcome=outcome, step=pd.array([step] * len(episodes), dtype="Int64")))
    return pd.concat(parts, ignore_index=True)


def incentive_table(world: NavWorld, reward_configs: Mapping[str, RewardConfig], *,
                    levels: Sequence[int] | None = None, progress: Sequence[float] = (0.0, 1.0),
                    collision_steps: Sequence[int] = (1, 2, 5, 10), split: str | None = "train",
                    config: EnvConfig | None = None) -> pd.DataFrame:
    """Mean episode return of each scripted outcome per curriculum level, shaping form and progress.

    Parameters
    ----------
    world
        The world (its real task set; no training).
    reward_configs
        Shaping form name → reward configuration (e.g. :func:`shaping_forms`).
    levels
        Curriculum levels (0-based) to report (default: every level of the task set).
    progress
        Training progress values of the sparse-to-dense schedule (default: its start and end).
    collision_steps
        Steps ``k`` of the scripted collisions.
    split
        Task split the tasks come from (``"train"``: the curriculum's tasks; ``None``: all).
    config
        The env's configuration (default :class:`~unav_core.env.EnvConfig`); only its step limit
        enters the returns.

    Returns
    -------
    pandas.DataFrame
        :data:`TABLE_COLUMNS`: ``level``, ``shaping``, ``progress``, ``outcome``, ``step`` (the
        collision's step, else missing), ``mean_return``, ``mean_steps`` and ``n_tasks`` (tasks
        averaged; a collision at step ``k`` counts the tasks with at least ``k`` roads).
    """
    ts = world.tasks
    levels = range(ts.n_levels) if levels is None else levels
    tasks = ts.indices(split=split)
    tasks = tasks[np.isin(ts.level[tasks], np.asarray(levels))]
    parts = [outcome_episodes(world, tasks, reward, progress=float(p), collision_steps=collision_steps,
                              config=config or EnvConfig()).assign(shaping=name, progress=float(p))
             for name, reward in reward_configs.items() for p in progress]
    episodes = pd.concat(parts, ignore_index=True)
    episodes["level"] = ts.level[episodes["task"].to_numpy()].astype(int)
    keys = ["level", "shaping", "progress", "outcome", "step"]
    table = (episodes.groupby(keys, dropna=False, sort=False)
             .agg(mean_return=("return", "mean"), mean_steps=("steps", "mean"), n_tasks=("task", "size"))
             .reset_index())
    rank = {"shaping": {name: i for i, name in enumerate(reward_configs)}, "outcome": dict(zip(OUTCOMES, range(3)))}
    table = table.sort_values(["progress", "shaping", "level", "outcome", "step"], kind="stable",
                              key=lambda col: col.map(rank[col.name]) if col.name in rank else col)
    return table.reset_index(drop=True)[list(TABLE_COLUMNS)]


def outcome_label(outcome: str, step) -> str:
    """``"success"``, ``"collision at step k"`` or ``"timeout"``."""
    return f"collision at step {int(step)}" if outcome == "collision" else outcome


def preferred_outcomes(table: pd.DataFrame) -> pd.DataFrame:
    """The outcome with the highest mean return per (progress, shaping, level) of :func:`incentive_table`.

    Returns
    -------
    pandas.DataFrame
        ``progress``, ``shaping``, ``level``, ``preferred`` (:func:`outcome_label`), ``mean_return``.
    """
    best = table.loc[table.groupby(["progress", "shaping", "level"], sort=False)["mean_return"].idxmax()]
    return pd.DataFrame({"progress": best["progress"].to_numpy(), "shaping": best["shaping"].to_numpy(),
                         "level": best["level"].to_numpy(),
                         "preferred": [outcome_label(o, s) for o, s in zip(best["outcome"], best["step"])],
                         "mean_return": best["mean_return"].to_numpy()})


def _level_runs(levels: Sequence[int]) -> str:
    """``"1–3"``, ``"0"`` or ``"0, 2"`` for sorted levels."""
    runs: list[list[int]] = []
    for lv in levels:
        if runs and lv == runs[-1][-1] + 1:
            runs[-1].append(lv)
        else:
            runs.append([lv])
    return ", ".join(f"{r[0]}–{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)


def _preference(grp: pd.DataFrame, levels: list[int]) -> str:
    """``"success at every level"`` or e.g. ``"success at level 0, collision at step 1 at levels 1–4"``."""
    if grp["preferred"].nunique() == 1 and sorted(grp["level"].tolist()) == levels:
        return f"{grp['preferred'].iloc[0]} at every level"
    return ", ".join(f"{label} at level{'s' if len(g) > 1 else ''} {_level_runs(sorted(g['level'].tolist()))}"
                     for label, g in grp.groupby("preferred", sort=False))


def _joined(names: Sequence[str]) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def incentive_sentence(table: pd.DataFrame) -> str:
    """One sentence: which outcome a return-maximising agent prefers at each level under each shaping
    form and training progress of :func:`incentive_table` (forms with the same preferences together)."""
    pref = preferred_outcomes(table)
    levels = sorted(set(pref["level"].tolist()))
    clauses = []
    for p, at_p in pref.groupby("progress", sort=False):
        forms: dict[str, list[str]] = {}
        for shaping, grp in at_p.groupby("shaping", sort=False):
            forms.setdefault(_preference(grp, levels), []).append(str(shaping))
        clauses.append(f"at training progress {p:g}, " + "; ".join(f"{pattern} under {_joined(names)} shaping"
                                                                  for pattern, names in forms.items()))
    return "Before any training, a return-maximising agent prefers, " + "; ".join(clauses) + "."


def incentive_figure(table: pd.DataFrame) -> plt.Figure:
    """Mean return of each outcome by curriculum level, one panel per (training progress, shaping form)."""
    progress, shapings = list(dict.fromkeys(table["progress"])), list(dict.fromkeys(table["shaping"]))
    fig, axes = plt.subplots(len(progress), len(shapings), figsize=(4.0 * len(shapings), 3.2 * len(progress)),
                             squeeze=False, sharex=True)
    for i, p in enumerate(progress):
        for j, shaping in enumerate(shapings):
            ax = axes[i, j]
            cell = table[(table["progress"] == p) & (table["shaping"] == shaping)]
            for (outcome, step), line in cell.groupby(["outcome", "step"], dropna=False, sort=False):
                ax.plot(line["level"], line["mean_return"], marker="o", label=outcome_label(outcome, step))
            ax.axhline(0.0, color="0.7", lw=0.8)
            ax.set_xticks(sorted(set(cell["level"].tolist())))
            ax.set_title(f"{shaping} shaping, progress {p:g}", fontsize=9)
            ax.set_xlabel("curriculum level")
            ax.set_ylabel("mean episode return")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    return fig
