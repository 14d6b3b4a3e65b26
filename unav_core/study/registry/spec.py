"""What identifies one run of the grid: :class:`RunSpec` (kind, method, city, seed, scenarios,
profile, config overrides). Its key, :func:`unav_core.study.grid.runner.run_key`, hashes it with the code version.
What each :data:`RunKind` does is in :mod:`unav_core.study.runs.kinds`."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

from ...cache import config_key
from ...config import get_profile
from ...maps.cities import get_city
from .methods import get_method

SPEC_COLUMNS: tuple[str, ...] = ("run_key", "kind", "method", "city", "seed", "scenarios", "profile",
                                 "overrides")
"""Columns :func:`load_results` adds from the spec; a run function's frame must not use them."""

RunKind = Literal["train_eval", "plan_eval", "loco", "spatial", "budget"]
"""What a run does: train and evaluate a learner, evaluate a planner, leave one city out, a spatial
hold-out, or a training-budget curve (see :mod:`unav_core.study.runs.kinds`)."""
RUN_KINDS: tuple[RunKind, ...] = get_args(RunKind)


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one run of the grid.

    Parameters
    ----------
    kind
        What the run does, one of :data:`RUN_KINDS`; the run function dispatches on it.
    method
        A key of :data:`unav_core.study.registry.methods.METHODS`.
    city
        Registry key of the city the run uses (see :mod:`unav_core.maps.cities`).
    seed
        Seed of everything random in the run.
    scenarios
        Evaluation scenario set (names); a list is stored as a tuple.
    profile
        Name of the :class:`unav_core.config.Profile` that scales the run.
    overrides
        Config overrides (JSON-serialisable), ``{"section.field": value}`` as
        :func:`unav_core.study.registry.overrides.build_configs` reads them, e.g. ``{"ppo.learning_rate": 1e-4}``.
    """

    kind: RunKind
    method: str
    city: str
    seed: int
    scenarios: tuple[str, ...] = ()
    profile: str = "quick"
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in RUN_KINDS:
            raise ValueError(f"RunSpec.kind must be one of {', '.join(RUN_KINDS)}, got {self.kind!r}")
        get_method(self.method)
        object.__setattr__(self, "city", get_city(self.city).key)
        get_profile(self.profile)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"RunSpec.seed must be an int, got {self.seed!r}")
        if isinstance(self.scenarios, str):
            raise ValueError(f"RunSpec.scenarios must be a sequence of names, got {self.scenarios!r}")
        object.__setattr__(self, "scenarios", tuple(str(s) for s in self.scenarios))
        try:
            json.dumps(dict(self.overrides), sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"RunSpec.overrides must be JSON-serialisable ({exc}): "
                             f"{self.overrides!r}") from None
        object.__setattr__(self, "overrides", dict(self.overrides))

    def __hash__(self) -> int:
        return hash(config_key(asdict(self)))
