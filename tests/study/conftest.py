"""The tiny real study the run tests share: two cities with data, 800 m crops, a few episodes."""

from __future__ import annotations

import pytest

from unav_core import config
from unav_core.study.runs.worlds import get_study

TINY = config.Profile("tiny", cities=("mosul", "erbil"), radius_m=800.0, seeds=(0, 1), train_episodes=40,
                      num_envs=8, sumo_seconds=600.0, n_tasks=800, n_eval_tasks=4, budget_seeds=1,
                      budget_episodes=60, budget_checkpoints=(20, 60))


@pytest.fixture
def tiny(monkeypatch):
    """The ``tiny`` profile's :class:`~unav_core.study.runs.worlds.Study` (registered for the test only)."""
    monkeypatch.setitem(config.PROFILES, "tiny", TINY)
    get_study.cache_clear()
    yield get_study("tiny")
    get_study.cache_clear()
