"""The configs of one run, and overrides that reach them.

A run is built from one config per *section*:

===============  ============================================  ==========================
section          config                                        what it sets
===============  ============================================  ==========================
``ppo``          :class:`~unav_core.agents.ppo.PPOConfig`      PPO learner (incl. ``net``)
``sac``          :class:`~unav_core.agents.sac.SACConfig`      SAC learner (incl. ``net``)
``reward``       :class:`~unav_core.env.RewardConfig`          reward terms and schedule
``env``          :class:`~unav_core.env.EnvConfig`             the MDP's knobs
``events``       :class:`~unav_core.world_building.EventRates`  event rate multipliers
``curriculum``   :class:`~unav_core.tasks.curriculum.CurriculumConfig`  Eq. 10, 27–28
``sampler``      :class:`SamplerConfig`                        which goals training draws
``train``        :class:`~unav_core.agents.train.TrainConfig`  episodes, checkpoints
===============  ============================================  ==========================

An override is ``{"section.field": value}`` (nested dataclasses with more dots:
``"ppo.net.core_dim"``). :func:`build_configs` applies a method's settings
(:mod:`unav_core.study.registry.methods`), then the run's overrides, with :func:`dataclasses.replace`,
so every value is validated by its config's own checks; an unknown section or field raises one
error naming the key and the allowed ones. Overrides travel in
:attr:`unav_core.study.grid.runner.RunSpec.overrides` and are hashed into the run key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ...agents.ppo import PPOConfig
from ...agents.sac import SACConfig
from ...agents.train import TrainConfig
from ...config import Profile
from ...env import EnvConfig, RewardConfig
from ...tasks.curriculum import CurriculumConfig
from ...validation import check_fields
from ...world_building import EventRates
from .methods import PLANNER_KINDS, Method


@dataclass(frozen=True)
class SamplerConfig:
    """Which goals a training run draws.

    Parameters
    ----------
    kind
        ``"curriculum"`` (:class:`~unav_core.tasks.curriculum.CurriculumSampler`, Eq. 10) or
        ``"uniform"`` (every training task equally likely).
    difficulty_weights
        Weights of the four terms of D(g) (Eq. 7) the curriculum orders tasks by; ``None``
        keeps the world's (equal weights); ``(1, 0, 0, 0)`` is Table 8's distance-only variant.
    validation_per_scenario
        Training tasks of each scenario kept out of training as a validation split
        (:func:`~unav_core.study.runs.kinds.validation_tasks`); a ``train_eval`` run is then also
        evaluated on them (``eval_set="validation"``). 0 (default): none. The fair-baselines ladder
        selects its configurations on it (issue 21), never on the held-out tasks.
    """

    kind: str = "curriculum"
    difficulty_weights: tuple[float, float, float, float] | None = None
    validation_per_scenario: int = 0

    def __post_init__(self) -> None:
        check_fields(self, non_negative=("validation_per_scenario",), choices={"kind": ("curriculum", "uniform")})
        w = self.difficulty_weights
        if w is not None:
            if len(w) != 4 or any(not float(x) >= 0 for x in w) or sum(w) <= 0:
                raise ValueError(f"SamplerConfig.difficulty_weights must be 4 weights >= 0 with a positive sum, "
                                 f"got {w!r}")
            object.__setattr__(self, "difficulty_weights", tuple(float(x) for x in w))


@dataclass(frozen=True)
class RunConfigs:
    """Every config of one run (``learner`` is ``None`` for planners)."""

    learner: PPOConfig | SACConfig | None
    reward: RewardConfig
    env: EnvConfig
    events: EventRates
    curriculum: CurriculumConfig
    sampler: SamplerConfig
    train: TrainConfig


def _sections(method: Method, profile: Profile, seed: int) -> dict[str, Any]:
    sections: dict[str, Any] = {"reward": RewardConfig(), "env": EnvConfig(), "events": EventRates()}
    if method.builder in PLANNER_KINDS:
        return sections
    sections[method.builder] = PPOConfig() if method.builder == "ppo" else SACConfig()
    sections.update(curriculum=CurriculumConfig(), sampler=SamplerConfig(),
                    train=TrainConfig(total_episodes=profile.train_episodes, seed=seed,
                                      eval_every_episodes=profile.yardstick_every_episodes))
    return sections


def build_configs(method: Method, profile: Profile, *, seed: int = 0,
                  overrides: Mapping[str, Any] | None = None) -> RunConfigs:
    """The configs of a run of ``method``: defaults, then the method's settings, then ``overrides``.

    Raises
    ------
    ValueError
        For an unknown section or field (naming the key and the allowed ones) or a value its
        config rejects (the config's own message, prefixed with the key).
    """
    sections = _sections(method, profile, seed)
    for source, values in (("method " + repr(method.key), method.settings), ("override", overrides or {})):
        for key, value in values.items():
            sections = _apply(sections, key, value, source)
    learner = sections.get(method.builder)
    return RunConfigs(learner=learner, reward=sections["reward"], env=sections["env"], events=sections["events"],
                      curriculum=sections.get("curriculum", CurriculumConfig()),
                      sampler=sections.get("sampler", SamplerConfig(kind="uniform")),
                      train=sections.get("train", TrainConfig()))


def _apply(sections: dict[str, Any], key: str, value: Any, source: str) -> dict[str, Any]:
    section, _, path = key.partition(".")
    if section not in sections or not path:
        raise ValueError(f"{source} {key!r}: unknown config section {section!r}; this run has "
                         f"{', '.join(sorted(sections))} (write 'section.field', e.g. 'reward.shaping_tau')")
    try:
        new = _replace_path(sections[section], path.split("."), value, section)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source} {key!r} = {value!r}: {exc}") from None
    return {**sections, section: new}


def _replace_path(config: Any, path: list[str], value: Any, where: str) -> Any:
    names = [f.name for f in dataclasses.fields(config)]
    name = path[0]
    if name not in names:
        raise ValueError(f"{type(config).__name__} has no field {name!r} (in {where!r}); "
                         f"allowed: {', '.join(names)}")
    current = getattr(config, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"{where}.{name} is not a config with fields")
        return dataclasses.replace(config, **{name: _replace_path(current, path[1:], value, f"{where}.{name}")})
    if dataclasses.is_dataclass(current):
        raise ValueError(f"{where}.{name} is a config: set one of its fields ('{where}.{name}.<field>')")
    return dataclasses.replace(config, **{name: _coerce(value, current)})


def _coerce(value: Any, current: Any) -> Any:
    """JSON carries lists and ints where configs hold tuples and floats."""
    if isinstance(value, list):
        return tuple(value)
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, bool) != isinstance(value, bool) and current is not None:
        raise TypeError(f"expected {type(current).__name__}, got {type(value).__name__}")
    return value
