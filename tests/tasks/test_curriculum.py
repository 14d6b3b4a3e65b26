"""Task samplers: Eq. 10 within a level (statistical test), Eq. 27–28 advancement, fixed and uniform."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chisquare

from unav_core.tasks.curriculum import (
    CurriculumConfig,
    CurriculumSampler,
    FixedSampler,
    UniformSampler,
    level_probabilities,
)
from unav_core.tasks.scenarios import build_task_set


@pytest.fixture(scope="module")
def tasks(erbil_crop):
    return build_task_set(erbil_crop, n_tasks=600, n_eval=20, horizon_s=600.0, seed=0)


def test_eq10_probabilities_match_the_formula():
    D = np.array([0.1, 0.2, 0.4])
    mu = D.mean()
    w = np.exp(-5.0 * np.abs(D - mu))
    np.testing.assert_allclose(level_probabilities(D, 5.0), w / w.sum())
    np.testing.assert_allclose(level_probabilities(D, 0.0), [1 / 3] * 3)
    with pytest.raises(ValueError, match="finite"):
        level_probabilities(np.array([np.nan]), 1.0)


def test_sampler_draws_follow_eq10(tasks):
    cur = CurriculumSampler(tasks, config=CurriculumConfig(sample_tau=30.0))
    members, p = cur.probabilities()
    assert (tasks.level[members] == 0).all() and (tasks.split[members] == "train").all()
    draws = cur.sample(np.random.default_rng(0), 40_000)
    assert np.isin(draws, members).all()
    counts = np.array([(draws == m).sum() for m in members])
    assert chisquare(counts, 40_000 * p).pvalue > 1e-3
    # and not uniform: the level's centre is favoured over its edges
    D = tasks.D[members]
    centre, edge = np.argmin(np.abs(D - D.mean())), np.argmax(np.abs(D - D.mean()))
    assert counts[centre] > counts[edge]


def test_advancement_rule(tasks):
    cur = CurriculumSampler(tasks, config=CurriculumConfig(window=10, threshold=0.7))
    lvl0 = cur.probabilities()[0]
    other = np.flatnonzero(tasks.level == 3)[:20]
    cur.record(other, np.ones(20))  # episodes of another level do not count
    assert cur.level == 0
    cur.record(lvl0[:10], np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1]))  # SR = 0.6 < 0.7
    assert cur.level == 0
    cur.record(lvl0[:1], np.array([1]))  # the oldest 0 drops out: SR = 0.7 >= 0.7
    assert cur.level == 1
    assert cur.history[-1] == {"episode": 31, "level": 1, "success_rate": pytest.approx(0.7)}
    lvl1 = cur.probabilities()[0]
    cur.record(lvl1[:9], np.ones(9))  # window restarted after the change: 9 < N
    assert cur.level == 1
    for _ in range(cur.n_levels + 2):
        members = cur.probabilities()[0]
        cur.record(np.resize(members, 10), np.ones(10))
    assert cur.level == cur.n_levels - 1  # capped at K
    assert [h["level"] for h in cur.history] == list(range(cur.n_levels))


def test_fixed_and_uniform_samplers():
    rng = np.random.default_rng(0)
    fixed = FixedSampler([5, 3, 9])
    assert fixed.sample(rng, 2).tolist() == [5, 3] and not fixed.exhausted
    assert fixed.sample(rng, 2).tolist() == [9, 5] and fixed.exhausted
    uni = UniformSampler([1, 2, 3])
    counts = np.bincount(uni.sample(rng, 30_000), minlength=4)[1:]
    assert chisquare(counts).pvalue > 1e-3


def test_bad_inputs(tasks):
    for bad in ([], [[1, 2]], [-1], [0.5]):
        with pytest.raises(ValueError, match="task indices"):
            FixedSampler(bad)
    with pytest.raises(ValueError, match="outside the task set"):
        CurriculumSampler(tasks, indices=[len(tasks)])
    with pytest.raises(ValueError, match="window"):
        CurriculumConfig(window=0)
    with pytest.raises(ValueError, match="threshold"):
        CurriculumConfig(threshold=1.5)
    with pytest.raises(ValueError, match="sample_tau"):
        CurriculumConfig(sample_tau=float("inf"))
    with pytest.raises(ValueError, match="start_level"):
        CurriculumSampler(tasks, config=CurriculumConfig(start_level=99))
