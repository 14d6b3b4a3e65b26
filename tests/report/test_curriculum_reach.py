"""The curriculum's earliest advances: hand-computed, and the real sampler driven with every episode a success."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from unav_core.report.curriculum_reach import convergence_readings, level_reach, reach_sentence
from unav_core.tasks.curriculum import CurriculumConfig, CurriculumSampler

SMALL = CurriculumConfig(window=10, threshold=0.7, signal="evaluation", eval_every_episodes=5, eval_episodes=4)
"""K = 3 levels: ceil(10 / 4) = 3 rounds per level, one every 5 training episodes: 15 episodes per level."""


@dataclass(frozen=True, eq=False)
class _Levels:
    """What :class:`CurriculumSampler` reads of a task set."""

    n_levels: int
    level: np.ndarray
    D: np.ndarray

    def __len__(self) -> int:
        return len(self.level)


def _tasks(n_levels: int) -> _Levels:
    """Two tasks per level."""
    return _Levels(n_levels, np.repeat(np.arange(n_levels), 2), np.linspace(0.0, 1.0, 2 * n_levels))


def _sampler_reach(config: CurriculumConfig, n_levels: int, episodes: int) -> dict[int, int]:
    """Drive the real sampler one training episode at a time (every episode a success), with the
    training loop's evaluation rounds after each; the training episode at which each level is first played."""
    tasks = _tasks(n_levels)
    sampler = CurriculumSampler(tasks, np.arange(len(tasks)), config=config)
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        sampler.record(sampler.sample(rng, 1), np.ones(1))
        if sampler.evaluation_due():
            picked = sampler.evaluation_tasks(rng)
            sampler.record_evaluation(picked, np.ones(len(picked)))
    return {h["level"]: h["episode"] for h in sampler.history}


def test_hand_computed_reach_for_a_small_config():
    reach = level_reach(SMALL, 3).set_index(["signal", "level"])
    assert reach["earliest_episode"].to_dict() == {("evaluation", 0): 0, ("evaluation", 1): 15,
                                                   ("evaluation", 2): 30, ("training", 0): 0,
                                                   ("training", 1): 10, ("training", 2): 20}
    assert reach.loc["evaluation", "evaluation_episodes"].tolist() == [0, 12, 24]  # 3 rounds of 4 per level
    # a lower threshold does not move the bounds: a window of successes meets any threshold
    assert level_reach(replace(SMALL, threshold=0.3), 3).equals(level_reach(SMALL, 3))
    later = level_reach(replace(SMALL, start_level=1), 3).set_index(["signal", "level"])["earliest_episode"]
    assert np.isnan(later["training", 0]) and later["training", 2] == 10 and later["evaluation", 2] == 15


@pytest.mark.parametrize("signal", ["evaluation", "training"])
@pytest.mark.parametrize("window,every,per_round", [(10, 5, 4), (8, 3, 8), (7, 10, 2)])
def test_bounds_are_what_the_sampler_does_with_every_episode_a_success(signal, window, every, per_round):
    config = CurriculumConfig(window=window, signal=signal, eval_every_episodes=every, eval_episodes=per_round)
    reach = level_reach(config, 4).set_index(["signal", "level"])["earliest_episode"]
    expected = {level: int(reach[signal, level]) for level in range(4)}
    assert _sampler_reach(config, 4, episodes=expected[3] + 50) == expected


def test_readings_that_can_give_a_figure():
    table = convergence_readings(SMALL, 3, yardstick_every=10, episodes=20)
    got = {(r.reading.split(" (")[0], r.signal): (r.earliest_episode, r.can_give) for r in table.itertuples()}
    assert got[("first advance", "evaluation")] == (15, True)
    assert got[("last level first played", "evaluation")] == (30, False)
    assert got[("last level first played", "training")] == (20, True)
    assert got[("last level's window met", "training")] == (30, False)
    assert np.isnan(got[("last level's window met", "evaluation")][0])  # no round at the last level
    assert got[("training success over the last 100 episodes reaches 50%", "any")] == (100, False)
    assert got[("held-out success reaches 50% at a yardstick evaluation", "any")] == (10, True)


def test_quick_profile_curriculum_sentence():
    quick = CurriculumConfig(signal="evaluation")  # K = 5, window 100, threshold 0.7, 25 episodes every 100
    sentence = reach_sentence(quick, 5, yardstick_every=500)
    assert "first advance at training episode 400 and first play its last level at 1,600" in sentence
    assert "at 100 and 400 under the training-episode signal" in sentence
    assert "last level first played (level 4), training signal (400)" in sentence.split(" can give it")[0]
