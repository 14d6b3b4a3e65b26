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


def _signals(tasks, signal):
    return CurriculumSampler(tasks, config=CurriculumConfig(window=10, threshold=0.7, signal=signal,
                                                            eval_every_episodes=20, eval_episodes=10))


def test_evaluation_signal_advances_on_evaluation_episodes_not_training_ones(tasks):
    rng = np.random.default_rng(0)
    train_cur, eval_cur = _signals(tasks, "training"), _signals(tasks, "evaluation")
    lvl0 = train_cur.probabilities()[0]
    # training episodes succeed (sampled actions), the greedy evaluation episodes fail: they disagree
    for cur in (train_cur, eval_cur):
        cur.record(np.resize(lvl0, 20), np.ones(20))
    assert train_cur.level == 1  # the training signal advanced after its first 10
    assert eval_cur.level == 0 and eval_cur.evaluation_due()  # training successes do not count
    round_tasks = eval_cur.evaluation_tasks(rng)
    assert len(round_tasks) == 10 and (tasks.level[round_tasks] == 0).all()
    assert (tasks.split[round_tasks] == "train").all()  # drawn from the curriculum's own tasks
    assert not eval_cur.evaluation_due()  # next round 20 training episodes later
    eval_cur.record_evaluation(round_tasks, np.zeros(10))
    assert eval_cur.level == 0  # SR_k = 0 over the 10 evaluation episodes
    eval_cur.record(np.resize(lvl0, 19), np.ones(19))
    assert not eval_cur.evaluation_due()
    eval_cur.record(lvl0[:1], np.ones(1))
    assert eval_cur.evaluation_due()
    round_tasks = eval_cur.evaluation_tasks(rng)
    eval_cur.record_evaluation(round_tasks, np.array([1, 1, 1, 1, 1, 1, 0, 1, 1, 0]))  # SR 0.7 at its 8th
    assert eval_cur.level == 1
    assert eval_cur.history[-1] == {"episode": 40, "level": 1, "success_rate": pytest.approx(0.7)}
    # and the converse: failing training episodes, succeeding evaluation ones
    train_cur, eval_cur = _signals(tasks, "training"), _signals(tasks, "evaluation")
    for cur in (train_cur, eval_cur):
        cur.record(np.resize(lvl0, 20), np.zeros(20))
    eval_cur.record_evaluation(eval_cur.evaluation_tasks(rng), np.ones(10))
    assert train_cur.level == 0 and eval_cur.level == 1
    with pytest.raises(ValueError, match="signal is 'training'"):
        train_cur.record_evaluation(lvl0[:1], np.ones(1))
    assert not train_cur.evaluation_due()
    with pytest.raises(ValueError, match="CurriculumConfig.signal"):
        CurriculumConfig(signal="test")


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
