"""How early the curriculum (Eq. 27–28) can reach each level, and which readings of "convergence" fit
Table 8's 420 episodes (issue 34).

The bounds follow from :class:`~unav_core.tasks.curriculum.CurriculumSampler`'s rule alone, with
every episode that counts a success (so any ``threshold <= 1`` is met as soon as the window is full):

* ``signal = "training"``: the window holds the training episodes played at the current level;
  level ``k`` is first played after ``(k − start_level) × window`` training episodes. With several
  envs, episodes begun at the old level that end after an advance do not count, so a run can only
  be later.
* ``signal = "evaluation"``: a round of ``eval_episodes`` greedy episodes on the current level is
  due every ``eval_every_episodes`` training episodes (the first after that many), and the round
  that fills the window advances the level (the rest of it, at the old level, does not count); so
  ``ceil(window / eval_episodes)`` rounds per level, level ``k`` first played after
  ``(k − start_level) × ceil(window / eval_episodes) × eval_every_episodes`` training episodes.
  Rounds run at training-iteration boundaries at or past each due count, so a run can only be later.
  No round is due at the last level, so its success is never measured.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd

from ..study.runs.health import CONVERGENCE_TARGET, CONVERGENCE_WINDOW
from ..tasks.curriculum import CurriculumConfig

SIGNALS = ("evaluation", "training")
"""The two signals of Eq. 27's window (:attr:`CurriculumConfig.signal`)."""

PAPER_CONVERGENCE_EPISODES = 420
"""Table 8: "Convergence Episodes" of the full proposed model."""


def episodes_per_level(config: CurriculumConfig) -> int:
    """Fewest training episodes between two advances under ``config``'s signal."""
    if config.signal == "training":
        return int(config.window)
    return math.ceil(config.window / config.eval_episodes) * int(config.eval_every_episodes)


def level_reach(config: CurriculumConfig, n_levels: int) -> pd.DataFrame:
    """Earliest training episode at which each level can first be played, under each signal.

    Parameters
    ----------
    config
        The curriculum's configuration (its ``signal`` is replaced by each of :data:`SIGNALS`).
    n_levels
        ``K``, the task set's levels (all assumed to hold tasks).

    Returns
    -------
    pandas.DataFrame
        One row per (signal, level): ``signal``, ``level`` (0-based), ``earliest_episode`` (training
        episodes finished when the level is first played; NaN below ``start_level``) and
        ``evaluation_episodes`` (greedy episodes driven by then; 0 under the training signal).
    """
    rows = []
    for signal in SIGNALS:
        cfg = replace(config, signal=signal)
        per_level = episodes_per_level(cfg)
        rounds = math.ceil(cfg.window / cfg.eval_episodes) if signal == "evaluation" else 0
        for level in range(int(n_levels)):
            steps = level - int(cfg.start_level)
            rows.append({"signal": signal, "level": level,
                         "earliest_episode": float(steps * per_level) if steps >= 0 else float("nan"),
                         "evaluation_episodes": float(steps * rounds * cfg.eval_episodes) if steps >= 0
                         else float("nan")})
    return pd.DataFrame(rows)


def convergence_readings(config: CurriculumConfig, n_levels: int, *, yardstick_every: int,
                         episodes: int = PAPER_CONVERGENCE_EPISODES) -> pd.DataFrame:
    """Readings of "convergence" and the earliest training episode each can give; which can give ``episodes``.

    Parameters
    ----------
    config
        The curriculum's configuration.
    n_levels
        ``K``, the task set's levels.
    yardstick_every
        Training episodes between two held-out yardstick evaluations (``Profile.yardstick_every_episodes``).
    episodes
        The figure to explain (default: Table 8's 420 for the full model).

    Returns
    -------
    pandas.DataFrame
        ``reading``, ``signal`` (``"any"`` where the curriculum's signal does not enter),
        ``earliest_episode`` (NaN: never measured) and ``can_give`` (``earliest_episode <= episodes``).
        Readings: the first advance; the last level first played; the last level's window met at the
        threshold (the whole curriculum passed); rolling training success over
        :data:`~unav_core.study.runs.health.CONVERGENCE_WINDOW` episodes reaching
        :data:`~unav_core.study.runs.health.CONVERGENCE_TARGET` (level 0's until the first advance);
        held-out success reaching it at a yardstick evaluation (the artifact's ``convergence_episodes``).
    """
    reach = level_reach(config, n_levels).set_index(["signal", "level"])["earliest_episode"]
    first, last = min(int(config.start_level) + 1, n_levels - 1), n_levels - 1
    rows = []
    for signal in SIGNALS:
        passed = (reach[signal, last] + episodes_per_level(replace(config, signal=signal))
                  if signal == "training" else float("nan"))
        rows += [(f"first advance (level {first} first played)", signal, reach[signal, first]),
                 (f"last level first played (level {last})", signal, reach[signal, last]),
                 (f"last level's window met (all {n_levels} levels passed)", signal, passed)]
    pct = f"{CONVERGENCE_TARGET:.0%}"
    rows += [(f"training success over the last {CONVERGENCE_WINDOW} episodes reaches {pct}", "any",
              float(CONVERGENCE_WINDOW)),
             (f"held-out success reaches {pct} at a yardstick evaluation (every {yardstick_every} episodes)", "any",
              float(yardstick_every))]
    table = pd.DataFrame(rows, columns=["reading", "signal", "earliest_episode"])
    table["can_give"] = np.asarray(table["earliest_episode"] <= episodes)
    return table


def reach_sentence(config: CurriculumConfig, n_levels: int, *, yardstick_every: int,
                   episodes: int = PAPER_CONVERGENCE_EPISODES) -> str:
    """The curriculum's earliest advances under each signal and which readings can give ``episodes``."""
    readings = convergence_readings(config, n_levels, yardstick_every=yardstick_every, episodes=episodes)
    reach = level_reach(config, n_levels).set_index(["signal", "level"])["earliest_episode"]
    first, last = min(int(config.start_level) + 1, n_levels - 1), n_levels - 1
    ev = replace(config, signal="evaluation")
    signals = (f"With K = {n_levels}, window {config.window} and threshold {config.threshold:g}, the curriculum can "
               f"first advance at training episode {reach['evaluation', first]:,.0f} and first play its last level "
               f"at {reach['evaluation', last]:,.0f} under the evaluation signal (Eq. 27: {ev.eval_episodes} greedy "
               f"episodes every {ev.eval_every_episodes} training episodes), at {reach['training', first]:,.0f} and "
               f"{reach['training', last]:,.0f} under the training-episode signal")
    fits = readings[readings["can_give"]]
    fails = readings[~readings["can_give"]]

    def listed(rows: pd.DataFrame) -> str:
        return "; ".join(f"{r.reading}{'' if r.signal == 'any' else f', {r.signal} signal'} "
                         f"({'never measured' if np.isnan(r.earliest_episode) else f'{r.earliest_episode:,.0f}'})"
                         for r in rows.itertuples())

    return (f"{signals}; of the readings of \"convergence at {episodes} episodes\", only {listed(fits) or 'none'} "
            f"can give it, not {listed(fails) or 'none'}.")
